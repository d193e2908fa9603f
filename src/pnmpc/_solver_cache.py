"""Generated-solver cache: one directory per problem hash, built atomically.

Layout::

    $PNMPC_CACHE_DIR (default ~/.cache/pnmpc)/
        solvers/<key>/          complete build: generated C, libacados_ocp_solver_*.so, ocp.json,
                                pnmpc-build.json (the manifest: sha256 and size of every file loaded)
        solvers/<key>.lock      flock(2) taken while a process builds <key>
        solvers/<key>.tmp-*     a build in progress (renamed into place when complete)

The key hashes everything that changes the generated code (the platform,
P, N, T, the formulation options, pnmpc's formulation sources -- found by
:func:`formulation_sources` -- and the acados/CasADi versions).  A build happens in a private
temporary directory that is renamed
into place only when it is complete, under an exclusive lock, so two
processes that build the same solver at once neither corrupt nor duplicate
each other, and an interrupted build leaves nothing that looks complete.

An entry is used only after the files it loads match its manifest (written
last, before the rename): a truncated or overwritten library, a missing or
garbled ``ocp.json``, an entry that is not a directory or has no manifest is
rebuilt in place under the lock, or, where that cannot be done, refused with
a :class:`SolverBuildError` that names the directory to delete.  Nothing is
ever ``dlopen``-ed unverified.  Finished entries get the permissions of the
umask (``mkdtemp`` makes them private), so one user's cache can be shared;
``.tmp-*`` directories left by a killed build are removed by the next build.
"""

from __future__ import annotations

import ast
import contextlib
import errno
import fcntl
import functools
import hashlib
import json
import os
import shutil
import stat
import subprocess
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from . import _acados, _step_abi
from .errors import SolverBuildError

CACHE_ENV = "PNMPC_CACHE_DIR"
# The modules the solver is generated from: these and every pnmpc module they import (found by
# formulation_sources) shape the generated code, and so does every C file of csrc/.
_FORMULATION_ROOTS = ("_solver_handle", "ocp", "_solver_cache", "_step_abi")
_COMPLETE_MARK = "pnmpc-build.json"  # the manifest; its presence marks a complete build
_MANIFEST_VERSION = 1
# A `<key>.tmp-*` directory of another key is removed when it is this old and its lock is free.
_STALE_TMP_SECONDS = 3600.0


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
    :func:`atomic_build` has just verified.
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


def entry_id(directory: Path) -> str | None:
    """The build id in ``directory``'s manifest (for ``atomic_build(reject=...)``), or None."""
    try:
        manifest = json.loads((directory / _COMPLETE_MARK).read_bytes())
        return manifest.get("id") if isinstance(manifest, dict) else None
    except (OSError, ValueError):
        return None


def atomic_build(
    root: Path,
    key: str,
    build: Callable[[Path, Path], None],
    files: Sequence[str],
    *,
    reject: str | None = None,
) -> tuple[Path, bool, float]:
    """``root/key``, built by ``build(tmp, final)`` first if it is not complete and intact.

    The build runs in a private temporary directory under an exclusive lock
    and is renamed into place only when ``build`` has returned and the
    manifest (sha256 and size of each of ``files``) is written, so concurrent
    builders of one key wait for each other and an interrupted build leaves
    nothing that looks complete.  An existing entry is used only when its
    files match its manifest; a damaged one (see :func:`verify_entry`) is
    rebuilt the same way and replaces it.

    Parameters
    ----------
    files : sequence of str
        Names (in the entry) of the files the caller loads.
    reject : str, optional
        The :func:`entry_id` of an entry that verified but failed to load:
        rebuild it even though it verifies (unless another process already has).

    Returns
    -------
    (directory, built_now, seconds)

    Raises
    ------
    SolverBuildError
        The build failed, or the entry is damaged and cannot be rebuilt (the
        message names the directory to delete).
    """
    t0 = time.perf_counter()
    final = root / key
    manifest, problem = verify_entry(final, files)
    if manifest is not None and (reject is None or manifest.get("id") != reject):
        return final, False, time.perf_counter() - t0
    if manifest is not None:
        problem = "it matches its manifest but failed to load"
    try:
        _acados.require_toolchain()
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SolverBuildError(f"cannot create the solver cache {root} ({exc.strerror}); set {CACHE_ENV}") from None
        with _exclusive_lock(root / f"{key}.lock"):  # a concurrent builder of the same key waits here
            manifest, _ = verify_entry(final, files)
            if manifest is not None and (reject is None or manifest.get("id") != reject):
                return final, False, time.perf_counter() - t0  # built or repaired by another process meanwhile
            _remove_stale_builds(root, key)
            _build_entry(root, key, build, files)
    except SolverBuildError as exc:
        if problem is None:
            raise
        raise type(exc)(
            f"the cached build {final} is damaged ({problem}) and could not be rebuilt: {exc}\n"
            f"delete {final} (rm -r) and try again"
        ) from exc
    return final, True, time.perf_counter() - t0


