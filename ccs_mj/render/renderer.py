"""Offscreen MuJoCo rendering of the CCS scene and replay of run logs (compatibility module).

The pieces live in one module per concept; this module re-exports their public names so
``from ccs_mj.render.renderer import ...`` keeps working:

* :mod:`ccs_mj.render.offscreen` — :class:`OffscreenRenderer` (GL context, framebuffer,
  ``MjvScene``), :data:`MAX_FRAMEBUFFER`;
* :mod:`ccs_mj.render.decorations` — :class:`Style` and the tubes, lines and spheres added
  to the scene;
* :mod:`ccs_mj.render.cameras` — camera presets (:data:`CAMERAS`, :class:`FollowCamera`,
  :data:`WORKSPACE_VIEW`) and the projection of world points to pixels;
* :mod:`ccs_mj.render.rundata` — :class:`RunData`, :func:`load_run`;
* :mod:`ccs_mj.render.paths` — :func:`load_trajectories` (and the arc point lists);
* :mod:`ccs_mj.render.replay` — :class:`RunReplay`, :data:`HIDDEN_GROUP`,
  :func:`frame_times`, :func:`n_frames_for`.

Units: everything public is in mm (world frame = needle frame, entry at the origin, +x
insertion, z up) except where a name ends in ``_m``; MuJoCo itself runs in metres.
Pixel coordinates are ``(column, row)`` from the top-left corner, pixel centres at integers.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from ccs_mj.render import cameras as _cameras  # noqa: E402
from ccs_mj.render import decorations as _decorations  # noqa: E402
from ccs_mj.render import offscreen as _offscreen  # noqa: E402
from ccs_mj.render import rundata as _rundata  # noqa: E402
from ccs_mj.render.cameras import (  # noqa: E402
    CAMERAS,
    WORKSPACE_LOOKAT_M,
    WORKSPACE_VIEW,
    FollowCamera,
    check_camera,
)
from ccs_mj.render.decorations import Style  # noqa: E402
from ccs_mj.render.offscreen import MAX_FRAMEBUFFER, OffscreenRenderer  # noqa: E402
from ccs_mj.render.paths import Tracked, load_trajectories  # noqa: E402
from ccs_mj.render.replay import HIDDEN_GROUP, RunReplay, frame_times, n_frames_for  # noqa: E402
from ccs_mj.render.rundata import RunData, load_run  # noqa: E402

# The former module-private helpers, under their old names.
_bilinear_skybox = _offscreen._bilinear_skybox
_arr = _rundata._arr
_fixed_camera = _cameras.fixed_camera
_subsample_idx = _decorations.subsample_idx
_arc_keep = _decorations.arc_keep
_polyline_ok = _decorations.polyline_ok

__all__ = [
    "CAMERAS",
    "HIDDEN_GROUP",
    "MAX_FRAMEBUFFER",
    "WORKSPACE_LOOKAT_M",
    "WORKSPACE_VIEW",
    "FollowCamera",
    "OffscreenRenderer",
    "RunData",
    "RunReplay",
    "Style",
    "Tracked",
    "check_camera",
    "frame_times",
    "load_run",
    "load_trajectories",
    "n_frames_for",
]
