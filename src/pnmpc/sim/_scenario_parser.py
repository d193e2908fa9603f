"""The scenario file's validator: raw ``yaml.safe_load`` data to a :class:`pnmpc.sim.scenario.Scenario`.

The keys of each section are the fields of its record
(:mod:`pnmpc.sim.scenario_records`), which check their own values; this
module adds what no single record can check (the platform, conversions such as
``attitude_deg``, and the checks across sections).  Every error names the
file and the dotted key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, cast

from .._bounds import BOUNDS, FieldValueError, vector3
from .._fields import section_keys
from .._keyed_parser import KeyedParser, name_and_description
from .._yaml_io import is_file
from ..errors import ScenarioError, short_repr
from ..options import CBetaWeightLaw, CostWeights
from ..platform import Platform, PlatformPreset
from .motions import Motion, motion_from_spec
from .parts import CameraModel, PlantEngine
from .plant import EstimateNoise, Gust, PlantDisturbances
from .reference import (
    FollowCentroidReference,
    FollowFeatureReference,
    HoverReference,
    ReferenceType,
)
from .scenario import Scenario, check_features_visible, check_fov_margin, steps_problem
from .scenario_records import (
    SCENARIO_TERMINAL_SCALE,
    CameraConfig,
    ControllerConfig,
    InitialState,
    PlantConfig,
    PredictorConfig,
    ReferenceConfig,
)

_REQUIRED_TOP = {"name", "platform", "duration_s", "control_rate_hz", "features", "reference"}
_REFERENCE_KEYS = {
    ReferenceType.FOLLOW_FEATURE: (FollowFeatureReference, {"offset"}),
    ReferenceType.FOLLOW_CENTROID: (FollowCentroidReference, {"offset"}),
    ReferenceType.HOVER: (HoverReference, {"position"}),
}
# The plant section: PlantConfig's keys and these fields of PlantDisturbances, with their ranges.
_NOISE_VECTORS = ("position", "velocity", "attitude", "angular_rate")
_SCALE_KEYS = ("mass_scale", "thrust_coefficient_scale", "drag_coefficient_scale", "rotor_inertia_scale")
_DISTURBANCE_KEYS = {*_SCALE_KEYS, "inertia_scale", "linear_drag", "rotor_inertia_effects", "gust", "estimate_noise"}
Vec3 = tuple[float, float, float]


class ScenarioParser(KeyedParser):
    """Validates the raw mapping; every error names the file and the key."""

    error = ScenarioError

    def __init__(self, source: str, base_dir: Path | None):
        super().__init__(source)
        self.base_dir = base_dir

    # ------------------------------------------------------------ primitives
    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"must be true or false, got {short_repr(value)}")
        return value

    def vector(self, value: Any, key: str, name: str | None = None, *, scalar_ok: bool = False) -> Vec3:
        """3 numbers in the range ``name`` (default ``key``) of ``pnmpc._bounds.BOUNDS`` (or one, if ``scalar_ok``)."""
        try:
            return cast(Vec3, vector3(value, BOUNDS[key if name is None else name], "", scalar_ok=scalar_ok))
        except FieldValueError as exc:
            raise self.fail(key + exc.field, exc.reason) from None

    def yaw(self, raw: Mapping, key: str) -> dict[str, float]:
        if "yaw" in raw and "yaw_deg" in raw:
            raise self.fail(f"{key}.yaw_deg", "give 'yaw' (rad) or 'yaw_deg', not both")
        if "yaw_deg" in raw:
            return {"yaw": math.radians(self.quantity(raw["yaw_deg"], f"{key}.yaw_deg", "reference.yaw_deg"))}
        return {}

    # ------------------------------------------------------------ sections
    def parse(self, data: Any) -> Scenario:
        if data is None:
            raise self.fail("name", "the scenario file is empty")
        top = self.mapping(data, "", section_keys(Scenario))
        missing = sorted(_REQUIRED_TOP - set(top))
        if missing:
            hint = " (a preset such as quad_x, or a platform file)" if missing[0] == "platform" else ""
            raise self.fail(missing[0], f"missing required key{hint}")
        name, description = name_and_description(top, self.fail)
        if top["platform"] is None:
            raise self.fail("platform", "missing value (a preset such as quad_x, or a platform file)")
        platform = _resolve_platform(top["platform"], "platform", self.base_dir, self.source)
        duration = self.field_value(Scenario, "duration_s", top["duration_s"], "duration_s")
        rate = self.field_value(Scenario, "control_rate_hz", top["control_rate_hz"], "control_rate_hz")
        problem = steps_problem(duration, rate)
        if problem:
            raise self.fail("duration_s", problem)
        seed = self.field_value(Scenario, "seed", top.get("seed", 0), "seed")
        camera = self.record(CameraConfig, top.get("camera", {}), "camera")
        specs, motions = self.features(top["features"])
        reference = self.reference(top["reference"], len(motions))
        controller = self.controller(top.get("controller", {}))
        if controller.horizon_s / controller.horizon_steps < 1.0 / rate - 1e-12:
            raise self.fail(
                "control_rate_hz",
                f"the control period 1/{rate:g} s must not exceed the shooting interval "
                f"horizon_s / horizon_steps = {controller.horizon_s / controller.horizon_steps:g} s",
            )
        scenario = Scenario(
            name=name,
            description=description.strip(),
            source=self.source,
            platform=platform,
            duration_s=duration,
            control_rate_hz=rate,
            seed=seed,
            camera=camera,
            features=motions,
            feature_specs=specs,
            reference=reference,
            controller=controller,
            initial=self.initial(top.get("initial", {})),
            predictor=self.record(PredictorConfig, top.get("predictor", {}), "predictor"),
            plant=self.plant(top.get("plant", {})),
        )
        if scenario.camera.model is CameraModel.RENDERED and scenario.plant.engine is not PlantEngine.MUJOCO:
            raise self.fail("camera.model", "rendered needs plant.engine: mujoco (the images come from its scene)")
        if scenario.camera.model is CameraModel.RENDERED and scenario.camera.dropout > 0.0:
            # Not silently ignored: the rendered camera's dropouts are the detector's own failures.
            raise self.fail(
                "camera.dropout", "must be 0 with camera.model: rendered (its dropouts are failed detections)"
            )
        check_features_visible(scenario, self.source)
        check_fov_margin(scenario, self.source)
        return scenario

    def features(self, value: Any) -> tuple[tuple[Mapping, ...], tuple[Motion, ...]]:
        if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) == 0:
            raise self.fail("features", f"must be a list of one or more motion specs, got {short_repr(value)}")
        if len(value) > BOUNDS["feature_count"].hi:
            raise self.fail("features", f"at most {BOUNDS['feature_count'].hi} features, got {len(value)}")
        # The motion records check their own numbers (ranges features.<key> in pnmpc._bounds).
        motions = tuple(motion_from_spec(spec, where=self.source, key=f"features[{i}]") for i, spec in enumerate(value))
        return tuple(MappingProxyType(dict(s)) for s in value), motions

    def reference(self, value: Any, n_features: int) -> ReferenceConfig:
        if not isinstance(value, Mapping) or "type" not in value:
            raise self.fail("reference.type", "missing (follow_feature, follow_centroid or hover)")
        types = {t.value: t for t in ReferenceType}
        kind = types.get(value["type"].lower()) if isinstance(value["type"], str) else None
        if kind is None:
            raise self.fail("reference.type", f"must be one of {', '.join(types)}, got {short_repr(value['type'])}")
        cls, required = _REFERENCE_KEYS[kind]
        self.mapping(value, "reference", section_keys(cls) | {"type", "yaw_deg"}, required)
        feature = value.get("feature", 0)
        if kind is ReferenceType.FOLLOW_FEATURE and (
            isinstance(feature, bool) or not isinstance(feature, int) or not 0 <= feature < n_features
        ):
            raise self.fail(
                "reference.feature",
                f"must be an integer in [0, {n_features - 1}] (the index of one of the {n_features} "
                f"feature(s)), got {short_repr(feature)}",
            )
        gen = self.record(cls, value, "reference", extra={"type", "yaw_deg"}, values=self.yaw(value, "reference"))
        return ReferenceConfig(type=kind, generator=gen)

    def controller(self, value: Any) -> ControllerConfig:
        raw = self.mapping(value, "controller", section_keys(ControllerConfig))
        nested: dict[str, Any] = {}
        if "weights" in raw:
            # The record checks its own fields (ranges in pnmpc._bounds); its error names the field.
            nested["weights"] = self.record(
                CostWeights,
                raw["weights"],
                "controller.weights",
                values={"terminal_scale": raw["weights"].get("terminal_scale", SCENARIO_TERMINAL_SCALE)}
                if isinstance(raw["weights"], Mapping)
                else None,
            )
        if "c_beta_weight" in raw:
            nested["c_beta_weight"] = self.record(CBetaWeightLaw, raw["c_beta_weight"], "controller.c_beta_weight")
        return self.record(ControllerConfig, raw, "controller", values=nested)

    def initial(self, value: Any) -> InitialState:
        raw = self.mapping(value, "initial", section_keys(InitialState) | {"attitude_deg"})
        if "attitude" in raw and "attitude_deg" in raw:
            raise self.fail("initial.attitude_deg", "give 'attitude' (rad) or 'attitude_deg', not both")
        values = {}
        if "attitude_deg" in raw:
            values["attitude"] = tuple(
                math.radians(a) for a in self.vector(raw["attitude_deg"], "initial.attitude_deg")
            )
        return self.record(InitialState, raw, "initial", extra={"attitude_deg"}, values=values)

    def plant(self, value: Any) -> PlantConfig:
        raw = self.mapping(value, "plant", section_keys(PlantConfig) | _DISTURBANCE_KEYS)
        gust = None
        if raw.get("gust") is not None:
            g = self.mapping(
                raw["gust"], "plant.gust", {"start_s", "duration_s", "force"}, {"start_s", "duration_s", "force"}
            )
            gust = Gust(
                start_s=self.quantity(g["start_s"], "plant.gust.start_s"),
                duration_s=self.quantity(g["duration_s"], "plant.gust.duration_s"),
                force_n=self.vector(g["force"], "plant.gust.force"),
            )
        noise = EstimateNoise()
        if raw.get("estimate_noise") is not None:
            n = self.mapping(raw["estimate_noise"], "plant.estimate_noise", {*_NOISE_VECTORS, "thrust"})
            noise_kw: dict[str, Any] = {
                k: self.vector(n[k], f"plant.estimate_noise.{k}", scalar_ok=True) for k in _NOISE_VECTORS if k in n
            }
            if "thrust" in n:
                noise_kw["thrust"] = self.quantity(n["thrust"], "plant.estimate_noise.thrust")
            noise = EstimateNoise(**noise_kw)
        dist = PlantDisturbances(
            **{k: self.quantity(raw.get(k, 1.0), f"plant.{k}") for k in _SCALE_KEYS},
            inertia_scale=self.vector(raw.get("inertia_scale", 1.0), "plant.inertia_scale", scalar_ok=True),
            linear_drag=self.vector(raw.get("linear_drag", 0.0), "plant.linear_drag", scalar_ok=True),
            rotor_inertia_effects=self.boolean(raw.get("rotor_inertia_effects", False), "plant.rotor_inertia_effects"),
            gust=gust,
            estimate_noise=noise,
        )
        return self.record(PlantConfig, raw, "plant", extra=_DISTURBANCE_KEYS, values={"disturbances": dist})


def _resolve_platform(spec: Any, key: str, base_dir: Path | None, source: str) -> Platform:
    if isinstance(spec, Platform):
        return spec
    if isinstance(spec, PlatformPreset):
        return Platform.preset(spec)
    if not isinstance(spec, (str, Path)) or not str(spec).strip():
        raise ScenarioError(
            f"{source}: key '{key}': must be a preset name or a platform file path, got {short_repr(spec)}"
        )
    text = str(spec)
    presets = [p.value for p in PlatformPreset]
    if text in presets:
        return Platform.preset(text)
    try:
        path = Path(text).expanduser()
    except (RuntimeError, OSError, ValueError):  # ~user of no such user
        path = Path(text)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not is_file(path):
        looked = str(path) if len(str(path)) <= 200 else short_repr(str(path), 200)
        raise ScenarioError(
            f"{source}: key '{key}': no such platform file {short_repr(text)}"
            + (f" (looked for {looked})" if str(path) != text else "")
            + f", and not a preset (presets: {', '.join(presets)})"
        )
    return Platform.from_yaml(path)
