"""Multirotor platform description: geometry, mass, propellers, motors and sensor.

A :class:`Platform` is immutable data, loaded from the YAML format of
``docs/formats.md`` (or from a shipped preset).  It derives everything the
model and the controller need from the parameters: the allocation matrix
``G`` (6 x n), the hover forces, the thrust limits and both kinds of bound on
the input ``u = gamma_dot`` (constant, and the state-dependent motor-torque
bound of the paper's eq. 9).

The parts are in :mod:`pnmpc.platform_parts`, the hover and linear
programmes in :mod:`pnmpc.allocation`, the file validator in
:mod:`pnmpc._platform_file`; their public names are importable from here.

All quantities are SI: m, s, kg, N, N m, rad.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields, is_dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import allocation
from ._platform_file import DEFAULT_GRAVITY, _exists, _path_text  # noqa: F401 - DEFAULT_GRAVITY re-exported
from ._yaml_io import is_file, load_yaml, parse_yaml, read_text_file  # noqa: F401 - load_yaml re-exported
from .errors import PlatformError, short_repr
from .platform_parts import (
    CameraIntrinsics,
    PlatformPreset,
    Propeller,
    Rotor,
    Sensor,
    rotation_zyx,
)

__all__ = [
    "CameraIntrinsics",
    "Platform",
    "PlatformPreset",
    "Propeller",
    "Rotor",
    "Sensor",
    "rotation_zyx",
]


@dataclass(frozen=True)
class Platform:
    """A multirotor with ``n >= 4`` rotors and one perception sensor.

    Build it with :meth:`from_yaml`, :meth:`preset` or :meth:`from_dict`; the
    constructor itself does not validate.

    Attributes
    ----------
    name : str
        The platform's identifier (file key `name`, docs/formats.md); the ``platform`` of ``summary.json``.
    mass : float
        Total mass ``m``, kg (file key `mass`, docs/formats.md).
    inertia : ndarray, shape (3, 3)
        Inertia ``J`` about the centre of mass, in B, kg m^2; symmetric positive definite, read-only
        (file key `inertia`, docs/formats.md).
    gravity : float
        ``g``, m/s^2: gravity is ``-g z_W`` (file key `gravity`, docs/formats.md).
    rotors : tuple of Rotor
        The ``n`` rotors in file order: rotor ``i`` is column ``i`` of ``G`` and entry ``i`` of ``gamma`` and ``u``.
    sensor : Sensor
        The perception sensor, fixed in B (file key `sensor`, docs/formats.md).
    source : str
        Where it was read from (a file path, ``preset:<name>``, ``<string>`` or ``<dict>``), named in errors;
        equality, the hash and :meth:`fingerprint` ignore it.
    """

    name: str
    mass: float  # kg
    inertia: np.ndarray  # J, kg m^2, shape (3, 3), symmetric positive definite
    gravity: float  # g, m/s^2
    rotors: tuple[Rotor, ...]
    sensor: Sensor
    source: str = field(default="<dict>", compare=False)  # file it was read from

    # ------------------------------------------------------------ constructors
    @classmethod
    def preset(cls, name: str | PlatformPreset) -> Platform:
        """Load a shipped preset, e.g. ``"quad_x"`` or ``"hex_tilted"``.

        Parameters
        ----------
        name : str or PlatformPreset
            The preset's name (a :class:`PlatformPreset` value); another raises :class:`PlatformError`.
        """
        try:
            if not isinstance(name, (PlatformPreset, str)):  # Enum's own error would repr the whole value
                raise ValueError
            preset = PlatformPreset(name.value if isinstance(name, PlatformPreset) else name)
        except ValueError:
            allowed = ", ".join(p.value for p in PlatformPreset)
            raise PlatformError(f"unknown platform preset {short_repr(name)}; allowed: {allowed}") from None
        ref = resources.files("pnmpc") / "presets" / f"{preset.value}.yaml"
        return cls.from_yaml_text(ref.read_text(), source=f"preset:{preset.value}")

    @classmethod
    def from_yaml(cls, path: str | Path) -> Platform:
        """Load and validate a platform file (format in ``docs/formats.md``).

        The file must be a regular file of at most 1 MiB of UTF-8 text
        (:func:`pnmpc._yaml_io.read_text_file`); anything else raises
        :class:`PlatformError`.

        Parameters
        ----------
        path : str or Path
            The platform file; it becomes the platform's ``source``.
        """
        path = Path(path)
        text = read_text_file(path, PlatformError, "platform file")
        return cls.from_yaml_text(text, source=str(path))

    @classmethod
    def from_yaml_text(cls, text: str | bytes, source: str = "<string>") -> Platform:
        """Parse YAML text (safe loader, bounded: :func:`pnmpc._yaml_io.load_yaml`) and validate it.

        ``text`` may also be UTF-8 ``bytes``.  Every failure is a :class:`PlatformError`.

        Parameters
        ----------
        text : str or bytes
            The platform file's YAML: at most 2**20 bytes, or characters for a ``str``.
        source : str, optional
            Where the text came from: named in the errors and kept as the platform's ``source``.
        """
        data = parse_yaml(text, source, PlatformError)
        return cls.from_dict(data, source=source)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> Platform:
        """Validate a mapping with the platform file's keys.

        Parameters
        ----------
        data : mapping
            The platform file's content as parsed YAML (``docs/formats.md``).
        source : str, optional
            Where the data came from: named in the errors and kept as the platform's ``source``.

        Raises
        ------
        PlatformError
            Naming ``source`` and the key.
        """
        from ._platform_file import PlatformParser

        return PlatformParser(source).parse(data)

    @classmethod
    def from_spec(cls, spec: str | Path | Platform) -> Platform:
        """A preset name, a platform file path, or an existing platform.

        Parameters
        ----------
        spec : str, Path, PlatformPreset or Platform
            A platform is returned as it is; a preset's name loads the preset (before any file of that name);
            anything else is read as a platform file (:meth:`from_yaml`).
        """
        if isinstance(spec, Platform):
            return spec
        if isinstance(spec, PlatformPreset):
            return cls.preset(spec)
        text = str(spec)
        if text in {p.value for p in PlatformPreset}:
            return cls.preset(text)
        if not is_file(text) and not _exists(text):
            allowed = ", ".join(p.value for p in PlatformPreset)
            raise PlatformError(f"{_path_text(text)}: no such platform file, and not a preset (presets: {allowed})")
        return cls.from_yaml(text)

    # ------------------------------------------------------------ basic sizes
    @property
    def n_rotors(self) -> int:
        """Number of rotors ``n``."""
        return len(self.rotors)

    @property
    def weight(self) -> float:
        """``m g``, in N."""
        return self.mass * self.gravity

    # ------------------------------------------------------------ per-rotor arrays
    def _per_rotor(self, attr: str) -> np.ndarray:
        return np.array([getattr(r.propeller, attr) for r in self.rotors])

    @property
    def thrust_coefficients(self) -> np.ndarray:
        """``c_f`` per rotor, N/(rad/s)^2, shape (n,)."""
        return self._per_rotor("thrust_coefficient")

    @property
    def drag_coefficients(self) -> np.ndarray:
        """``c_tau`` per rotor, N m/(rad/s)^2, shape (n,)."""
        return self._per_rotor("drag_coefficient")

    @property
    def rotor_inertias(self) -> np.ndarray:
        """``J_r`` per rotor, kg m^2, shape (n,)."""
        return self._per_rotor("rotor_inertia")

    @property
    def speed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Admissible rotor speeds ``(w_min, w_upper)``, rad/s, each shape (n,)."""
        return self._per_rotor("speed_min"), self._per_rotor("speed_upper")

    @property
    def torque_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Motor torque limits ``(tau_min, tau_max)``, N m, each shape (n,)."""
        return self._per_rotor("torque_min"), self._per_rotor("torque_max")

    @property
    def spins(self) -> np.ndarray:
        """Spin direction ``s_i`` per rotor, shape (n,)."""
        return np.array([r.spin for r in self.rotors], dtype=float)

    # ------------------------------------------------------------ allocation
    def allocation_matrix(self) -> np.ndarray:
        """Force/moment allocation matrix ``G``, shape (6, n).

        ``G[0:3, i] = a_i`` and ``G[3:6, i] = r_i x a_i - s_i kappa_i a_i``
        (the reaction moment of the propeller drag).
        """
        cols = []
        for r in self.rotors:
            moment = np.cross(r.position, r.axis) - r.spin * r.propeller.kappa * r.axis
            cols.append(np.concatenate([r.axis, moment]))
        return np.array(cols).T

    def allocation_rank(self, tol: float = 1e-9) -> int:
        """``rank(G)``: 4 for collinear quadrotors, up to 6 for tilted rotors.

        Parameters
        ----------
        tol : float, optional
            Singular values of ``G`` at or below it count as zero (``numpy.linalg.matrix_rank``).
        """
        return int(np.linalg.matrix_rank(self.allocation_matrix(), tol=tol))

    # ------------------------------------------------------------ thrust limits
    @property
    def thrust_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(gamma_min, gamma_max)`` from the speed limits (eq. 8), N, each (n,)."""
        return self._per_rotor("thrust_min"), self._per_rotor("thrust_max")

    def hover_thrusts(self) -> np.ndarray:
        """Propeller forces that hold a level hover, N, shape (n,).

        The minimum-norm forces with ``G gamma = [0, 0, m g, 0, 0, 0]`` inside
        the thrust limits.

        Raises
        ------
        PlatformError
            If no forces within the limits produce the hover wrench.
        """
        return self._hover_thrusts.copy()

    @cached_property
    def _hover_thrusts(self) -> np.ndarray:
        return allocation.hover_thrusts(self)

    def thrust_to_weight(self) -> float:
        """Largest vertical force at level attitude over the weight.

        Computed as a linear programme over the thrust box, with zero moment,
        so it is meaningful for tilted rotors too.
        """
        return allocation.max_vertical_force(self) / self.weight

    # ------------------------------------------------------------ motor model
    def speed_from_thrust(self, gamma: np.ndarray) -> np.ndarray:
        """Rotor speeds ``w = sqrt(f / c_f)``, rad/s, shape (n,).

        Parameters
        ----------
        gamma : array_like, shape (n,)
            Propeller forces ``f``, N; negative ones count as 0.
        """
        return np.sqrt(np.maximum(np.asarray(gamma, float), 0.0) / self.thrust_coefficients)

    def motor_time_constants(self, gamma: np.ndarray) -> np.ndarray:
        """Time constants of the rotor speeds at forces ``gamma``, s, shape (n,).

        ``J_r / (2 c_tau w)``: ``J_r w_dot = tau - c_tau w^2`` linearised at
        ``w``, torque held.  Slowest at low speed, fastest at the top of the thrust range
        (``thrust_bounds[1]``, where ``w = min(speed_max, sqrt(torque_max / c_tau))``).

        Parameters
        ----------
        gamma : array_like, shape (n,)
            Propeller forces, N (negative ones count as 0); a zero force gives an infinite time constant.
        """
        return self.rotor_inertias / (2.0 * self.drag_coefficients * self.speed_from_thrust(gamma))

    def thrust_from_speed(self, w: np.ndarray) -> np.ndarray:
        """Propeller forces ``f = c_f w^2``, N, shape (n,).

        Parameters
        ----------
        w : array_like, shape (n,)
            Rotor speeds, rad/s (not checked against the speed limits).
        """
        return self.thrust_coefficients * np.asarray(w, float) ** 2

    # ------------------------------------------------------------ identity
    def fingerprint(self) -> str:
        """SHA-256 of every parameter that changes the model (hex string)."""
        return self._fingerprint

    @cached_property
    def _fingerprint(self) -> str:
        # Every compared field of the records, found from their dataclass fields (a new
        # field of Platform, Rotor, Propeller, Sensor or CameraIntrinsics is keyed without
        # a hand-kept list); `source` (compare=False) only says where the file was.
        h = hashlib.sha256()
        _feed(h, self)
        return h.hexdigest()

    def __hash__(self) -> int:  # numpy fields make the generated hash fail
        return hash(self.fingerprint())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Platform) and self.fingerprint() == other.fingerprint()


def _feed(h: Any, value: Any) -> None:
    """Hash ``value``: a record field by field (name and value), a sequence item by item, numbers as float64."""
    if is_dataclass(value) and not isinstance(value, type):
        h.update(f"<{type(value).__name__}".encode())
        for f in fields(value):
            if f.compare:
                h.update(f" {f.name}=".encode())
                _feed(h, getattr(value, f.name))
        h.update(b">")
    elif isinstance(value, (tuple, list)):
        h.update(f"[{len(value)}".encode())
        for item in value:
            _feed(h, item)
    elif isinstance(value, str) or value is None:
        h.update(repr(value).encode())
    else:
        a = np.asarray(value, float)
        h.update(f"{a.shape}".encode())
        h.update(a.tobytes())
