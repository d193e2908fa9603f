"""The closed loop: plant, camera, feature predictors, reference and NMPC.

:func:`simulate` runs a :class:`~pnmpc.sim.scenario.Scenario` and returns a
:class:`SimulationResult` that holds the logged arrays and the summary, and
plots itself.  The plant and the camera are parts behind small protocols
(:mod:`pnmpc.sim.parts`): the built-in or the MuJoCo plant, the pinhole or
the rendered camera.  One control step at time ``t = k / control_rate_hz``:

1. poll the feature source with the plant's *true* state and the true
   features; it returns the measurements delivered by then, in W, each with
   its capture time;
2. fuse each into its feature's predictor at its capture time;
3. predict ``[M_j, M_j_dot]`` at the node times ``t + i * ctrl.dt``, i = 0..N;
4. build the reference from the prediction;
5. ``ctrl.step`` with the (possibly noisy) state estimate;
6. hold the returned motor torques on the plant for one control period.

A feature not measured for ``predictor.lost_after_s`` (at least two frame
periods plus the camera latency) is *lost*: its preview is frozen
(:func:`_preview`) until the camera sees it again.

Before the first measurement of a feature, its predictor holds the feature's
true initial position with a large covariance
(``predictor.initial_position_std_m``, 1 m by default) and zero velocity
(1 m/s spread); the first measurement then overrides that prior almost
entirely.  This stands for "the operator points the camera at the marker".
"""

from __future__ import annotations

import contextlib
import enum
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SimulationDivergedError
from ..model import _numeric_functions
from ..perception import FeaturePredictor
from ._buffered import BufferedFunction
from ._step_log import StepLog
from .divergence import check_diverged, ground_height
from .log import LogColumns, RunLog
from .parts import FeatureSource, PlantProtocol, make_feature_source, make_plant
from .reference import ReferenceType
from .scenario import Scenario
from .summary import summarize, write_summary

__all__ = ["PlotKind", "SimulationDivergedError", "SimulationResult", "simulate"]


class PlotKind(enum.Enum):
    """Pages :meth:`SimulationResult.plot` can draw."""

    TRACKING = "tracking"  # Fig. 5 style: position/reference, c_beta, gamma, u
    TIMING = "timing"  # Fig. 7 style: position, c_beta, solve time


@dataclass
class SimulationResult:
    """The outcome of :func:`simulate`.

    Attributes
    ----------
    scenario : Scenario
    log : dict of str -> ndarray
        Every ``log.csv`` column, length K (text columns as str arrays).
    summary : dict
        What ``summary.json`` holds.
    out_dir : Path or None
        Where the files went.
    plots : list of Path
        The PNG pages :func:`simulate` wrote into ``out_dir`` (``<kind>.png``, one per :class:`PlotKind`);
        empty without ``out_dir`` or with ``plots=False``.
    """

    scenario: Scenario
    log: dict[str, np.ndarray]
    summary: dict[str, Any]
    out_dir: Path | None = None
    plots: list[Path] = field(default_factory=list)

    # ------------------------------------------------------------ arrays
    def _cols(self, names) -> np.ndarray:
        return np.column_stack([self.log[c] for c in names]) if len(self.log["t"]) else np.zeros((0, len(names)))

    @property
    def t(self) -> np.ndarray:
        """Time (K,), s."""
        return self.log["t"]

    @property
    def position(self) -> np.ndarray:
        """Position (K, 3), m."""
        return self._cols(["px", "py", "pz"])

    @property
    def attitude(self) -> np.ndarray:
        """``[roll, pitch, yaw]`` (K, 3), rad."""
        return self._cols(["roll", "pitch", "yaw"])

    @property
    def reference_position(self) -> np.ndarray:
        """Reference position at node 0 (K, 3), m."""
        return self._cols(["ref_px", "ref_py", "ref_pz"])

    @property
    def thrust(self) -> np.ndarray:
        """Propeller forces (K, n), N."""
        return self._cols([f"f{i + 1}" for i in range(self.scenario.platform.n_rotors)])

    @property
    def u(self) -> np.ndarray:
        """``gamma_dot`` (K, n), N/s."""
        return self._cols([f"u{i + 1}" for i in range(self.scenario.platform.n_rotors)])

    @property
    def torque(self) -> np.ndarray:
        """Applied motor torques (K, n), N m."""
        return self._cols([f"tau{i + 1}" for i in range(self.scenario.platform.n_rotors)])

    @property
    def c_beta(self) -> np.ndarray:
        """``c_beta`` from the true pose and features (K, P)."""
        return self._cols([f"cb{j + 1}" for j in range(self.scenario.n_features)])

    @property
    def features(self) -> np.ndarray:
        """True feature positions (K, P, 3), m."""
        P = self.scenario.n_features
        return self._cols([f"feat{j + 1}_{a}" for j in range(P) for a in "xyz"]).reshape(-1, P, 3)

    # ------------------------------------------------------------ plots
    def plot(self, path: str | Path | None = None, kind: PlotKind | str = PlotKind.TRACKING) -> Path:
        """Draw one page and save it as PNG.

        Parameters
        ----------
        path : str or Path, optional
            Output file; default ``<out_dir>/<kind>.png`` (needs ``out_dir``).
        kind : PlotKind or its value

        Returns
        -------
        Path
        """
        from . import plots

        kind = PlotKind(kind) if not isinstance(kind, PlotKind) else kind
        if path is None:
            if self.out_dir is None:
                raise ValueError("give a path: this result has no out_dir")
            path = self.out_dir / f"{kind.value}.png"
        path = Path(path)
        draw = plots.tracking_page if kind is PlotKind.TRACKING else plots.timing_page
        draw(self.log, self.scenario.platform, path, title=_title(self.summary))
        return path

    def plot_all(self, out_dir: str | Path | None = None) -> list[Path]:
        """Every page into ``out_dir`` (default :attr:`out_dir`); returns the paths.

        Parameters
        ----------
        out_dir : str or Path, optional
            Folder of the ``<kind>.png`` pages, one per :class:`PlotKind` (created if needed); None: :attr:`out_dir`.

        Raises
        ------
        ValueError
            If ``out_dir`` is None and the result has no :attr:`out_dir`.
        """
        folder = Path(out_dir) if out_dir is not None else self.out_dir
        if folder is None:
            raise ValueError("give out_dir: this result has none")
        return [self.plot(folder / f"{k.value}.png", k) for k in PlotKind]


