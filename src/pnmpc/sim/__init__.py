"""Closed-loop simulation: plant, scenarios, the simulate loop, logs and plots.

``from pnmpc.sim import Scenario, simulate`` is all a user needs::

    result = simulate(Scenario.load("increasing-speed"), out_dir="runs/demo")
    print(result.summary["min_c_beta"])

Importing this package does not load acados; :func:`simulate` does.
"""

from .log import LogColumns, RunLog, read_log
from .motions import (
    BackAndForthMotion,
    CircleMotion,
    FigureEightMotion,
    Motion,
    MotionType,
    StaticMotion,
    motion_from_spec,
)
from .parts import CameraModel, FeatureMeasurement, FeatureSource, PinholeSource, PlantEngine, PlantProtocol
from .plant import EstimateNoise, Gust, Plant, PlantDisturbances, PlantStep
from .reference import FollowCentroidReference, FollowFeatureReference, HoverReference, ReferenceType
from .scenario import (
    CameraConfig,
    ControllerConfig,
    InitialState,
    PlantConfig,
    PredictorConfig,
    Scenario,
    builtin_scenarios,
)
from .simulate import PlotKind, SimulationDivergedError, SimulationResult, simulate
from .summary import summarize, write_summary

__all__ = [
    "BackAndForthMotion",
    "CameraConfig",
    "CameraModel",
    "CircleMotion",
    "ControllerConfig",
    "EstimateNoise",
    "FeatureMeasurement",
    "FeatureSource",
    "FigureEightMotion",
    "FollowCentroidReference",
    "FollowFeatureReference",
    "Gust",
    "HoverReference",
    "InitialState",
    "LogColumns",
    "Motion",
    "MotionType",
    "PinholeSource",
    "Plant",
    "PlantConfig",
    "PlantDisturbances",
    "PlantEngine",
    "PlantProtocol",
    "PlantStep",
    "PlotKind",
    "PredictorConfig",
    "ReferenceType",
    "RunLog",
    "Scenario",
    "SimulationDivergedError",
    "SimulationResult",
    "StaticMotion",
    "builtin_scenarios",
    "motion_from_spec",
    "read_log",
    "simulate",
    "summarize",
    "write_summary",
]
