"""Generated-solver cache: one directory per problem hash, built atomically.

Layout::

    $PNMPC_CACHE_DIR (default ~/.cache/pnmpc)/
        solvers/<key>/          complete build: generated C, libacados_ocp_solver_*.so, ocp.json,
                                pnmpc-build.json (the manifest: sha256 and size of every file loaded)
        solvers/<key>.lock      flock(2) taken while a process builds <key>
        solvers/<key>.tmp-*     a build in progress (renamed into place when complete)

The key hashes everything that changes the generated code (the platform,
P, N, T, the formulation options, pnmpc's formulation sources -- found by
:func:`formulation_sources` -- and the acados/CasADi versions).  Entries are
built atomically under a lock and used only once their files match their
manifest (:mod:`pnmpc._build_store`): nothing is ever ``dlopen``-ed unverified.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
import re
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from . import _acados, _step_abi
from ._build_store import CACHE_ENV, atomic_build
from .errors import SolverBuildError

# The modules the solver is generated from: these and every pnmpc module they import (found by
# formulation_sources) shape the generated code, and so does every C file of csrc/.
_FORMULATION_ROOTS = ("_solver_handle", "ocp", "_solver_cache", "_step_abi")


def cache_root() -> Path:
    """The cache directory: ``$PNMPC_CACHE_DIR`` or ``~/.cache/pnmpc``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pnmpc"


def _import_time_statements(body: list) -> Iterator[ast.stmt]:
    """The import statements that run when a module is imported (not in functions, not under TYPE_CHECKING)."""
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else test.attr if isinstance(test, ast.Attribute) else ""
            if name != "TYPE_CHECKING":
                yield from _import_time_statements(node.body)
            yield from _import_time_statements(node.orelse)
        elif isinstance(node, ast.Try):
            for part in (node.body, *(h.body for h in node.handlers), node.orelse, node.finalbody):
                yield from _import_time_statements(part)
        elif isinstance(node, ast.ClassDef):
            yield from _import_time_statements(node.body)


def _local_imports(source: str, module: str) -> set[str]:
    """The pnmpc modules (dotted, relative to the package) that importing ``module`` imports.

    Module-level imports only: a function's own import runs when it is
    called, and the modules generation calls are reached at module level too.
    """
    package = module.split(".")[:-1]  # the module's own package, relative to pnmpc
    found = set()
    for node in _import_time_statements(ast.parse(source).body):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                if node.level - 1 > len(package):
                    continue
                base = package[: len(package) - (node.level - 1)]
                parts = node.module.split(".") if node.module else []
            elif node.module and (node.module == "pnmpc" or node.module.startswith("pnmpc.")):
                base, parts = [], node.module.split(".")[1:]
            else:
                continue
            stem = [*base, *parts]
            if stem:
                found.add(".".join(stem))
            for alias in node.names:  # `from . import x` imports modules; `from .m import x` may too
                found.add(".".join([*stem, alias.name]))
        else:
            for alias in node.names:
                if alias.name.startswith("pnmpc."):
                    found.add(alias.name[len("pnmpc.") :])
    return found


def formulation_sources() -> list[str]:
    """The package files the generated code depends on, relative to the package, sorted.

    Every module reachable by imports from the modules the solver is
    generated from (``_FORMULATION_ROOTS``), found by parsing their sources,
    and every ``.c``/``.h`` file of ``csrc/``.  Nothing is listed by hand, so
    a module split out of one of these is covered as soon as it is imported.
    """
    pkg = resources.files("pnmpc")

    def source_file(module: str) -> str | None:
        path = module.replace(".", "/")
        for candidate in (f"{path}.py", f"{path}/__init__.py"):
            if (pkg / candidate).is_file():
                return candidate
        return None

    seen: dict[str, str] = {}
    todo = list(_FORMULATION_ROOTS)
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        name = source_file(module)
        if name is None:  # a name imported from a module, not a module
            continue
        seen[module] = name
        todo.extend(_local_imports((pkg / name).read_text(), module))
    csrc = [f"csrc/{f.name}" for f in (pkg / "csrc").iterdir() if f.name.endswith((".c", ".h"))]
    return sorted(set(seen.values()) | set(csrc))


