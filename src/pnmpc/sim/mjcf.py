"""The MuJoCo model (MJCF) of a platform and its scene, generated from the platform file.

:func:`scene_mjcf` writes one ``<mujoco>`` document:

* ``vehicle``: a free body whose frame is B (FLU, origin at the centre of
  mass), with the platform's (true) mass and full inertia as an explicit
  ``<inertial>`` (the visual geometry has no mass);
* one site ``rotor{i}`` per rotor at ``r_i``, its z axis along the rotor's own
  (possibly tilted) axis ``a_i``, and one actuator ``thrust{i}`` on it with
  ``gear = [0, 0, 1, 0, 0, -s_i kappa_i]``: a control value ``f_i`` (N) is the
  thrust along ``a_i`` together with its reaction moment
  ``-s_i kappa_i f_i a_i`` (``docs/formats.md``), applied at ``r_i``;
* visual geometry: hub, arms, rotor discs (coloured by spin), the camera;
  four landing feet that collide with the ground (a scenario may start landed);
* camera ``onboard`` at the sensor pose with the platform's intrinsics
  (:func:`pnmpc.perception.render_backend.camera_intrinsic_attributes`,
  exact for any ``fx, fy, cx, cy``), and a chase camera ``chase`` that
  follows the vehicle without turning with it;
* a textured ground plane at z = 0;
* one mocap body ``tag{j}`` per feature: a square carrying the tag36h11 code
  ``j`` (:func:`pnmpc.perception.apriltag.tag_texture`) whose black square is
  ``tag_size_m`` wide, face up, its centre 1 mm above the feature's position
  (so that it does not coincide with the ground); the plant moves it along the
  scenario's motion.

Camera frames.  The sensor frame S (``docs/formats.md``: x right, y down, z
along the optical axis; OpenCV's) and the MuJoCo camera frame C (x right, y
up, looking along -z) differ by a half turn about x:
``R_SC = diag(1, -1, -1)``, so the ``onboard`` camera's orientation in B is
``R_BC = R_BS @ R_SC`` (the identity for the usual down-looking sensor,
``rotation_rpy_deg: [180, 0, 0]``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import MissingExtraError
from ..platform import CameraIntrinsics, Platform

__all__ = ["CHASE_OFFSET_M", "CHASE_TARGET_M", "SceneOptions", "feet_height", "quat_from_matrix", "scene_mjcf"]

#: Where the chase camera sits relative to the vehicle, in W, m (behind, to the side, a little above),
#: and the point it looks at (below the vehicle, so that the marker under it is in the picture).
CHASE_OFFSET_M = (-2.4, -1.7, 0.3)
CHASE_TARGET_M = (0.0, 0.0, -0.6)

# The tag is a thin box standing on the feature's point: its printed face is 1 mm above it (a face at
# the point itself would coincide with the ground plane and flicker with it).
_TAG_FACE_HALF_THICKNESS_M = 5e-4
_FOOT_RADIUS_M = 0.015


@dataclass(frozen=True)
class SceneOptions:
    """What the scene needs besides the platform.

    Attributes
    ----------
    timestep_s : float
        MuJoCo's step, s (the physics step; <= 1 ms).
    n_tags : int
        Number of tags (mocap bodies), one per feature; tag j carries code j.
    tag_size_m : float
        Edge of each tag's black square, m.
    onboard : CameraIntrinsics
        Intrinsics of the onboard camera as rendered.
    chase_size : tuple of int
        ``(width, height)`` of the chase camera's image, px.
    """

    timestep_s: float
    n_tags: int
    tag_size_m: float
    onboard: CameraIntrinsics
    chase_size: tuple[int, int] = (480, 480)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (MuJoCo's order) of a rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _v(x: Sequence[float]) -> str:
    return " ".join(repr(float(a)) for a in x)


def _arm_span(platform: Platform) -> float:
    return float(max(np.linalg.norm(r.position[:2]) for r in platform.rotors))


def feet_height(platform: Platform) -> float:
    """Height of B's origin above the ground when the vehicle stands on its feet, m."""
    lowest = min(0.0, float(platform.sensor.position[2]) - 0.03, min(float(r.position[2]) for r in platform.rotors))
    return -(lowest - 0.04) + _FOOT_RADIUS_M


def _look_at_quat(offset: Sequence[float], target: Sequence[float]) -> np.ndarray:
    """Orientation of a MuJoCo camera at ``offset`` looking at ``target``, horizon level."""
    back = np.asarray(offset, dtype=float) - np.asarray(target, dtype=float)
    back /= np.linalg.norm(back)  # the camera's +z points away from the target
    x = np.cross([0.0, 0.0, 1.0], back)
    x /= np.linalg.norm(x)
    y = np.cross(back, x)
    return quat_from_matrix(np.column_stack([x, y, back]))


