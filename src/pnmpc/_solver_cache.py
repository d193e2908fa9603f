"""Generated-solver cache: one directory per problem hash, built atomically.

Layout::

    $PNMPC_CACHE_DIR (default ~/.cache/pnmpc)/
        solvers/<key>/          complete build: generated C, libacados_ocp_solver_*.so, ocp.json
        solvers/<key>.lock      flock(2) taken while a process builds <key>
        solvers/<key>.tmp-*     a build in progress (renamed into place when complete)

The key hashes everything that changes the generated code (the platform,
P, N, T, the options, pnmpc's formulation sources and the acados/CasADi
versions).  A build happens in a private temporary directory that is renamed
into place only when it is complete, under an exclusive lock, so two
processes that build the same solver at once neither corrupt nor duplicate
each other, and an interrupted build leaves nothing that looks complete.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Callable

from . import _acados
from .errors import SolverBuildError

CACHE_ENV = "PNMPC_CACHE_DIR"
_FORMULATION_SOURCES = ("model.py", "ocp.py", "options.py", "_solver_cache.py", "csrc/pnmpc_rti.c", "csrc/pnmpc_rti.h")
_COMPLETE_MARK = "pnmpc-build.json"


def cache_root() -> Path:
    """The cache directory: ``$PNMPC_CACHE_DIR`` or ``~/.cache/pnmpc``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pnmpc"


def formulation_digest() -> str:
    """Hash of the sources that shape the generated code, and of the toolchain versions."""
    h = hashlib.sha256()
    pkg = resources.files("pnmpc")
    for name in _FORMULATION_SOURCES:
        h.update(name.encode())
        h.update((pkg / name).read_bytes())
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
    for name in ("pnmpc_rti.c", "pnmpc_rti.h"):
        text = (pkg / name).read_text()
        text = text.replace("@MODEL_UPPER@", model_name.upper()).replace("@MODEL@", model_name)
        (target / name).write_text(text)
    return str(target / "pnmpc_rti.c"), str(target / "pnmpc_rti.h")


def get_or_build(key: str, model_name: str, make_ocp: Callable[[], object]) -> CachedSolver:
    """Return the cached build of ``key``, building it first if needed.

    Parameters
    ----------
    key : str
        From :func:`problem_key`.
    model_name : str
        C identifier of the generated model (unique per key).
    make_ocp : callable
        Returns the :class:`AcadosOcp` to generate; called only on a miss.
    """
    t0 = time.perf_counter()
    root = cache_root() / "solvers"
    final = root / key
    if (final / _COMPLETE_MARK).exists():
        return CachedSolver(final, final / "ocp.json", model_name, False, time.perf_counter() - t0)
    _acados.require_toolchain()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SolverBuildError(f"cannot create the solver cache {root} ({exc.strerror}); set {CACHE_ENV}") from None
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a concurrent builder of the same key waits here
        if (final / _COMPLETE_MARK).exists():
            return CachedSolver(final, final / "ocp.json", model_name, False, time.perf_counter() - t0)
        tmp = Path(tempfile.mkdtemp(prefix=f"{key}.tmp-", dir=root))
        try:
            _build_into(tmp, final, model_name, make_ocp)
            if final.exists():  # a stale incomplete directory from a crashed older version
                shutil.rmtree(final)
            os.rename(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return CachedSolver(final, final / "ocp.json", model_name, True, time.perf_counter() - t0)


def _build_into(tmp: Path, final: Path, model_name: str, make_ocp: Callable[[], object]) -> None:
    at = _acados.acados_template()
    ocp = make_ocp()
    src, header = _render_helper(tmp, model_name)
    ocp.solver_options.custom_update_filename = src
    ocp.solver_options.custom_update_header_filename = header
    ocp.solver_options.custom_update_copy = False
    ocp.code_export_directory = str(tmp)
    json_file = tmp / "ocp.json"
    cwd = os.getcwd()
    try:
        with _acados.quiet_stdout() as log:
            at.AcadosOcpSolver.generate(ocp, json_file=str(json_file))
            at.AcadosOcpSolver.build(str(tmp), with_cython=False, verbose=False)
    except Exception as exc:  # noqa: BLE001 - re-raised as a typed error with the log
        raise SolverBuildError(f"acados code generation failed in {tmp}: {exc}\n{log.getvalue()[-2000:]}") from exc
    finally:
        os.chdir(cwd)
    lib = tmp / f"libacados_ocp_solver_{model_name}.so"
    if not lib.exists():
        raise SolverBuildError(
            f"compiling the generated solver in {tmp} produced no {lib.name}; run `make ocp_shared_lib` there to see why"
        )
    # The JSON names the export directory; point it at the final location.
    data = json.loads(json_file.read_text())
    data["code_export_directory"] = str(final)
    json_file.write_text(json.dumps(data))
    # The generated makefile's object files are not needed to load the solver.
    for obj in tmp.rglob("*.o"):
        obj.unlink()
    (tmp / _COMPLETE_MARK).write_text(json.dumps({"model_name": model_name, "built": time.time()}))