def _title(summary: dict) -> str:
    mode = "perception" if summary.get("perception") else "no perception"
    return f"{summary.get('scenario')} - {summary.get('platform')} - {mode} - seed {summary.get('seed')}"


def _safe_summary(arrays, **kwargs) -> dict[str, Any]:
    """:func:`summarize`, but never raising (it runs while an error propagates)."""
    try:
        return summarize(arrays, **kwargs)
    except Exception as exc:  # noqa: BLE001 - the original error matters more
        extra = kwargs.get("extra") or {}
        return {
            "scenario": kwargs.get("scenario_name"),
            "platform": kwargs["platform"].name,
            "seed": kwargs.get("seed"),
            "perception": kwargs.get("perception"),
            "status": kwargs.get("status"),
            "steps": len(arrays.get("t", [])),
            "summary_error": f"{type(exc).__name__}: {exc}",
            **extra,
        }


def _preview(
    predictor: FeaturePredictor,
    t: float,
    nodes: np.ndarray,
    lost_after_s: float,
    preview_s: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """``[M, M_dot]`` at the node times ``nodes`` (N+1,), shape (N+1, 6), trusted only so far.

    A feature not measured for ``lost_after_s`` is *lost*: every node holds it
    where the predictor put it ``lost_after_s`` after its last measurement, at
    rest.  Otherwise the prediction is used up to ``t + preview_s`` and later
    nodes hold the feature where it was predicted then, at rest, so that a
    long horizon does not chase an extrapolation that is wrong beyond a few
    tenths of a second (a marker reversing at 3 m/s).  ``out`` (N+1, 6), if
    given, receives the result (it may be a strided view).
    """
    t_lost = predictor.time + lost_after_s
    t_hold = t_lost if t > t_lost else t + preview_s
    pred = predictor.predict(np.minimum(nodes, t_hold), out=out)
    # The nodes increase: those after t_hold are a tail.
    pred[int(nodes.searchsorted(t_hold, side="right")) :, 3:6] = 0.0
    return pred


# True feature states are computed for this many control steps at once
# (vectorised over time: the same numbers as one call per step, a fraction
# of the cost) so that memory stays bounded on long runs.
_FEATURE_BLOCK_STEPS = 2000


def _true_features(scenario: Scenario, times: np.ndarray) -> np.ndarray:
    """:meth:`Scenario.feature_states` at each of ``times`` (K,), shape (K, P, 6)."""
    out = np.empty((times.size, scenario.n_features, 6))
    for j, motion in enumerate(scenario.features):
        out[:, j, :] = motion.state(times)
    return out


def _followed(scenario: Scenario) -> tuple[tuple[float, float, float] | None, list[int] | None]:
    """The reference's offset and the features it follows (for the summary), or (None, None)."""
    kind, gen = scenario.reference.type, scenario.reference.generator
    if kind is ReferenceType.FOLLOW_FEATURE:
        return gen.offset, [gen.feature]
    if kind is ReferenceType.FOLLOW_CENTROID:
        return gen.offset, list(range(scenario.n_features))
    return None, None


def simulate(
    scenario: Scenario,
    out_dir: str | Path | None = None,
    seed: int | None = None,
    progress: bool = True,
    *,
    plots: bool = True,
    callback: Callable[[int, float, Any], None] | None = None,
    plant: PlantProtocol | None = None,
    source: FeatureSource | None = None,
    video: bool = False,
) -> SimulationResult:
    """Run a scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
    out_dir : str or Path, optional
        Folder for ``log.csv`` (written as the run goes), ``summary.json`` and,
        with ``plots``, the PNG pages.  Created if needed.  An earlier run's
        ``video.mp4`` and PNG pages there are removed first, so that the
        folder never shows two runs.  None: in memory only.
    seed : int, optional
        Seed of the camera and plant noise; default ``scenario.seed``.
    progress : bool
        Show a progress bar on stderr.
    plots : bool
        Write the PNG pages into ``out_dir`` at the end of a completed run.
    callback : callable, optional
        ``callback(k, t, step_result)`` after every control step.
    plant : PlantProtocol, optional
        The vehicle, already reset to its initial state; default
        :func:`~pnmpc.sim.parts.make_plant` (``plant.engine``).
    source : FeatureSource, optional
        The camera; default :func:`~pnmpc.sim.parts.make_feature_source`
        (``camera.model``).
    video : bool
        Also write ``<out_dir>/video.mp4`` (:mod:`pnmpc.sim.video`; needs
        ``out_dir`` and the [mujoco] extra).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationDivergedError
        If the vehicle is lost: a non-finite state, a roll or pitch beyond
        :data:`~pnmpc.sim.divergence.MAX_TILT_RAD`, or B's origin more than
        :data:`~pnmpc.sim.divergence.BELOW_GROUND_M` below the ground
        (:func:`~pnmpc.sim.divergence.ground_height`).
    Any exception of the loop (and KeyboardInterrupt) is re-raised after
    ``log.csv`` has been closed and ``summary.json`` written with the status
    ``"interrupted"`` or ``"failed: <error>"``.
    """
    from ..controller import NMPC  # lazy: loads acados

    seed = scenario.seed if seed is None else int(seed)
    if seed != scenario.seed:
        scenario = scenario.with_overrides(seed=seed)
    folder = Path(out_dir) if out_dir is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        for name in ("video.mp4", *(f"{kind.value}.png" for kind in PlotKind)):  # this run writes its own
            with contextlib.suppress(OSError):  # a folder of that name, say: left alone
                (folder / name).unlink(missing_ok=True)

    platform = scenario.platform
    n, P = platform.n_rotors, scenario.n_features
    cam_seq, plant_seq = np.random.SeedSequence(seed).spawn(2)
    ctrl_platform = scenario.controller.controller_platform(platform)
    ctrl = NMPC(ctrl_platform, n_features=P, **scenario.controller.nmpc_kwargs(scenario.control_period_s, platform))
    if plant is None:
        plant = make_plant(scenario, np.random.default_rng(plant_seq))
    own_source = source is None
    if source is None:
        source = make_feature_source(scenario, plant, np.random.default_rng(cam_seq))
    pc = scenario.predictor
    predictors = [FeaturePredictor(pc.model, pc.process_noise) for _ in range(P)]
    feats0 = scenario.feature_states(0.0)
    for j, pred in enumerate(predictors):
        pred.initialize(0.0, feats0[j, 0:3], pc.initial_position_std_m**2 * np.eye(3))
    # Ages count from the capture time: never call a feature lost within two
    # frame periods plus the latency.
    lost_after = max(pc.lost_after_s, 2.0 / scenario.camera.rate_hz + scenario.camera.latency_s)
    generator = scenario.reference.generator
    offset, followed = _followed(scenario)
    ground_z = ground_height(plant.body[2], feats0[:, 2])

    columns = LogColumns(n, P, source=tuple(source.log_columns))
    K = scenario.n_steps
    log = RunLog(columns, K, folder / "log.csv" if folder is not None else None)
    step_log = StepLog(log, columns, plant.true_platform, P)
    node_offsets = ctrl.dt * np.arange(ctrl.N + 1)
    step_times = np.arange(K) * scenario.control_period_s  # the same floats as k * period
    # c_beta(x, u, features) for the log, called on preallocated arrays; u stays zero.
    cb_true = BufferedFunction(_numeric_functions(platform, P)[2]) if P else None
    no_features = np.zeros(P)

    if video and folder is None:
        raise ValueError("video=True needs an out_dir")
    recorder = None
    if video:
        from .video import VideoRecorder  # lazy: needs the [mujoco] extra

        recorder = VideoRecorder(folder / "video.mp4", scenario, plant, source)
    status = "completed"
    measurements = 0
    t_wall0 = time.perf_counter()
    bar = None
    try:
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=K,
                file=sys.stderr,
                unit="step",
                desc=scenario.name,
                leave=False,
                mininterval=0.25,
                dynamic_ncols=True,
            )
        for k in range(K):
            t = k * scenario.control_period_s
            if k % _FEATURE_BLOCK_STEPS == 0:
                feats_block = _true_features(scenario, step_times[k : k + _FEATURE_BLOCK_STEPS])
            body, feats = plant.body, feats_block[k % _FEATURE_BLOCK_STEPS]
            delivered = source.poll(t, body, feats)
            for m in delivered:
                predictors[m.feature_index].update(m.capture_time, m.position_W, m.covariance_W)
            measurements += len(delivered)
            nodes = t + node_offsets
            pred = np.empty((ctrl.N + 1, P, 6))  # a new array: the controller and the log keep what they are given
            for j, p in enumerate(predictors):
                _preview(p, t, nodes, lost_after, pc.preview_s, out=pred[:, j, :])
            ref = generator(nodes, pred)
            x_ctrl, x_true = plant.measured_state(), plant.true_state()
            cb_log = None
            if P:
                # The controller recomputes x0's c_beta from the pose and pred[0]
                # itself; only the true value (for the log) is computed here.
                cb_x, _, cb_feats = cb_true.inputs
                cb_x[: x_true.size] = x_true
                cb_feats[:] = feats.ravel()
                cb_true()
                cb_log = cb_true.outputs[0].copy()
                x_ctrl = np.concatenate([x_ctrl, no_features])
            res = ctrl.step(x_ctrl, ref, pred)
            if recorder is not None:
                recorder.observe(t, body, feats, cb_log)
            step = plant.step(res.motor_torque)  # finite and inside the motor's range (NMPC guarantees it)
            step_log.write(
                t,
                body,
                x_true[12 : 12 + n],
                res,
                step,
                cb_log,
                feats,
                pred,
                ref,
                len(delivered),
                [t - p.time for p in predictors],
                source.log_values(),
            )
            if bar is not None:
                bar.update(1)
            if callback is not None:
                callback(k, t, res)
            check_diverged(scenario.name, plant.t, plant.body, ground_z)
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except BaseException as exc:
        status = f"failed: {type(exc).__name__}: {exc}"
        raise
    finally:
        if bar is not None:
            bar.close()
        log.close()
        if recorder is not None:
            recorder.close()
        closer = getattr(source, "close", None)
        if own_source and callable(closer):
            closer()  # the rendered camera's GL context
        wall = time.perf_counter() - t_wall0
        arrays = log.arrays()
        summary = _safe_summary(
            arrays,
            platform=platform,
            scenario_name=scenario.name,
            seed=seed,
            perception=scenario.perception,
            status=status,
            wall_time_s=wall,
            reference_offset=offset,
            reference_features=followed,
            extra={
                "source": scenario.source,
                "reference_type": scenario.reference.type.value,
                "control_rate_hz": scenario.control_rate_hz,
                "camera_rate_hz": scenario.camera.rate_hz,
                "camera_measurements": int(measurements),
                "horizon_steps": ctrl.N,
                "horizon_s": ctrl.T,
                "input_bounds": scenario.controller.input_bounds.value,
                "input_variable": ctrl.input_variable.value,
                "fov_constraint": ctrl.options.fov_constraint.value,
                "fov_margin_deg": scenario.controller.fov_margin_deg,
                "compile_flags": ctrl.options.compile_flags,  # the machine's PNMPC_COMPILE_FLAGS may differ
                "predictor_model": scenario.predictor.model.value,
                "plant_engine": scenario.plant.engine.value,
                "camera_model": scenario.camera.model.value,
                "plant_substep_s": plant.substep_s,
                **({"video_frames": recorder.frames} if recorder is not None else {}),
                "plant_nominal": scenario.plant.disturbances.nominal,
                "solver_failures": {f.value: int(c) for f, c in ctrl.failure_counts.items()},
            },
        )
        if folder is not None:
            write_summary(folder / "summary.json", summary)
    result = SimulationResult(scenario=scenario, log=arrays, summary=summary, out_dir=folder)
    if folder is not None and plots:
        result.plots = result.plot_all(folder)
    return result