def verify_entry(directory: Path, files: Sequence[str]) -> tuple[dict | None, str | None]:
    """Whether ``directory`` is a complete build whose files match its manifest.

    Returns
    -------
    (manifest, None)
        Complete and intact, and the manifest lists every one of ``files``.
    (None, None)
        Absent.
    (None, problem)
        Damaged; ``problem`` says how (for messages).
    """
    try:
        st = os.stat(directory)
    except OSError as exc:
        if exc.errno in (errno.ENOENT, errno.ENOTDIR):
            return None, None
        return None, f"it cannot be read: {exc.strerror}"
    if not stat.S_ISDIR(st.st_mode):
        return None, "it is not a directory"
    try:
        manifest = json.loads((directory / _COMPLETE_MARK).read_bytes())
    except FileNotFoundError:
        return None, f"it has no {_COMPLETE_MARK}: an interrupted build, or one by an older pnmpc"
    except (OSError, ValueError) as exc:
        return None, f"its {_COMPLETE_MARK} is unreadable: {exc}"
    recorded = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(manifest, dict) or manifest.get("version") != _MANIFEST_VERSION or not isinstance(recorded, dict):
        return None, f"its {_COMPLETE_MARK} is not a version-{_MANIFEST_VERSION} manifest"
    for name in files:
        if name not in recorded:
            return None, f"its manifest does not list {name}"
    for name, want in recorded.items():
        if not isinstance(name, str) or os.sep in name or name in ("", ".", "..") or not isinstance(want, dict):
            return None, f"its manifest has a malformed entry {name!r}"
        try:
            digest, size = _file_digest(directory / name)
        except FileNotFoundError:
            return None, f"{name} is missing"
        except OSError as exc:
            return None, f"{name} cannot be read: {exc.strerror or exc}"
        if size != want.get("size"):
            return None, f"{name} has {size} bytes, its manifest {want.get('size')}"
        if digest != want.get("sha256"):
            return None, f"{name} does not match its sha256 in the manifest"
    return manifest, None