@functools.cache
def formulation_digest() -> str:
    """Hash of the sources that shape the generated code, and of the toolchain versions.

    Computed once per process, when this module is imported (with the modules that generate
    the solvers): the code that generates a solver is the code this process imported, so a source
    file edited while a long run goes on (a campaign's workers) must not file solvers built by the
    old code under the new sources' key.
    """
    h = hashlib.sha256()
    pkg = resources.files("pnmpc")
    for name in formulation_sources():
        h.update(name.encode())
        h.update((pkg / name).read_bytes())
    h.update(_step_abi.c_header().encode())
    try:
        from importlib.metadata import version

        h.update(version("comma-deps-acados").encode())
    except Exception:  # noqa: BLE001 - a source checkout without metadata still works
        h.update(b"acados-unknown")
    h.update(_acados.python_tag().encode())
    return h.hexdigest()


def problem_key(description: dict) -> str:
    """A short stable key of a problem description (JSON-serialisable dict)."""
    h = hashlib.sha256()
    h.update(json.dumps(description, sort_keys=True, default=str).encode())
    h.update(formulation_digest().encode())
    return h.hexdigest()[:20]


@dataclass(frozen=True)
class CachedSolver:
    """A complete build in the cache."""

    directory: Path
    json_file: Path
    model_name: str
    built_now: bool  # False when it came from the cache
    seconds: float  # time to build or to find it


def _render_helper(target: Path, model_name: str) -> tuple[str, str]:
    """Write the batched-step C helper for ``model_name`` into ``target``."""
    pkg = resources.files("pnmpc") / "csrc"
    for name in ("pnmpc_rti.c", "pnmpc_rti.h", "pnmpc_lean_rti.c"):
        text = (pkg / name).read_text()
        text = text.replace("@MODEL_UPPER@", model_name.upper()).replace("@MODEL@", model_name)
        (target / name).write_text(text)
    (target / _step_abi.HEADER_NAME).write_text(_step_abi.c_header())
    return str(target / "pnmpc_rti.c"), str(target / "pnmpc_rti.h")


def _c_literal(value) -> str:
    """An int, a float (exact, 17 digits; inf as INFINITY) or a 1-D array as a C initialiser."""
    import numpy as np

    if isinstance(value, (bool, int, np.integer)):
        return str(int(value))

    def number(v) -> str:
        v = float(v)
        return f"{v:.17g}" if np.isfinite(v) else ("INFINITY" if v > 0 else "-INFINITY")

    if isinstance(value, (float, np.floating)):
        return f"({number(value)})"
    return "{" + ", ".join(number(v) for v in np.ravel(value)) + "}"


def _render_c_functions(target: Path, functions: dict, config: dict) -> None:
    """Generate the CasADi helper functions and the configuration header."""
    import casadi as ca

    lines = ["/* generated by pnmpc: sizes, offsets and constants of the batched step */", "#pragma once"]
    for name, value in sorted(config.items()):
        lines.append(f"#define {name} {_c_literal(value)}")
    (target / "pnmpc_config.h").write_text("\n".join(lines) + "\n")
    if functions:
        cg = ca.CodeGenerator("pnmpc_helpers.c", {"with_header": False})
        for f in functions.values():
            cg.add(f)
        cg.generate(str(target) + os.sep)
    else:
        (target / "pnmpc_helpers.c").write_text("/* no helper functions */\n")


def solver_files(model_name: str) -> tuple[str, ...]:
    """The files of a solver entry that a controller loads (their checksums are in the manifest)."""
    return (f"libacados_ocp_solver_{model_name}.so", "ocp.json")


def get_or_build(key: str, model_name: str, make_ocp: Callable[[], tuple]) -> CachedSolver:
    """Return the cached build of ``key``, building (or repairing) it first if needed.

    Parameters
    ----------
    key : str
        From :func:`problem_key`.
    model_name : str
        C identifier of the generated model (unique per key).
    make_ocp : callable
        Returns ``(AcadosOcp, c_functions, c_config)`` on a miss: the OCP to
        generate, CasADi functions compiled beside it (name -> Function) and
        ``#define`` values for ``pnmpc_config.h``.
    """
    directory, built_now, seconds = atomic_build(
        cache_root() / "solvers",
        key,
        lambda tmp, final: _build_into(tmp, final, model_name, make_ocp),
        solver_files(model_name),
    )
    return CachedSolver(directory, directory / "ocp.json", model_name, built_now, seconds)


