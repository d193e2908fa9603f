"""Reference generators: the ``(N+1, 18)`` reference of the NMPC from the feature prediction.

A reference row is ``[p (3), v (3), eta (3), omega (3), acc (3), omega_dot (3)]``
(``pnmpc.model.REFERENCE_DIM``), in the frames and units of ``docs/formats.md``.
Every generator is called once per control step with the node times and the
predicted features at those nodes; it has no hidden state.
"""

from __future__ import annotations

import enum
from typing import Protocol

import numpy as np

from .._fields import check_fields, quantity, record
from ..errors import ScenarioError
from ..model import FEATURE_DIM, REFERENCE_DIM

__all__ = [
    "FollowCentroidReference",
    "FollowFeatureReference",
    "HoverReference",
    "ReferenceGenerator",
    "ReferenceType",
]


class ReferenceType(enum.Enum):
    """Kinds of reference, by their scenario-file name."""

    FOLLOW_FEATURE = "follow_feature"  # keep an offset from the predicted feature
    FOLLOW_CENTROID = "follow_centroid"  # keep an offset from the centroid of all predicted features
    HOVER = "hover"  # hold a fixed point


class ReferenceGenerator(Protocol):
    """Anything that maps the feature prediction to a reference."""

    reference_type: ReferenceType

    def __call__(self, t_nodes: np.ndarray, features: np.ndarray) -> np.ndarray:
        """Reference at the nodes.

        Parameters
        ----------
        t_nodes : ndarray (N+1,)
            Node times, s.
        features : ndarray (N+1, P, 6)
            Predicted ``[M_j, M_j_dot]`` per node, W (m, m/s).

        Returns
        -------
        ndarray (N+1, 18)
        """
        ...


def _empty(n_nodes: int, yaw: float) -> np.ndarray:
    ref = np.zeros((n_nodes, REFERENCE_DIM))
    ref[:, 8] = yaw
    return ref


@record
class FollowFeatureReference:
    """Keep ``offset`` from the predicted feature over the horizon.

    The position reference at node k is ``M_j(t_k) + offset``, the velocity
    reference the predicted ``M_j_dot(t_k)``; attitude (apart from ``yaw``),
    rates, acceleration and angular acceleration are zero.  This is the
    paper's "reference computed from the sensor measurements".

    Attributes
    ----------
    offset : tuple of 3 float
        From the feature to the vehicle in W, m (e.g. ``(0, 0, 1.5)``: 1.5 m above).
    yaw : float
        Yaw reference, rad.
    feature : int
        Index ``j`` of the feature to follow.
    """

    offset: tuple[float, float, float] = quantity("reference.offset", length=3)
    yaw: float = quantity("reference.yaw", default=0.0)
    feature: int = quantity("reference.feature", default=0)
    reference_type = ReferenceType.FOLLOW_FEATURE

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)

    def __call__(self, t_nodes: np.ndarray, features: np.ndarray) -> np.ndarray:
        feats = np.asarray(features, dtype=float)
        if feats.ndim != 3 or feats.shape[2] != FEATURE_DIM or feats.shape[1] <= self.feature:
            raise ScenarioError(f"features must have shape (N+1, P, 6) with P > {self.feature}, got {feats.shape}")
        ref = _empty(feats.shape[0], self.yaw)
        ref[:, 0:3] = feats[:, self.feature, 0:3] + np.asarray(self.offset)
        ref[:, 3:6] = feats[:, self.feature, 3:6]
        return ref

    def initial_position(self, feature_positions: np.ndarray) -> np.ndarray:
        """Reference position for the true feature positions (P, 3) at t = 0, m.

        Parameters
        ----------
        feature_positions : ndarray, shape (P, 3)
            Feature positions in W, m (further columns are ignored); returns row ``feature`` + ``offset``.
        """
        return np.asarray(feature_positions, dtype=float)[self.feature, 0:3] + np.asarray(self.offset)


@record
class FollowCentroidReference:
    """Keep ``offset`` from the centroid of all the predicted features.

    The position reference at node k is ``mean_j M_j(t_k) + offset``, the
    velocity reference ``mean_j M_j_dot(t_k)`` (the centroid's velocity);
    attitude (apart from ``yaw``), rates, acceleration and angular
    acceleration are zero.  With one feature it is
    :class:`FollowFeatureReference`.  The centroid is that of the
    *prediction*: a feature that is lost keeps its frozen preview in it
    (``pnmpc.sim.simulate``), so the reference does not jump when the camera
    loses one.

    Attributes
    ----------
    offset : tuple of 3 float
        From the centroid to the vehicle in W, m (e.g. ``(0, 0, 1.5)``: 1.5 m above).
    yaw : float
        Yaw reference, rad.
    """

    offset: tuple[float, float, float] = quantity("reference.offset", length=3)
    yaw: float = quantity("reference.yaw", default=0.0)
    reference_type = ReferenceType.FOLLOW_CENTROID

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)

    def __call__(self, t_nodes: np.ndarray, features: np.ndarray) -> np.ndarray:
        feats = np.asarray(features, dtype=float)
        if feats.ndim != 3 or feats.shape[2] != FEATURE_DIM or feats.shape[1] < 1:
            raise ScenarioError(f"features must have shape (N+1, P, 6) with P >= 1, got {feats.shape}")
        ref = _empty(feats.shape[0], self.yaw)
        centroid = feats.mean(axis=1)
        ref[:, 0:3] = centroid[:, 0:3] + np.asarray(self.offset)
        ref[:, 3:6] = centroid[:, 3:6]
        return ref

    def initial_position(self, feature_positions: np.ndarray) -> np.ndarray:
        """Reference position for the true feature positions (P, 3) at t = 0, m.

        Parameters
        ----------
        feature_positions : ndarray, shape (P, 3)
            Feature positions in W, m (further columns are ignored); returns their mean + ``offset``.
        """
        return np.asarray(feature_positions, dtype=float)[:, 0:3].mean(axis=0) + np.asarray(self.offset)


@record
class HoverReference:
    """Hold ``position`` with ``yaw``; zero velocity, attitude, rates and accelerations.

    Attributes
    ----------
    position : tuple of 3 float
        Hover point in W, m.
    yaw : float
        Yaw reference, rad.
    """

    position: tuple[float, float, float] = quantity("reference.position", length=3)
    yaw: float = quantity("reference.yaw", default=0.0)
    reference_type = ReferenceType.HOVER

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)

    def __call__(self, t_nodes: np.ndarray, features: np.ndarray) -> np.ndarray:
        ref = _empty(len(np.atleast_1d(t_nodes)), self.yaw)
        ref[:, 0:3] = self.position
        return ref

    def initial_position(self, feature_positions: np.ndarray) -> np.ndarray:
        """The hover point, m (the features do not matter).

        Parameters
        ----------
        feature_positions : ndarray, shape (P, 3)
            Feature positions in W, m; ignored.
        """
        return np.asarray(self.position, dtype=float)
