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
import platform
import shutil
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import ModuleType

from .errors import SolverBuildError

_LIBRARIES = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so", "libacados.so")


@dataclass(frozen=True)
class LeanRTIBuild:
    """The machine code of one libacados build that the lean RTI driver was read from.

    ``tools/derive-rti-offset`` prints this record for a libacados.so.  The
    lean driver (``csrc/pnmpc_lean_rti.c``) runs only where the code mapped in
    this process matches one record byte for byte (:func:`lean_rti_feedback_call`).

    Attributes
    ----------
    release : str
        Which acados this is (documentation only).
    rti_size : int
        Length of ``ocp_nlp_sqp_rti`` in bytes (its ELF symbol size).
    rti_sha256 : str
        SHA-256 of those bytes.
    feedback_call : int
        Byte offset, inside ``ocp_nlp_sqp_rti``, of the ``call rel32`` to the
        static ``ocp_nlp_sqp_rti_feedback_step``; > 0.
    feedback_size : int
        Length of ``ocp_nlp_sqp_rti_feedback_step`` in bytes.
    feedback_sha256 : str
        SHA-256 of those bytes.

    Notes
    -----
    No operand needs masking: libacados is position-independent code without
    text relocations (``tools/derive-rti-offset`` refuses a build that has
    one in either function), so the loader maps these bytes unchanged, and
    the ``rel32`` operands of their calls (to PLT stubs, and to the feedback
    step) are distances inside the library, the same at any load address.
    """

    release: str
    rti_size: int
    rti_sha256: str
    feedback_call: int
    feedback_size: int
    feedback_sha256: str


# The builds whose ocp_nlp_sqp_rti() the lean RTI driver was read from
# (tools/derive-rti-offset; docs/design.md, "The lean RTI driver's guard").
_LEAN_RTI_BUILDS: tuple[LeanRTIBuild, ...] = (
    LeanRTIBuild(
        release="comma-deps-acados 0.2.2.post92, linux x86_64",
        rti_size=604,
        rti_sha256="a85cee2dbffcd36ea7420b74ed5227c25a53b9954649314830d7ad32964ca5ad",
        feedback_call=0x159,
        feedback_size=928,
        feedback_sha256="6fa45cb2c0964ecae863a131fb867560e57c23ab272d9003929915da6800b503",
    ),
)

_RTI_SYMBOL = "ocp_nlp_sqp_rti"
_X86_CALL_REL32 = 0xE8


class LeanRTIWarning(RuntimeWarning):
    """The lean RTI driver is disabled: the mapped libacados code is not a checked build."""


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
def preload_libraries() -> None:
    """Load the acados libraries of :func:`acados_root` with ``RTLD_GLOBAL`` (once)."""
    root = acados_root()
    lib_dir = root / "lib"
    for name in _LIBRARIES:
        path = lib_dir / name
        if not path.exists():
            raise SolverBuildError(f"acados library {path} is missing (ACADOS_SOURCE_DIR={root})")
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)


@lru_cache(maxsize=1)
def acados_template() -> ModuleType:
    """Import ``acados.acados_template`` with the environment it needs."""
    root = acados_root()
    os.environ.setdefault("ACADOS_SOURCE_DIR", str(root))
    import acados

    template_dir = Path(acados.__file__).resolve().parent / "acados_template"
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", str(template_dir))
    preload_libraries()
    # acados_template prints a CasADi version warning on import; it is noise here.
    with contextlib.redirect_stdout(io.StringIO()):
        from acados import acados_template as at
    return at


class _DlInfo(ctypes.Structure):
    _fields_ = [
        ("dli_fname", ctypes.c_char_p),
        ("dli_fbase", ctypes.c_void_p),
        ("dli_sname", ctypes.c_char_p),
        ("dli_saddr", ctypes.c_void_p),
    ]


def _readable(start: int, size: int) -> bool:
    """Whether ``[start, start + size)`` lies in one readable mapping of this process (Linux)."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return False
    for line in maps.splitlines():
        span, perms = line.split()[:2]
        lo, hi = (int(v, 16) for v in span.split("-"))
        if lo <= start and start + size <= hi:
            return perms.startswith("r")
    return False


def _mapped_rti_entry() -> tuple[int, str] | None:
    """The address of ``ocp_nlp_sqp_rti`` that a generated solver binds to, and the file it is mapped from.

    The solver library's reference resolves through the global scope first
    (the program, then libraries opened with ``RTLD_GLOBAL`` in load order),
    which is where ``dlsym(RTLD_DEFAULT)`` looks: an earlier libacados there
    wins over pnmpc's, whatever file ``acados_root()`` names.
    """
    try:
        scope = ctypes.CDLL(None)
        address = ctypes.cast(getattr(scope, _RTI_SYMBOL), ctypes.c_void_p).value
        dladdr = scope.dladdr
    except (AttributeError, OSError):
        return None
    dladdr.argtypes = [ctypes.c_void_p, ctypes.POINTER(_DlInfo)]
    dladdr.restype = ctypes.c_int
    info = _DlInfo()
    if not address or not dladdr(address, ctypes.byref(info)) or not info.dli_fname:
        return None
    return address, os.fsdecode(info.dli_fname)


def _read_mapped(address: int, size: int) -> bytes | None:
    """``size`` bytes of this process's memory at ``address``, or None where they are not all readable."""
    return ctypes.string_at(address, size) if _readable(address, size) else None