def scene_mjcf(platform: Platform, options: SceneOptions) -> tuple[str, dict[str, bytes]]:
    """The MJCF document of the platform in its scene, and its assets.

    Parameters
    ----------
    platform : Platform
        The *true* platform (mass, inertia, rotor geometry and drag ratio of
        the plant; model mismatch is applied before).
    options : SceneOptions

    Returns
    -------
    xml : str
    assets : dict of str to bytes
        PNG textures, for ``mujoco.MjModel.from_xml_string(xml, assets)``.
    """
    from ..perception.apriltag import tag_texture
    from ..perception.render_backend import R_SC, camera_intrinsic_attributes, tag_geom_half_size

    try:
        import cv2
    except ImportError as exc:
        raise MissingExtraError(
            "the MuJoCo scene's tag textures need opencv-python-headless: pip install 'pnmpc[mujoco]'"
        ) from exc

    J = platform.inertia
    arm = _arm_span(platform)
    disc = max(0.04, 0.45 * arm * math.sin(math.pi / platform.n_rotors))
    foot_z = -(feet_height(platform) - _FOOT_RADIUS_M)
    sensor = platform.sensor
    q_cam = quat_from_matrix(sensor.rotation @ R_SC)
    cam_attrs = " ".join(f'{k}="{v}"' for k, v in camera_intrinsic_attributes(options.onboard).items())
    k = options.onboard
    off_w, off_h = max(k.width, options.chase_size[0]), max(k.height, options.chase_size[1])

    rotors, actuators = [], []
    for i, r in enumerate(platform.rotors):
        kappa = r.propeller.drag_coefficient / r.propeller.thrust_coefficient
        colour = "0.85 0.25 0.2 0.6" if r.spin > 0 else "0.2 0.35 0.85 0.6"
        rotors.append(
            f'<geom type="capsule" fromto="0 0 0 {_v(r.position)}" size="0.008" class="visual" rgba="0.2 0.2 0.2 1"/>\n'
            f'<site name="rotor{i}" pos="{_v(r.position)}" zaxis="{_v(r.axis)}" size="0.01"/>\n'
            f'<geom type="cylinder" pos="{_v(r.position)}" zaxis="{_v(r.axis)}" size="{disc!r} 0.004" '
            f'class="visual" rgba="{colour}"/>'
        )
        actuators.append(
            f'<general name="thrust{i}" site="rotor{i}" gear="0 0 1 0 0 {-r.spin * kappa!r}" ctrllimited="false"/>'
        )
    feet = "\n".join(
        f'<geom name="foot{i}" type="sphere" pos="{_v([0.8 * arm * math.cos(a), 0.8 * arm * math.sin(a), foot_z])}" '
        f'size="{_FOOT_RADIUS_M}" rgba="0.1 0.1 0.1 1" contype="1" conaffinity="1" mass="0"/>'
        for i, a in enumerate(np.pi / 4 + np.arange(4) * np.pi / 2)
    )
    legs = "\n".join(
        f'<geom type="capsule" fromto="{_v([0.8 * arm * math.cos(a), 0.8 * arm * math.sin(a), 0.0])} '
        f'{_v([0.8 * arm * math.cos(a), 0.8 * arm * math.sin(a), foot_z])}" size="0.005" class="visual" '
        f'rgba="0.3 0.3 0.3 1"/>'
        for a in np.pi / 4 + np.arange(4) * np.pi / 2
    )
    assets: dict[str, bytes] = {}
    tag_assets, tag_bodies = [], []
    half = tag_geom_half_size(options.tag_size_m)
    for j in range(options.n_tags):
        ok, png = cv2.imencode(".png", tag_texture(j, pixels_per_cell=16)[:, :, ::-1])
        assert ok
        assets[f"tag{j}.png"] = png.tobytes()
        tag_assets.append(
            f'<texture name="tag{j}" type="2d" file="tag{j}.png"/>\n'
            f'<material name="tag{j}" texture="tag{j}" texrepeat="1 1" texuniform="false" specular="0" shininess="0"/>'
        )
        tag_bodies.append(
            f'<body name="tag{j}" mocap="true" pos="0 0 0">\n'
            f'  <geom type="box" size="{half!r} {half!r} {_TAG_FACE_HALF_THICKNESS_M!r}" '
            f'pos="0 0 {_TAG_FACE_HALF_THICKNESS_M!r}" material="tag{j}" contype="0" conaffinity="0"/>\n'
            f"</body>"
        )
    chase = CHASE_OFFSET_M
    xml = f"""<mujoco model="pnmpc_{platform.name}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{options.timestep_s!r}" integrator="RK4" gravity="0 0 {-platform.gravity!r}"/>
  <visual>
    <global offwidth="{off_w}" offheight="{off_h}"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.01" zfar="60"/>
  </visual>
  <default>
    <default class="visual"><geom contype="0" conaffinity="0" mass="0" group="1"/></default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.93 0.97" width="64" height="64"/>
    <texture name="ground" type="2d" builtin="checker" rgb1="0.42 0.45 0.40" rgb2="0.50 0.53 0.47"
             width="256" height="256" mark="edge" markrgb="0.35 0.37 0.33"/>
    <material name="ground" texture="ground" texrepeat="30 30" specular="0" shininess="0"/>
    {chr(10).join(tag_assets)}
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 10" dir="0.2 0.1 -1" diffuse="0.4 0.4 0.4" castshadow="false"/>
    <geom name="ground" type="plane" size="30 30 0.1" material="ground" contype="1" conaffinity="1"/>
    {chr(10).join(tag_bodies)}
    <body name="vehicle" pos="0 0 0">
      <freejoint name="vehicle"/>
      <inertial pos="0 0 0" mass="{platform.mass!r}"
                fullinertia="{_v([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])}"/>
      <geom type="box" size="{0.35 * arm!r} {0.25 * arm!r} 0.025" class="visual" rgba="0.25 0.25 0.28 1"/>
      {chr(10).join(rotors)}
      {legs}
      {feet}
      <geom type="box" pos="{_v(sensor.position)}" quat="{_v(q_cam)}" size="0.015 0.015 0.01" class="visual"
            rgba="0.05 0.05 0.05 1"/>
      <camera name="onboard" pos="{_v(sensor.position)}" quat="{_v(q_cam)}" {cam_attrs}/>
      <camera name="chase" mode="trackcom" pos="{_v(chase)}" quat="{_v(_look_at_quat(chase, CHASE_TARGET_M))}" fovy="45"/>
    </body>
  </worldbody>
  <actuator>
    {chr(10).join(actuators)}
  </actuator>
</mujoco>
"""
    return xml, assets
