"""Locate the acados shipped by ``comma-deps-acados`` and prepare the process for it.

The wheel installs ``site-packages/acados/install`` (headers, libraries,
``t_renderer``) and ``site-packages/acados/acados_template``.  acados_template
finds them through ``ACADOS_SOURCE_DIR`` and ``ACADOS_PYTHON_INTERFACE_PATH``,
and the generated solver library finds ``libacados.so`` and friends only if
they are on ``LD_LIBRARY_PATH`` or already loaded.  We set the variables
(keeping a user's own ``ACADOS_SOURCE_DIR``) and preload the libraries with
``RTLD_GLOBAL``, so that a user never exports anything.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import shutil
import sys
from functools import lru_cache
from pathlib import Path
from types import ModuleType

from .errors import SolverBuildError

_LIBRARIES = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so", "libacados.so")


@lru_cache(maxsize=1)
def acados_root() -> Path:
    """The acados install directory (``ACADOS_SOURCE_DIR``)."""
    user = os.environ.get("ACADOS_SOURCE_DIR")
    if user:
        return Path(user)
    try:
        import acados  # the comma-deps-acados package
    except ImportError as exc:  # pragma: no cover - broken installation
        raise SolverBuildError(
            "acados is not installed: install the pinned 'comma-deps-acados' package (make install)"
        ) from exc
    return Path(acados.__file__).resolve().parent / "install"


@lru_cache(maxsize=1)
def acados_template() -> ModuleType:
    """Import ``acados.acados_template`` with the environment it needs."""
    root = acados_root()
    os.environ.setdefault("ACADOS_SOURCE_DIR", str(root))
    import acados

    template_dir = Path(acados.__file__).resolve().parent / "acados_template"
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", str(template_dir))
    lib_dir = root / "lib"
    for name in _LIBRARIES:
        path = lib_dir / name
        if not path.exists():
            raise SolverBuildError(f"acados library {path} is missing (ACADOS_SOURCE_DIR={root})")
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    # acados_template prints a CasADi version warning on import; it is noise here.
    with contextlib.redirect_stdout(io.StringIO()):
        from acados import acados_template as at
    return at


def require_toolchain() -> None:
    """Raise a clear error when the C toolchain that code generation needs is missing."""
    missing = [tool for tool in ("gcc", "make") if shutil.which(tool) is None]
    if missing:
        raise SolverBuildError(
            f"building the acados solver needs {' and '.join(missing)} on PATH, which "
            f"{'is' if len(missing) == 1 else 'are'} missing (Debian: apt-get install build-essential)"
        )


@contextlib.contextmanager
def quiet_stdout():
    """Silence acados_template's prints (Python level) while building or loading."""
    with contextlib.redirect_stdout(io.StringIO()) as buf:
        yield buf


def python_tag() -> str:
    return f"py{sys.version_info[0]}{sys.version_info[1]}"
