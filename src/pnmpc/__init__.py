"""pnmpc: perception-constrained, motor-level NMPC for multirotors.

The data flows one way: platform -> model -> OCP -> solver -> closed loop.
The controller (:class:`NMPC`) is imported lazily, so that working with
platforms and the model does not load acados.
"""

from __future__ import annotations

import types
from typing import Any

from ._c_stdout import c_stdout_to as solver_messages_to
from .errors import (
    ConcurrentStepError,
    ControllerArgumentError,
    PlatformError,
    PnmpcError,
    ScenarioError,
    SolverBuildError,
)
from .model import StateLayout, build_model, c_beta_from_pose, output_map, state_derivative
from .platform import CameraIntrinsics, Platform, PlatformPreset, Propeller, Rotor, Sensor

__version__ = "0.1.0"

_LAZY = {
    "NMPC": "controller",
    "NMPCOptions": "controller",
    "StepResult": "controller",
    "SolverStatus": "controller",
    "QPSolver": "controller",
    "NLPSolver": "controller",
    "Integrator": "controller",
    "CostModule": "controller",
    "HPIPMMode": "controller",
    "QPWarmStart": "controller",
    "RiccatiAlgorithm": "controller",
    "StepBinding": "controller",
    "RTIDriver": "controller",
    "InputBounds": "controller",
    "InputVariable": "options",
    "FovConstraint": "options",
    "FormulationOptions": "options",
    "RuntimeOptions": "options",
    "WarmStart": "controller",
    "Failure": "controller",
    "CostWeights": "controller",
    "CBetaWeightLaw": "controller",
    "simulate": "sim",
    "Scenario": "sim",
}

__all__ = [
    "CameraIntrinsics",
    "ConcurrentStepError",
    "ControllerArgumentError",
    "Platform",
    "PlatformError",
    "PlatformPreset",
    "PnmpcError",
    "Propeller",
    "Rotor",
    "ScenarioError",
    "Sensor",
    "SolverBuildError",
    "StateLayout",
    "build_model",
    "c_beta_from_pose",
    "output_map",
    "solver_messages_to",
    "state_derivative",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module = importlib.import_module(f".{_LAZY[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module 'pnmpc' has no attribute {name!r}")


def __dir__() -> list[str]:
    # the public names, the lazy ones too (tab completion), with __version__ and the subpackages
    # imported so far; not the helpers of this file (Any, annotations)
    modules = {
        name
        for name, value in globals().items()
        if isinstance(value, types.ModuleType) and value.__name__.startswith("pnmpc.") and not name.startswith("_")
    }
    return sorted({*__all__, "__version__", *modules})