def load_solver(entry: CachedSolver):
    """An ``AcadosOcpSolver`` on ``entry``'s library, loaded from the entry's own directory.

    ``ocp.json`` records two absolute paths of the build: the export directory,
    from which acados_template loads the solver library, and acados's library
    directory.  A cache that was copied or moved (or a venv that moved) would
    load the original's files, or none, so both are overridden here with the
    entry's directory and the current acados (in a temporary copy of the JSON,
    removed once the solver is loaded).  The entry is the one
    :func:`~pnmpc._build_store.atomic_build` has just verified.
    """
    at = _acados.acados_template()
    directory = entry.directory.absolute()
    patched = None
    try:
        data = json.loads(entry.json_file.read_bytes())
        paths = {"code_export_directory": str(directory), "acados_lib_path": str(_acados.acados_root() / "lib")}
        json_file = entry.json_file
        if any(data.get(name) != value for name, value in paths.items()):
            data.update(paths)
            fd, name = tempfile.mkstemp(prefix="pnmpc-ocp-", suffix=".json")
            patched = Path(name)
            with os.fdopen(fd, "w") as f:
                json.dump(data, f)
            json_file = patched
        with _acados.quiet_stdout():
            return at.AcadosOcpSolver(None, json_file=str(json_file), build=False, generate=False)
    except Exception as exc:
        raise SolverBuildError(
            f"cannot load the cached solver {directory}: {exc!r}; delete {directory} to rebuild it"
        ) from exc
    finally:
        if patched is not None:
            patched.unlink(missing_ok=True)


def _build_into(tmp: Path, final: Path, model_name: str, make_ocp: Callable[[], tuple]) -> None:
    at = _acados.acados_template()
    ocp, c_functions, c_config = make_ocp()
    src, header = _render_helper(tmp, model_name)
    _render_c_functions(tmp, c_functions, c_config)
    ocp.solver_options.custom_update_filename = src
    ocp.solver_options.custom_update_header_filename = header
    ocp.solver_options.custom_update_copy = False
    ocp.code_export_directory = str(tmp)
    json_file = tmp / "ocp.json"
    cwd = os.getcwd()
    try:
        with _acados.quiet_stdout() as log:
            at.AcadosOcpSolver.generate(ocp, json_file=str(json_file))
    except Exception as exc:
        raise SolverBuildError(f"acados code generation failed: {exc}\n{log.getvalue()[-2000:]}") from exc
    finally:
        os.chdir(cwd)
    make = subprocess.run(["make", "ocp_shared_lib"], cwd=tmp, capture_output=True, text=True)
    lib = tmp / f"libacados_ocp_solver_{model_name}.so"
    if make.returncode != 0 or not lib.exists():
        output = make.stderr or make.stdout
        raise SolverBuildError(
            f"compiling the generated solver failed (make ocp_shared_lib, exit {make.returncode}): "
            f"{first_error_line(output)}\n" + output[-3000:]
        )
    # The JSON names the export directory; point it at the final location.
    data = json.loads(json_file.read_text())
    data["code_export_directory"] = str(final)
    json_file.write_text(json.dumps(data))
    # The generated makefile's object files are not needed to load the solver.
    for obj in tmp.rglob("*.o"):
        obj.unlink()


def first_error_line(output: str, limit: int = 200) -> str:
    """The compiler's first line that reports an error (else its last line), for a one-line message."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    # a word "error" ("cc: error: ...", "a.c:3:5: error: ..."), not a flag such as -Werror on an echoed command
    found = next((line for line in lines if re.search(r"\berror\b", line, re.I)), lines[-1] if lines else "no output")
    return found if len(found) <= limit else found[: limit - 3] + "..."


# Taken now, beside the imports of the modules it hashes (see formulation_digest).
formulation_digest()