def match_lean_rti_build(
    entry: int,
    read: Callable[[int, int], bytes | None] = _read_mapped,
    builds: Sequence[LeanRTIBuild] | None = None,
) -> LeanRTIBuild | None:
    """The checked build whose code is at ``entry``, or None.

    Parameters
    ----------
    entry : int
        Address of ``ocp_nlp_sqp_rti`` (in this process, or any address space
        that ``read`` reads).
    read : callable
        ``read(address, size)`` -> the bytes there, or None where unreadable.
    builds : sequence of LeanRTIBuild, optional
        The candidates; default the builds pnmpc was checked against.

    Returns
    -------
    LeanRTIBuild or None
        The build whose ``ocp_nlp_sqp_rti`` and feedback step both hash to its
        record, the feedback step found where that build's call points.
    """
    for build in _LEAN_RTI_BUILDS if builds is None else builds:
        code = read(entry, build.rti_size)
        if code is None or hashlib.sha256(code).hexdigest() != build.rti_sha256:
            continue
        call = code[build.feedback_call : build.feedback_call + 5]
        if len(call) != 5 or call[0] != _X86_CALL_REL32:
            continue
        target = entry + build.feedback_call + 5 + int.from_bytes(call[1:], "little", signed=True)
        feedback = read(target, build.feedback_size)
        if feedback is not None and hashlib.sha256(feedback).hexdigest() == build.feedback_sha256:
            return build
    return None


@lru_cache(maxsize=1)
def lean_rti_feedback_call() -> int:
    """Where the lean RTI driver finds acados's feedback step in the libacados mapped in this process.

    Loads the acados libraries (as :func:`acados_template` does), then checks
    the machine code that a generated solver will call, not a file:
    ``ocp_nlp_sqp_rti`` as resolved in the process's global symbol scope
    must be mapped from ``acados_root()/lib/libacados.so`` (whose headers the
    solver is compiled with), and its bytes, and those of the static feedback
    step its call points to, must hash to a build in ``_LEAN_RTI_BUILDS``
    (see :func:`match_lean_rti_build`).  Once per process; the global scope
    keeps its first ``ocp_nlp_sqp_rti``, so the answer cannot go stale.

    Returns
    -------
    int
        The byte offset of the feedback-step call inside ``ocp_nlp_sqp_rti``
        (``PNMPC_RTI_FEEDBACK_CALL`` of the generated code), or 0: then
        acados's own driver runs every step, and a :class:`LeanRTIWarning`
        says why, except where no checked build is possible (not Linux x86_64).

    Notes
    -----
    A new acados release: ``tools/derive-rti-offset`` prints its record;
    check by reading acados's ``ocp_nlp_sqp_rti()`` that
    ``csrc/pnmpc_lean_rti.c`` still makes the same calls, then add the record
    (docs/design.md).
    """
    if sys.platform != "linux" or platform.machine() != "x86_64":
        return 0
    own = acados_root() / "lib" / "libacados.so"
    try:
        preload_libraries()
    except SolverBuildError:
        return 0
    mapped = _mapped_rti_entry()
    if mapped is None:
        return _lean_rti_disabled(f"{_RTI_SYMBOL} is not in the process's global symbol scope")
    entry, fname = mapped
    try:
        same_file = os.path.samefile(fname, own)
    except OSError:
        same_file = False
    if not same_file:
        return _lean_rti_disabled(f"{_RTI_SYMBOL} is mapped from {fname}, not from {own}")
    build = match_lean_rti_build(entry)
    if build is None:
        return _lean_rti_disabled(
            f"the machine code of {_RTI_SYMBOL} mapped from {fname} is not a build it was checked against "
            "(tools/derive-rti-offset derives the record for a new acados release)"
        )
    return build.feedback_call


def _lean_rti_disabled(reason: str) -> int:
    warnings.warn(
        f"pnmpc: the lean RTI driver is disabled, acados's driver runs every step: {reason}",
        LeanRTIWarning,
        stacklevel=3,
    )
    return 0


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
