"""Perception layer: a virtual camera and a feature predictor.

:class:`VirtualCamera` turns true poses and feature positions into delayed,
noisy, rate-limited measurements; :class:`FeaturePredictor` fuses them in the
world frame and predicts ``[M, M_dot]`` over the controller's horizon.
"""

from .camera import (
    CameraConfigError,
    CameraIntrinsics,
    CameraMeasurement,
    CameraTimeError,
    VirtualCamera,
)
from .predictor import (
    FeaturePredictor,
    MotionModel,
    PredictorConfigError,
    PredictorNotInitializedError,
)

__all__ = [
    "CameraConfigError",
    "CameraIntrinsics",
    "CameraMeasurement",
    "CameraTimeError",
    "FeaturePredictor",
    "MotionModel",
    "PredictorConfigError",
    "PredictorNotInitializedError",
    "VirtualCamera",
]
