"""``video.mp4`` of a run (``pnmpc simulate --video``): the onboard image beside a chase camera.

Each video frame (:data:`VIDEO_FPS` per simulated second) shows, left, the
onboard camera's image with the field-of-view cone drawn as a circle (the
cone of half-angle ``alpha`` around the optical axis images as the circle of
radius ``fx tan(alpha)`` about the principal point) and the corners of each
detected tag, and right, a chase camera that follows the vehicle; the time,
``c_beta`` of each feature and the detection state are written on it.

With the rendered camera the onboard image is the camera's own last frame
and its detections (what the controller was fed); otherwise the onboard view
is rendered for the video only.  A built-in-engine run is shown in a MuJoCo
scene of the same platform posed at the logged state (display only).

Written with imageio's ffmpeg plugin (``imageio-ffmpeg``, H.264).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MissingExtraError

__all__ = ["VIDEO_FPS", "VideoRecorder"]

#: Video frames per simulated second.
VIDEO_FPS = 30
#: Height of the video, px (both panels are scaled to it).
_HEIGHT = 480
_EXTRA_HINT = "install the optional extra: pip install 'pnmpc[mujoco]'"


def _imports() -> tuple[Any, Any]:
    try:
        import cv2
        import imageio.v2 as imageio
    except ImportError as exc:
        raise MissingExtraError(f"--video needs opencv-python-headless and imageio[ffmpeg]: {_EXTRA_HINT}") from exc
    return cv2, imageio


class VideoRecorder:
    """Writes ``video.mp4`` as the closed loop runs.

    Parameters
    ----------
    path : str or Path
        The ``.mp4`` file.
    scenario : Scenario
    plant : PlantProtocol
        The run's plant: a :class:`~pnmpc.sim.mujoco_plant.MujocoPlant` is
        shown as it is; any other is shown in a display-only MuJoCo scene.
    source : FeatureSource
        With a :class:`~pnmpc.perception.rendered.RenderedSource`, its frames
        and detections are shown.
    fps : int
        Video frames per simulated second.
    """

    def __init__(self, path, scenario, plant, source, fps: int = VIDEO_FPS) -> None:
        from ..perception.rendered import RenderedSource
        from .mujoco_plant import MujocoPlant
        from .parts import rendered_intrinsics

        self._cv2, imageio = _imports()
        self.path = Path(path)
        self.scenario = scenario
        self.fps = int(fps)
        self._plant = plant
        self._display = None if isinstance(plant, MujocoPlant) else MujocoPlant.from_scenario(scenario)
        scene = plant if self._display is None else self._display
        self._scene = scene
        self._source = source if isinstance(source, RenderedSource) else None
        self._k = rendered_intrinsics(scenario)
        mujoco = scene.mujoco
        self._mujoco = mujoco
        self._chase = mujoco.Renderer(scene.model, _HEIGHT, _HEIGHT)
        self._onboard = (
            None if self._source is not None else mujoco.Renderer(scene.model, self._k.height, self._k.width)
        )
        alpha = scenario.platform.sensor.fov_half_angle
        self._fov_radius = self._k.fx * math.tan(alpha)
        self._cos_alpha = math.cos(alpha)
        self._next = 0
        self.frames = 0
        self._writer = imageio.get_writer(
            str(self.path), fps=self.fps, codec="libx264", quality=7, macro_block_size=16, ffmpeg_log_level="error"
        )

    def observe(self, t: float, body: np.ndarray, features: np.ndarray, c_beta: np.ndarray | None) -> None:
        """Called every control step (plant at ``t``); writes a frame when one is due."""
        if t < self._next / self.fps - 1e-9:
            return
        self._next = math.floor((t + 1e-9) * self.fps) + 1
        scene, mj = self._scene, self._mujoco
        if self._display is not None:
            self._display.reset(body[0:3], velocity=body[3:6], attitude=body[6:9], angular_rate=body[9:12])
        scene.set_tags(features[:, 0:3])
        mj.mj_kinematics(scene.model, scene.data)
        if self._source is not None and self._source.last_image is not None:
            onboard, detections = self._source.last_image.copy(), self._source.last_detections
        else:
            self._onboard.update_scene(scene.data, camera="onboard")
            onboard, detections = self._onboard.render().copy(), []
        self._chase.update_scene(scene.data, camera="chase")
        chase = self._chase.render().copy()
        self._writer.append_data(self._compose(t, onboard, detections, chase, c_beta))
        self.frames += 1

    def _compose(self, t, onboard, detections, chase, c_beta) -> np.ndarray:
        cv2, k = self._cv2, self._k
        centre = (int(round(k.cx)), int(round(k.cy)))
        cv2.circle(onboard, centre, int(round(self._fov_radius)), (255, 220, 0), 1, cv2.LINE_AA)
        for det in detections:
            if det is None:
                continue
            quad = det.corners_px.reshape(-1, 1, 2).astype(np.int32)
            cv2.polylines(onboard, [quad], True, (0, 255, 0), 2, cv2.LINE_AA)
            for u, v in det.corners_px:
                cv2.circle(onboard, (int(round(u)), int(round(v))), 3, (255, 0, 0), -1, cv2.LINE_AA)
        scale = _HEIGHT / onboard.shape[0]
        if scale != 1.0:
            onboard = cv2.resize(onboard, (int(round(onboard.shape[1] * scale)), _HEIGHT), interpolation=cv2.INTER_AREA)
        frame = np.concatenate([onboard, chase], axis=1)
        pad = (-frame.shape[1]) % 16
        if pad:
            frame = np.pad(frame, ((0, 0), (0, pad), (0, 0)))
        lines = [f"t = {t:6.2f} s"]
        if c_beta is not None and len(c_beta):
            cb = "  ".join(f"{c:.3f}" for c in c_beta)
            lines.append(f"c_beta {cb}  (view >= {self._cos_alpha:.3f})")
        if self._source is not None:
            seen = [f"tag {j} {'seen' if d is not None else 'LOST'}" for j, d in enumerate(detections)]
            lines.append("  ".join(seen))
        band = frame[0 : 12 + 22 * len(lines)]
        band[:] = (0.45 * band).astype(np.uint8)  # a dark band keeps the text readable on any background
        for i, text in enumerate(lines):
            cv2.putText(frame, text, (10, 24 + 22 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        return frame

    def close(self) -> None:
        """Finish the file and free the renderers."""
        self._writer.close()
        self._chase.close()
        if self._onboard is not None:
            self._onboard.close()
