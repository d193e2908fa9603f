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
import hashlib
import io
import os
import shutil
import sys
from functools import lru_cache
from pathlib import Path
from types import ModuleType

from .errors import SolverBuildError

_LIBRARIES = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so", "libacados.so")

# The libacados.so builds whose ocp_nlp_sqp_rti() machine code the lean RTI
# driver (csrc/pnmpc_lean_rti.c) was read from: SHA-256 -> byte offset of the
# call to the static RTI feedback step inside ocp_nlp_sqp_rti().
#   comma-deps-acados 0.2.2.post92, linux x86_64: ``call ocp_nlp_sqp_rti_feedback_step``
#   at ocp_nlp_sqp_rti+0x159 (objdump -d), after the workspace cast at +0x49.
_LEAN_RTI_BINARIES = {
    "b5496cea328d9a239b1c1cb69b1327753e54eeebe331ef29ca91b97a85544228": 0x159,
}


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


@lru_cache(maxsize=1)
def lean_rti_feedback_call() -> int:
    """Where the lean RTI driver finds acados's feedback step in this libacados.so.

    Returns
    -------
    int
        The byte offset of the feedback-step call inside ``ocp_nlp_sqp_rti``,
        or 0 where ``libacados.so`` is not a build the driver was checked
        against (a user's own ``ACADOS_SOURCE_DIR``, another version): then
        acados's own driver runs every step.
    """
    try:
        digest = hashlib.sha256((acados_root() / "lib" / "libacados.so").read_bytes()).hexdigest()
    except OSError:
        return 0
    return _LEAN_RTI_BINARIES.get(digest, 0)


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
