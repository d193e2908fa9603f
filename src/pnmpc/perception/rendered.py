"""The rendered camera (``camera.model: rendered``): MuJoCo images, AprilTag detection, as a feature source.

At each capture instant ``k / rate_hz`` (the first poll at or after it, as
:class:`~pnmpc.perception.camera.VirtualCamera`), :class:`RenderedSource`
renders the onboard camera of the MuJoCo plant offscreen with the sensor's
intrinsics (scaled by ``camera.render_scale``), and looks for tag36h11 code
``j`` of every feature ``j`` in the image with
:class:`~pnmpc.perception.apriltag.TagDetector` (``cv2.aruco`` corners,
``solvePnP`` with ``SOLVEPNP_IPPE_SQUARE``).  Frames are rendered only then:
between captures nothing is drawn.

* Each tag is first looked for in a box around where its last two
  detections put it (:meth:`RenderedSource._predicted_box`); when that box
  is not conclusive, or the tag was not seen in the last frame, one
  ``cv2.aruco`` pass over the whole image serves every such tag.  Either way
  the detection is the one the whole image gives, bit for bit
  (:meth:`TagDetector.find`); the box only saves time (``docs/mujoco.md``).

* The whole frame is always drawn, but only what the detector reads is read
  back from the GL framebuffer: when every tag has a predicted box, each box
  widened by what a detection in it may read (:meth:`TagDetector.read_margin_px`)
  and :data:`READOUT_MARGIN_PX` (MuJoCo resolves the multisampled frame for
  that rectangle only).  The rest of the frame is read when it is
  needed: a box that is not conclusive, or :attr:`RenderedSource.last_image`
  (the video), read on first access.  The pixels are those of a whole-frame
  read (``tests/test_rendered_camera.py``).

* A detection becomes a measurement of the tag's centre, expressed in W with
  the vehicle's true pose at the capture time, delivered ``latency_s`` later
  and fused by the predictor at its capture time.  Its covariance is the
  pinhole camera's noise model (:meth:`VirtualCamera.measurement_covariance_S`)
  with a pixel noise of ``max(camera.pixel_noise, 0.3 px)`` (the rendered image
  itself is noise-free; ``pixel_noise`` and ``dropout`` add nothing to it).
* A failed detection (tag partly outside the image, too small, too oblique,
  or not found) is a real dropout: no measurement.

Per control step the source logs (:attr:`RenderedSource.log_columns`, NaN on
steps without a frame): ``frame`` (1 when a frame was rendered), and for each
feature j (1-based) ``detJ`` (1 detected, 0 not), ``detJ_u1 detJ_v1 ..
detJ_u4 detJ_v4`` (the corners, px, in the rendered image),
``detJ_reproj_px`` (RMS reprojection error of the pose, px),
``detJ_pos_err_m`` (distance of the measured centre from the true one, in W,
m) and ``detJ_rot_err_deg`` (angle between the measured and the true tag
orientation, deg).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..platform import CameraIntrinsics, rotation_zyx
from .apriltag import TagDetection, TagDetector, _cv2
from .camera import VirtualCamera

if TYPE_CHECKING:
    from ..sim.mujoco_plant import MujocoPlant
    from ..sim.parts import FeatureMeasurement
    from ..sim.scenario import Scenario

__all__ = [
    "BOX_MARGIN_PX",
    "MIN_PIXEL_NOISE_PX",
    "READOUT_MARGIN_PX",
    "RenderedSource",
    "detection_columns",
    "detection_figures",
]

#: Floor of the pixel noise of a rendered detection's covariance, px (subpixel corners are not exact).
MIN_PIXEL_NOISE_PX = 0.3

#: Least margin (px) of the predicted box around the tag's expected corners, beyond the detector's guard.
BOX_MARGIN_PX = 8.0

#: Pixels read back around a predicted box beyond what its detection may read
#: (:meth:`TagDetector.read_margin_px`): an allowance, not a bound.
READOUT_MARGIN_PX = 8

_TIME_EPS = 1e-9  # as VirtualCamera: poll times k * Tc land a few ulps before k / rate
_PER_TAG = ("", *(f"_{a}{c}" for c in range(1, 5) for a in "uv"), "_reproj_px", "_pos_err_m", "_rot_err_deg")


def detection_figures(log: Mapping[str, np.ndarray], P: int, stats: Callable[[np.ndarray], dict]) -> dict[str, Any]:
    """The rendered camera's record: frames rendered, and how many of them showed each tag.

    ``detection_rate`` is detected frames / rendered frames (``docs/formats.md``),
    over all tags: detected (frame, tag) pairs / (frames * P).  ``stats`` summarises an array
    (:func:`pnmpc.sim.summary.summarize`'s median, p99, max, mean).
    """
    frames = np.asarray(log["frame"], dtype=float) == 1.0
    n_frames = int(frames.sum())
    det = [np.asarray(log[f"det{j + 1}"], dtype=float)[frames] == 1.0 for j in range(P)]
    per = [float(d.sum() / n_frames) if n_frames else None for d in det]
    errs = (
        np.concatenate([np.asarray(log[f"det{j + 1}_pos_err_m"], dtype=float)[frames][d] for j, d in enumerate(det)])
        if P
        else np.zeros(0)
    )
    reproj = (
        np.concatenate([np.asarray(log[f"det{j + 1}_reproj_px"], dtype=float)[frames][d] for j, d in enumerate(det)])
        if P
        else np.zeros(0)
    )
    return {
        "frames_rendered": n_frames,
        "detection_rate": float(sum(int(d.sum()) for d in det) / (n_frames * P)) if n_frames and P else None,
        "detection_rate_per_feature": per,
        "detection_position_error_m": stats(errs),
        "detection_reprojection_error_px": stats(reproj),
    }


def detection_columns(n_features: int) -> tuple[str, ...]:
    """The per-frame log columns of the rendered camera for ``n_features`` tags."""
    return ("frame", *(f"det{j + 1}{s}" for j in range(n_features) for s in _PER_TAG))


class RenderedSource:
    """Onboard images of a :class:`~pnmpc.sim.mujoco_plant.MujocoPlant`, and the tags detected in them.

    Parameters
    ----------
    plant : MujocoPlant
        The plant whose scene is rendered (its ``onboard`` camera and tags).
    intrinsics : CameraIntrinsics
        Of the rendered image (the plant's ``onboard`` camera).
    R_BS, r_S : array_like
        Sensor orientation (3, 3) and position (3,) in B, m.
    tag_size_m : float
        Edge of the black square, m.
    rate_hz : float
        Frame rate, Hz.
    latency_s : float
        Capture-to-delivery delay, s.
    pixel_noise_px : float
        Pixel noise of the covariance model (floored at :data:`MIN_PIXEL_NOISE_PX`).

    Attributes
    ----------
    last_image : ndarray (H, W, 3) uint8 or None
        The last rendered frame (read back on first access, until the next frame).
    last_detections : list of (TagDetection or None)
        The last frame's detection of each tag.
    frames, detections : int
        Frames rendered, and (frame, tag) pairs detected, so far.
    """

    def __init__(
        self,
        plant: MujocoPlant,
        intrinsics: CameraIntrinsics,
        R_BS,
        r_S,
        *,
        tag_size_m: float,
        rate_hz: float = 60.0,
        latency_s: float = 0.0,
        pixel_noise_px: float = 0.0,
    ) -> None:
        from ..sim.mujoco_plant import import_mujoco_physics
        from .render_backend import select_gl_backend

        select_gl_backend()  # RenderingUnavailableError names the missing library
        mujoco = import_mujoco_physics()
        self.plant = plant
        n_tags = plant.n_tags
        # The pinhole model gives the geometry checks and the covariance; it draws no noise.
        self._pinhole = VirtualCamera(
            intrinsics,
            R_BS,
            r_S,
            rate_hz=rate_hz,
            latency_s=latency_s,
            pixel_noise_px=max(float(pixel_noise_px), MIN_PIXEL_NOISE_PX),
            tag_size_m=tag_size_m,
        )
        self.intrinsics = intrinsics
        self._R_BS, self._r_S = self._pinhole.R_BS, self._pinhole.r_S
        self._detectors = [TagDetector(intrinsics, tag_size_m, tag_id=j) for j in range(n_tags)]
        self._renderer = mujoco.Renderer(plant.model, intrinsics.height, intrinsics.width)
        # Drawing without reading back uses mujoco.Renderer's scene and contexts (its render() draws
        # with them too, MuJoCo 3.x-4.1); where they are not there, every frame is read back whole.
        self._drawing_alone = all(hasattr(self._renderer, a) for a in ("_gl_context", "_scene", "_mjr_context"))
        self._camera = "onboard"
        self._full_rect = mujoco.MjrRect(0, 0, intrinsics.width, intrinsics.height)  # the viewport
        self._gray = np.zeros((intrinsics.height, intrinsics.width), np.uint8)  # the frame's grey levels
        self._image: np.ndarray | None = None  # the frame read back whole, once asked for
        self._drawn = False  # a frame is in the framebuffer
        self.log_columns = detection_columns(n_tags)
        self._values = np.full(len(self.log_columns), np.nan)
        self._next_capture = 0
        self._pending: deque[FeatureMeasurement] = deque()
        self.last_detections: list[TagDetection | None] = [None] * n_tags
        self._previous: list[TagDetection | None] = [None] * n_tags  # the frame before's, for the motion
        self.last_capture_time: float | None = None
        self.frames = 0
        self.detections = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario, plant: MujocoPlant, rng=None) -> RenderedSource:
        """The rendered camera of a scenario on its MuJoCo plant (``rng`` unused: the images are noise-free)."""
        from ..sim.parts import rendered_intrinsics

        s, c = scenario.platform.sensor, scenario.camera
        return cls(
            plant,
            rendered_intrinsics(scenario),
            s.rotation,
            s.position,
            tag_size_m=c.tag_size_m,
            rate_hz=c.rate_hz,
            latency_s=c.latency_s,
            pixel_noise_px=c.pixel_noise,
        )

    def render(self, camera: str = "onboard") -> np.ndarray:
        """Render the plant's scene as it is now from ``camera``, (H, W, 3) uint8."""
        self._keep_capture()
        self._renderer.update_scene(self.plant.data, camera=camera)
        return self._renderer.render()

    @property
    def last_image(self) -> np.ndarray | None:
        """The last captured frame, (H, W, 3) uint8, RGB, row 0 at the top (None before the first)."""
        if self._image is None and self._drawn:
            k = self.intrinsics
            self._image = self._read((0, 0, k.width, k.height))
        return self._image

    def _keep_capture(self) -> None:
        """Read the captured frame back whole before its framebuffer is drawn over or freed."""
        _ = self.last_image
        self._drawn = False

    def _draw(self) -> None:
        """Draw the onboard view into the framebuffer, without reading it back."""
        r = self._renderer
        r.update_scene(self.plant.data, camera=self._camera)
        if not self._drawing_alone:
            self._image, self._drawn = r.render(), True
            return
        if r._gl_context:  # as mujoco.Renderer.render, before drawing
            r._gl_context.make_current()
        self.plant.mujoco.mjr_render(self._full_rect, r._scene, r._mjr_context)
        self._image, self._drawn = None, True

    def _read(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """Pixels ``box`` (u0, v0, u1, v1) of the drawn frame, (v1 - v0, u1 - u0, 3) uint8, row 0 at the top."""
        u0, v0, u1, v1 = box
        if not self._drawing_alone:
            return self._image[v0:v1, u0:u1].copy()  # type: ignore[index]
        out = np.empty((v1 - v0, u1 - u0, 3), np.uint8)
        r, mujoco = self._renderer, self.plant.mujoco
        if r._gl_context:
            r._gl_context.make_current()
        # OpenGL's rows run bottom-up from the lower-left corner (mujoco.Renderer flips them too).
        rect = mujoco.MjrRect(u0, self.intrinsics.height - v1, u1 - u0, v1 - v0)
        mujoco.mjr_readPixels(out, None, rect, r._mjr_context)
        return np.ascontiguousarray(out[::-1]) if r._gl_context else out

    def _read_gray_in(self, boxes: list[tuple[int, int, int, int]]) -> np.ndarray:
        """Grey levels (H, W) whose pixels in and around ``boxes`` are this frame's, read back alone.

        Around each box: what a detection conclusive in it may read
        (:meth:`TagDetector.read_margin_px`) plus :data:`READOUT_MARGIN_PX`.
        The other pixels are left from earlier frames; no detection reads them.
        """
        k, cv2, gray = self.intrinsics, _cv2(), self._gray
        for detector, box in zip(self._detectors, boxes):
            m = detector.read_margin_px(box) + READOUT_MARGIN_PX
            u0, v0, u1, v1 = box
            u0, v0, u1, v1 = max(u0 - m, 0), max(v0 - m, 0), min(u1 + m, k.width), min(v1 + m, k.height)
            if u1 > u0 and v1 > v0:
                gray[v0:v1, u0:u1] = cv2.cvtColor(self._read((u0, v0, u1, v1)), cv2.COLOR_RGB2GRAY)
        return gray

    def poll(self, t: float, body: np.ndarray, features: np.ndarray) -> list[FeatureMeasurement]:
        """Move the tags to ``features``; capture a frame if one is due; return what is delivered by ``t``."""
        self.plant.set_tags(features[:, 0:3])
        self._values[:] = np.nan
        if t >= self._next_capture / self._pinhole.rate_hz - _TIME_EPS:
            self._capture(t, body, features)
            self._next_capture = math.floor((t + _TIME_EPS) * self._pinhole.rate_hz) + 1
        delivered = []
        while self._pending and self._pending[0].capture_time + self._pinhole.latency_s <= t + _TIME_EPS:
            delivered.append(self._pending.popleft())
        return delivered

    def _capture(self, t, body, features) -> None:
        from ..sim.parts import FeatureMeasurement  # here, not in poll: an import statement at every step costs

        mujoco = self.plant.mujoco
        mujoco.mj_kinematics(self.plant.model, self.plant.data)  # the tags moved since the last step
        self._draw()
        self.last_capture_time = t
        self.frames += 1
        R_WB = rotation_zyx(*body[6:9])
        R_WS = R_WB @ self._R_BS
        origin = body[0:3] + R_WB @ self._r_S
        values = [1.0]
        boxes = [self._predicted_box(j, d.box_guard_px) for j, d in enumerate(self._detectors)]
        gray = None
        if self._detectors and all(b is not None for b in boxes):
            gray = self._read_gray_in(boxes)  # type: ignore[arg-type]
        whole = None  # one cv2.aruco pass over the whole image serves every tag that needs it
        for j, detector in enumerate(self._detectors):
            box = boxes[j]
            quads = detector.find(gray, box) if box is not None and gray is not None else None
            if quads is None:
                if whole is None:
                    gray = detector.gray(self.last_image)  # the whole frame, read back now
                    whole = detector.find(gray)
                quads = whole
            det = detector.detect_gray(gray, quads=quads)
            self._previous[j] = self.last_detections[j]
            self.last_detections[j] = det
            if det is None:
                values += [0.0] + [math.nan] * (len(_PER_TAG) - 1)
                continue
            self.detections += 1
            M_W = origin + R_WS @ det.position_S
            uv, _, _ = self._pinhole.project(body[0:3], R_WB, M_W)
            cov_S = self._pinhole.measurement_covariance_S(det.position_S[2], uv)
            cov_W = R_WS @ cov_S @ R_WS.T
            self._pending.append(FeatureMeasurement(j, t, M_W, 0.5 * (cov_W + cov_W.T)))
            # The tags lie face up with their frame along W's axes (pnmpc.sim.mjcf).
            R_err = R_WS @ det.rotation_S
            rot_err = math.degrees(math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R_err) - 1.0)))))
            pos_err = float(np.linalg.norm(M_W - features[j, 0:3]))
            values += [1.0, *det.corners_px.ravel().tolist(), det.reprojection_error_px, pos_err, rot_err]
        self._values[:] = values

    def _predicted_box(self, j: int, guard_px: int) -> tuple[int, int, int, int] | None:
        """Where tag ``j`` should be in this frame (u0, v0, u1, v1), px, from its last two detections.

        The last frame's corners, moved on by their motion since the frame before
        (when both showed the tag), widened by ``guard_px``, a quarter of the
        tag's width (at least :data:`BOX_MARGIN_PX`) and that motion.  None
        (search the whole image) when the last frame did not show the tag.
        A box that misses is only slower: the detector then searches the whole
        image (:meth:`TagDetector.find`).
        """
        last, before = self.last_detections[j], self._previous[j]
        if last is None:
            return None
        # On Python floats (the corners' mean, shift, extent and margin as NumPy would compute them).
        us, vs = zip(*last.corners_px.tolist())
        du = dv = 0.0
        if before is not None:
            bu, bv = zip(*before.corners_px.tolist())
            du = (us[0] + us[1] + us[2] + us[3]) / 4 - (bu[0] + bu[1] + bu[2] + bu[3]) / 4
            dv = (vs[0] + vs[1] + vs[2] + vs[3]) / 4 - (bv[0] + bv[1] + bv[2] + bv[3]) / 4
        us, vs = [u + du for u in us], [v + dv for v in vs]
        u_lo, u_hi, v_lo, v_hi = min(us), max(us), min(vs), max(vs)
        margin = guard_px + max(BOX_MARGIN_PX, 0.25 * max(u_hi - u_lo, v_hi - v_lo)) + max(abs(du), abs(dv))
        return (
            math.floor(u_lo - margin),
            math.floor(v_lo - margin),
            math.ceil(u_hi + margin) + 1,
            math.ceil(v_hi + margin) + 1,
        )

    def log_values(self) -> np.ndarray:
        """This step's :attr:`log_columns` (NaN when no frame was rendered)."""
        return self._values.copy()

    def close(self) -> None:
        """Free the renderer's GL context (:attr:`last_image` stays readable)."""
        self._keep_capture()
        self._renderer.close()
