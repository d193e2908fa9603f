"""The platform file's validator: raw ``yaml.safe_load`` data to a :class:`pnmpc.Platform`.

The format is that of ``docs/formats.md`` ("Platform file").  Every error is a
:class:`pnmpc.PlatformError` that names the file and the dotted key; the
records (:mod:`pnmpc.platform_parts`) check their own numbers and the parser
reports their errors at the file's key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._bounds import bound as _bound
from ._keyed_parser import KeyedParser, name_problem
from .errors import PlatformError, PnmpcError, short_repr
from .platform_parts import (
    CameraIntrinsics,
    Propeller,
    Rotor,
    Sensor,
    _readonly,
    rotation_zyx,
)

if TYPE_CHECKING:
    from .platform import Platform

DEFAULT_GRAVITY = 9.81  # m/s^2


def _exists(text: str) -> bool:
    try:
        return Path(text).exists()
    except (OSError, ValueError):  # a NUL character, or a name too long
        return False


def _path_text(text: str) -> str:
    return text if len(text) <= 200 else text[:100] + "..." + text[-60:]


_TOP_KEYS = {"name", "mass", "inertia", "gravity", "propeller", "rotors", "sensor"}
_REQUIRED_TOP = {"name", "mass", "inertia", "propeller", "rotors", "sensor"}
_PROPELLER_KEYS = {f.name for f in fields(Propeller)}
_ROTOR_KEYS = {"position", "axis", "spin"} | _PROPELLER_KEYS
_SENSOR_KEYS = {"position", "rotation_rpy_deg", "fov_half_angle_deg", "intrinsics"}


class PlatformParser(KeyedParser):
    """Validates the raw YAML mapping; every error names the file and the key."""

    error = PlatformError

    def vector(self, value: Any, key: str, name: str, length: int = 3) -> np.ndarray:
        """``length`` numbers, each in the range ``name`` of :data:`pnmpc._bounds.BOUNDS`."""
        return np.array(self.quantities(value, key, name, length))

    def parse(self, data: Any) -> Platform:
        from .platform import Platform

        if data is None:
            raise self.fail("name", "the platform file is empty")
        top = self.mapping(data, "", _TOP_KEYS, _REQUIRED_TOP)
        name = top["name"]
        if problem := name_problem(name):
            raise self.fail("name", problem)
        mass = self.quantity(top["mass"], "mass")
        inertia = self.inertia(top["inertia"])
        gravity = self.quantity(top.get("gravity", DEFAULT_GRAVITY), "gravity")
        defaults = self.mapping(top["propeller"], "propeller", _PROPELLER_KEYS, set())
        rotors_raw = top["rotors"]
        if not isinstance(rotors_raw, Sequence) or isinstance(rotors_raw, (str, bytes)):
            raise self.fail("rotors", "must be a list of rotors")
        count = _bound("rotor_count")
        if len(rotors_raw) < count.lo:
            raise self.fail("rotors", f"needs at least {count.lo} rotors, got {len(rotors_raw)}")
        if len(rotors_raw) > count.hi:
            raise self.fail("rotors", f"at most {count.hi} rotors, got {len(rotors_raw)}")
        rotors = tuple(self.rotor(r, i, defaults) for i, r in enumerate(rotors_raw))
        sensor = self.sensor(top["sensor"])
        platform = Platform(
            name=name,
            mass=mass,
            inertia=inertia,
            gravity=gravity,
            rotors=rotors,
            sensor=sensor,
            source=self.source,
        )
        platform.hover_thrusts()  # raises when the platform cannot hover
        return platform

    def inertia(self, value: Any) -> np.ndarray:
        key = "inertia"
        is_list = isinstance(value, Sequence) and not isinstance(value, (str, bytes))
        if is_list and len(value) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            J = np.diag(self.vector(value, key, "inertia"))
        elif is_list and len(value) == 3:
            J = np.array([self.vector(row, f"{key}[{i}]", "inertia") for i, row in enumerate(value)])
        else:
            raise self.fail(key, "must be 3 diagonal values or a 3x3 list of lists, kg m^2")
        if not np.allclose(J, J.T, rtol=1e-9, atol=1e-12):
            raise self.fail(key, "must be symmetric")
        smallest = float(np.min(np.linalg.eigvalsh(J)))
        if smallest <= 0:
            raise self.fail(key, "must be positive definite")
        low = _bound("inertia_eigenvalue")
        if not low.contains(smallest):
            raise self.fail(key, f"its smallest principal moment must be in {low.text()}, got {smallest:.3g}")
        return _readonly(J)

    def rotor(self, value: Any, index: int, defaults: Mapping) -> Rotor:
        key = f"rotors[{index}]"
        raw = self.mapping(value, key, _ROTOR_KEYS, {"position", "axis", "spin"})
        position = self.vector(raw["position"], f"{key}.position", "rotor_position")
        axis = self.vector(raw["axis"], f"{key}.axis", "rotor_axis")
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise self.fail(f"{key}.axis", "must be a non-zero vector")
        spin = raw["spin"]
        if isinstance(spin, bool) or not isinstance(spin, (int, float)) or spin not in (1, -1):
            raise self.fail(f"{key}.spin", f"must be +1 or -1, got {short_repr(spin)}")
        values, origin = {}, {}
        for name in sorted(_PROPELLER_KEYS):
            if name in raw:
                where, v = f"{key}.{name}", raw[name]
            elif name in defaults:
                where, v = f"propeller.{name}", defaults[name]
            else:
                raise self.fail(f"propeller.{name}", f"missing (not in 'propeller' nor in {key})")
            values[name] = v
            origin[name] = where
        try:
            prop = Propeller(**values)  # checks its ranges and its limits against each other
        except PnmpcError as exc:
            raise self.fail(origin.get(exc.field or "", key), exc.reason) from None
        return Rotor(
            position=_readonly(position),
            axis=_readonly(axis / norm),
            spin=int(spin),
            propeller=prop,
        )

    def sensor(self, value: Any) -> Sensor:
        raw = self.mapping(value, "sensor", _SENSOR_KEYS, {"position", "rotation_rpy_deg", "fov_half_angle_deg"})
        position = self.vector(raw["position"], "sensor.position", "sensor_position")
        rpy = np.radians(self.vector(raw["rotation_rpy_deg"], "sensor.rotation_rpy_deg", "sensor_rotation_deg"))
        alpha_deg = self.quantity(raw["fov_half_angle_deg"], "sensor.fov_half_angle_deg", "fov_half_angle_deg")
        intrinsics = None
        if raw.get("intrinsics") is not None:
            intrinsics = self.record(CameraIntrinsics, raw["intrinsics"], "sensor.intrinsics")
        return Sensor(
            position=_readonly(position),
            rotation=_readonly(rotation_zyx(*rpy)),
            fov_half_angle=math.radians(alpha_deg),
            intrinsics=intrinsics,
        )
