"""The CPython binding of the batched step, compiled once into the cache.

``csrc/pnmpc_stepper.c`` is a small extension module that calls a generated
solver's batched step through a function pointer, without ctypes (see its
header for why).  It does not depend on the solver, so one build serves every
controller: it lives in ``$PNMPC_CACHE_DIR/stepper/<key>``, keyed by its
source, the interpreter's ABI and the numpy version, and is built with the
same lock-and-rename scheme as the solvers (with the interface header
that :mod:`pnmpc._step_abi` generates, also part of the key), and verified against its
manifest before it is imported (a truncated or deleted library is rebuilt).

Where the interpreter's C headers are missing (a Python without its ``-dev``
package), :func:`load_stepper_module` raises :class:`StepperUnavailable` and
the controller keeps the ctypes binding (``StepBinding.AUTO``).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import subprocess
import sys
import sysconfig
from functools import lru_cache
from importlib import resources
from pathlib import Path
from types import ModuleType

from . import _build_store, _solver_cache, _step_abi
from .errors import StepperUnavailable  # defined in errors.py; importable from here as before

_MODULE = "_pnmpc_stepper"
_SOURCE = "csrc/pnmpc_stepper.c"
_CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-Wall", "-Werror=implicit-function-declaration")


def _include_dirs() -> list[str]:
    import numpy as np

    python_include = sysconfig.get_paths()["include"]
    if not (Path(python_include) / "Python.h").exists():
        raise StepperUnavailable(
            f"the CPython headers are missing ({python_include}/Python.h; Debian: apt-get install python3-dev)"
        )
    return [python_include, np.get_include()]


def _key(source: bytes, header: bytes) -> str:
    import numpy as np

    h = hashlib.sha256(source)
    h.update(header)
    for part in (sysconfig.get_config_var("EXT_SUFFIX") or "", sys.version, np.__version__, " ".join(_CFLAGS)):
        h.update(part.encode())
    return h.hexdigest()[:20]


@lru_cache(maxsize=1)
def load_stepper_module() -> ModuleType:
    """Build (once per cache) and import the ``_pnmpc_stepper`` extension."""
    source = (resources.files("pnmpc") / _SOURCE).read_bytes()
    header = _step_abi.c_header().encode()
    includes = _include_dirs()
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    filename = _MODULE + suffix

    def build(tmp: Path, final: Path) -> None:
        (tmp / "pnmpc_stepper.c").write_bytes(source)
        (tmp / _step_abi.HEADER_NAME).write_bytes(header)
        cmd = ["gcc", *_CFLAGS, *(f"-I{d}" for d in includes), "pnmpc_stepper.c", "-o", filename]
        done = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if done.returncode != 0:
            raise StepperUnavailable(
                f"compiling the CPython step binding failed ({' '.join(cmd)}, exit {done.returncode}):\n"
                + done.stderr[-3000:]
            )

    root, key = _solver_cache.cache_root() / "stepper", _key(source, header)
    directory, _, _ = _build_store.atomic_build(root, key, build, (filename,))
    try:
        return _import(directory / filename)
    except (ImportError, OSError):
        pass
    # It matches its manifest and still does not import: rebuild it once.
    directory, _, _ = _build_store.atomic_build(root, key, build, (filename,), reject=_build_store.entry_id(directory))
    try:
        return _import(directory / filename)
    except (ImportError, OSError) as exc:
        raise StepperUnavailable(
            f"the CPython step binding {directory / filename} does not import ({exc}); delete {directory}"
        ) from exc


def _import(path: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(_MODULE, str(path))
    spec = importlib.util.spec_from_file_location(_MODULE, str(path), loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module
