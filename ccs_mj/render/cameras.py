"""Camera presets of the CCS scene and the projection of world points to pixels.

Presets (:data:`CAMERAS`): ``iso``, ``side``, ``top`` are cameras of the scene's MJCF
(:func:`fixed_camera`); ``follow`` is a free camera looking at the needle tip
(:class:`FollowCamera`); ``workspace`` frames the 200 mm tissue workspace
(:data:`WORKSPACE_VIEW` at :data:`WORKSPACE_LOOKAT_M`).  :func:`project_m` maps world points
[m] to pixels ``(column, row)`` (from the top-left corner, pixel centres at integers) with
the camera a scene was last updated with.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ccs_mj.core.errors import UserError

CAMERAS = ("iso", "side", "top", "follow", "workspace")


def check_camera(camera: str) -> str:
    """Validate a camera preset name (UserError listing the choices)."""
    if camera not in CAMERAS:
        raise UserError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
    return camera


def fixed_camera(model: mujoco.MjModel, name: str) -> mujoco.MjvCamera:
    """The ``MjvCamera`` of the model's camera ``name`` (UserError when there is none)."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
        raise UserError(f"the scene has no camera named {name!r}; use one of {', '.join(CAMERAS)}")
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = cid
    return cam


@dataclass
class FollowCamera:
    """Free camera looking at the needle tip from a fixed direction (distance m, angles deg)."""

    distance_m: float = 0.09
    azimuth_deg: float = 120.0
    elevation_deg: float = -22.0

    def camera(self, lookat_m: np.ndarray) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = lookat_m
        cam.distance = self.distance_m
        cam.azimuth = self.azimuth_deg
        cam.elevation = self.elevation_deg
        return cam


# Free camera framing the 200 mm tissue workspace (x in [0, 200] mm), for figures and videos.
WORKSPACE_LOOKAT_M = np.array([0.095, 0.0, 0.0])
WORKSPACE_VIEW = FollowCamera(distance_m=0.30, azimuth_deg=105.0, elevation_deg=-38.0)


def project_m(scene: mujoco.MjvScene, width: int, height: int, points_m: np.ndarray) -> np.ndarray:
    """Pixel ``(column, row)`` of world points [m] (… × 3) in ``scene``'s camera, for a ``width × height`` image.

    Uses the scene's GL camera (position, forward, up, frustum) exactly as ``mjr_render``
    sets up the perspective: the horizontal half-extent follows the image aspect ratio.
    Points behind the camera give NaN.
    """
    cams = scene.camera
    pos = 0.5 * (np.asarray(cams[0].pos) + np.asarray(cams[1].pos))
    fwd = np.asarray(cams[0].forward, dtype=float)
    up = np.asarray(cams[0].up, dtype=float)
    right = np.cross(fwd, up)
    c = cams[0]
    near, top, bottom = float(c.frustum_near), float(c.frustum_top), float(c.frustum_bottom)
    half_h = 0.5 * (top - bottom)
    half_w = half_h * width / height
    rel = np.asarray(points_m, dtype=float) - pos
    x, y, z = rel @ right, rel @ up, rel @ fwd
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (x * near / z - float(c.frustum_center)) / half_w
        v = (y * near / z - 0.5 * (top + bottom)) / half_h
    col = 0.5 * (u + 1.0) * width - 0.5
    row = 0.5 * (1.0 - v) * height - 0.5
    out = np.stack([col, row], axis=-1)
    out[z <= 0] = np.nan
    return out
