"""A directory store whose entries are built atomically, under a lock, and used only once verified.

``atomic_build(root, key, build, files)`` returns ``root/key``.  On a miss it
runs ``build`` in a private ``root/<key>.tmp-*`` directory under
``flock(root/<key>.lock)``, writes the manifest (sha256 and size of every one
of ``files``, then ``pnmpc-build.json``, each fsync-ed) and renames the
directory into place, so two processes that build one key at once neither
corrupt nor duplicate each other, and an interrupted build leaves nothing that
looks complete.  A hit is used only when its files match its manifest; a
damaged entry is rebuilt in place under the lock, or refused with a
:class:`~pnmpc.errors.SolverBuildError` that names the directory to delete.
Finished entries get the permissions of the umask (``mkdtemp`` makes them
private), so one user's cache can be shared; ``.tmp-*`` directories left by a
killed build are removed by the next build.

The generated solvers (:mod:`pnmpc._solver_cache`) and the compiled step
extension (:mod:`pnmpc._stepper`) are stored this way.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import shutil
import stat
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from . import _acados
from .errors import SolverBuildError

__all__ = ["CACHE_ENV", "atomic_build", "entry_id", "verify_entry"]

#: The environment variable naming the cache's root (``pnmpc._solver_cache.cache_root``).
CACHE_ENV = "PNMPC_CACHE_DIR"
_COMPLETE_MARK = "pnmpc-build.json"  # the manifest; its presence marks a complete build
_MANIFEST_VERSION = 1
# A `<key>.tmp-*` directory of another key is removed when it is this old and its lock is free.
_STALE_TMP_SECONDS = 3600.0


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
