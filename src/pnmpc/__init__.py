"""pnmpc: perception-constrained, motor-level NMPC for multirotors.

The data flows one way: platform -> model -> OCP -> solver -> closed loop.
The controller (:class:`NMPC`) is imported lazily, so that working with
platforms and the model does not load acados.
"""

from __future__ import annotations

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
    # the lazy names too (tab completion), besides what the module holds (__version__, its subpackages)
    return sorted(set(globals()) | set(__all__))