def _file_digest(path: Path) -> tuple[str, int]:
    """sha256 (hex) and size of the regular file ``path``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file")
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest(), st.st_size


@contextlib.contextmanager
def _exclusive_lock(path: Path) -> Iterator[None]:
    """Hold ``flock(LOCK_EX)`` on ``path`` (created if missing; read-only when it is another user's)."""
    try:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except PermissionError:
            fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        raise SolverBuildError(f"cannot open the build lock {path} ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _lock_is_free(path: Path) -> bool:
    """Whether no process holds ``path``'s build lock (a missing lock file is free)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:  # held (EWOULDBLOCK), or cannot tell: keep its directory
        return False
    finally:
        os.close(fd)


def _remove(path: Path) -> None:
    """Remove a file, symlink or directory tree, as far as possible."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()
    except OSError:
        pass


def _remove_stale_builds(root: Path, key: str) -> None:
    """Remove the ``.tmp-*`` directories that no build is using.

    Called under ``key``'s lock: every ``<key>.tmp-*`` is then stale (a build
    killed by SIGKILL, a damaged entry moved aside); another key's is stale when
    it is older than ``_STALE_TMP_SECONDS`` and its lock is free.
    """
    now = time.time()
    try:
        children = list(root.iterdir())
    except OSError:
        return
    for child in children:
        owner, sep, _ = child.name.partition(".tmp-")
        if not sep:
            continue
        if owner != key:
            try:
                age = now - os.lstat(child).st_mtime
            except OSError:
                continue
            if age < _STALE_TMP_SECONDS or not _lock_is_free(root / f"{owner}.lock"):
                continue
        _remove(child)


def _umask() -> int:
    """The process's umask, read without changing it where /proc tells it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # not thread-safe for a moment; only where /proc has no Umask line
    os.umask(mask)
    return mask


def _apply_umask(top: Path) -> None:
    """Give ``top`` (made private by mkdtemp) and its contents the modes the umask gives new files.

    Directories get ``0o777 & ~umask`` (keeping a setgid bit inherited from a
    shared parent); files ``0o666 & ~umask``, or ``0o777 & ~umask`` when the
    owner may execute them.  Symlinks are left alone.
    """
    mask = _umask()
    for dirpath, _, filenames in os.walk(top):
        st = os.lstat(dirpath)
        os.chmod(dirpath, (0o777 & ~mask) | (st.st_mode & stat.S_ISGID))
        for name in filenames:
            path = os.path.join(dirpath, name)
            st = os.lstat(path)
            if stat.S_ISREG(st.st_mode):
                os.chmod(path, (0o777 if st.st_mode & stat.S_IXUSR else 0o666) & ~mask)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _seal(tmp: Path, key: str, files: Sequence[str]) -> None:
    """The last step of a build in ``tmp``: modes, then the manifest of ``files``, written atomically."""
    records = {}
    for name in files:
        path = tmp / name
        if not path.is_file():
            raise SolverBuildError(f"the build of {key} did not produce {name}")
        digest, size = _file_digest(path)
        with open(path, "rb") as f:
            os.fsync(f.fileno())  # on disk before the manifest that vouches for it
        records[name] = {"sha256": digest, "size": size}
    _apply_umask(tmp)
    manifest = {
        "version": _MANIFEST_VERSION,
        "key": key,
        "id": uuid.uuid4().hex,
        "built": time.time(),
        "files": records,
    }
    part = tmp / f"{_COMPLETE_MARK}.part"
    with open(part, "w") as f:
        json.dump(manifest, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(part, tmp / _COMPLETE_MARK)
    _fsync_dir(tmp)


def _build_entry(root: Path, key: str, build: Callable[[Path, Path], None], files: Sequence[str]) -> None:
    """Build ``root/key`` in a temporary directory and rename it into place (the caller holds the lock).

    Whatever is at ``root/key`` (a damaged entry, a plain file) is moved aside
    to ``<key>.tmp-damaged-*`` first and then removed: a process that still has
    its library mapped keeps a valid mapping.
    """
    final = root / key
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f"{key}.tmp-", dir=root))
    except OSError as exc:
        raise SolverBuildError(f"cannot create a build directory in {root} ({exc.strerror}); set {CACHE_ENV}") from None
    aside = None
    try:
        build(tmp, final)
        _seal(tmp, key, files)
        if os.path.lexists(final):
            aside = root / f"{key}.tmp-damaged-{uuid.uuid4().hex[:8]}"
            os.rename(final, aside)
        os.rename(tmp, final)
        _fsync_dir(root)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise SolverBuildError(f"building {final} failed: {exc}") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if aside is not None:
        _remove(aside)  # what is left is removed by the next build of this key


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
        raise SolverBuildError(
            f"compiling the generated solver failed (make ocp_shared_lib, exit {make.returncode}):\n"
            + (make.stderr or make.stdout)[-3000:]
        )
    # The JSON names the export directory; point it at the final location.
    data = json.loads(json_file.read_text())
    data["code_export_directory"] = str(final)
    json_file.write_text(json.dumps(data))
    # The generated makefile's object files are not needed to load the solver.
    for obj in tmp.rglob("*.o"):
        obj.unlink()


# Taken now, beside the imports of the modules it hashes (see formulation_digest).
formulation_digest()
