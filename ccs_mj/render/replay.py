"""Replay of a run log through the MuJoCo scene, frame by frame (:class:`RunReplay`).

Joint positions (:func:`ccs_mj.robot.plant.to_si`), obstacle/target mocap bodies where they were,
the needle shaft as a follow-the-leader tube along the tip path up to the time, the tracked
trajectory and optional candidate trajectories as thin lines.  :func:`frame_times` and
:func:`n_frames_for` give the frame times of a video of it.

Units: everything public is in mm (world frame = needle frame, entry at the origin, +x
insertion, z up) except where a name ends in ``_m``; MuJoCo itself runs in metres.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import mujoco
import numpy as np

from ccs_mj.core.errors import UserError
from ccs_mj.render.cameras import WORKSPACE_LOOKAT_M, WORKSPACE_VIEW, FollowCamera, check_camera, fixed_camera
from ccs_mj.render.decorations import Style, arc_keep, polyline_ok, subsample_idx
from ccs_mj.render.offscreen import OffscreenRenderer
from ccs_mj.render.paths import Tracked
from ccs_mj.render.rundata import RunData
from ccs_mj.robot import plant as ccs_model

# Geom group the replay moves geoms it replaces into (not shown by the default MjvOption).
HIDDEN_GROUP = 5
_M_PER_MM = 1.0e-3


class RunReplay:
    """A run log replayed through the MuJoCo scene, frame by frame.

    ``trajectory`` (P×3 mm, or a time-ordered list of ``(t_switch s, P×3 mm)``: the one
    switched to last before the frame time) is drawn whole as a thin line (being tracked);
    the logged ``desired`` history up to the frame time as a brighter line; ``candidates``
    (K×P×3 mm, NaN-padded) as faint thin lines.  ``camera`` is one of :data:`CAMERAS`;
    ``msaa`` is the offscreen multisampling (0 = off, fastest on software GL; 4 = smoother).
    """

    def __init__(
        self,
        run: RunData,
        renderer_size: tuple[int, int] = (640, 480),
        camera: str = "iso",
        *,
        trajectory: np.ndarray | Tracked | None = None,
        candidates: np.ndarray | None = None,
        style: Style | None = None,
        follow: FollowCamera | None = None,
        msaa: int = 0,
        offscreen: bool = True,
    ) -> None:
        self.run = run
        self.style = style or Style()
        self.camera_name = check_camera(camera)
        self.follow = follow or FollowCamera()
        s = run.summary
        needle_d = float(s.get("needle_diameter_mm") or 0.432)
        target_r = float(s.get("target_radius_mm") or s.get("target_tolerance_mm") or 1.0)
        radii = np.where(run.obstacle_radius > 0, run.obstacle_radius, 1.0)
        obstacles0 = [(run.obstacles[0, i], float(radii[i])) for i in range(run.obstacles.shape[1])]
        target0 = run.target[0] if np.all(np.isfinite(run.target[0])) else np.zeros(3)
        self.sim = ccs_model.build_model(obstacles0, target0, target_r, needle_d)
        m = self.sim.model
        self._needle_r_m = 0.5 * needle_d * _M_PER_MM
        self._target_r_m = target_r * _M_PER_MM
        # The robot's straight cannula tube would poke straight through the tissue; the shaft
        # is drawn instead (straight from the cannula carriage to the entry, then the tip path).
        self._cannula_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "cannula_tube")
        for name in ("cannula_tube", "tip_geom"):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid >= 0:
                m.geom_group[gid] = HIDDEN_GROUP
        self._target_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "target_geom")
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if self.style.floor not in ("plain", "textured", "none"):
            raise UserError(f"Style.floor must be 'plain', 'textured' or 'none', got {self.style.floor!r}")
        if floor >= 0 and self.style.floor == "plain":
            m.geom_matid[floor] = -1
            m.geom_rgba[floor] = self.style.floor_rgba
        elif floor >= 0 and self.style.floor == "none":
            m.geom_group[floor] = HIDDEN_GROUP
        # Render-speed settings of this (private) model copy: software GL pays per triangle
        # and per sample; a 16x8 capsule mesh and no MSAA keep a frame at a few ms.
        m.vis.quality.offsamples = int(msaa)
        m.vis.quality.numslices = 16
        m.vis.quality.numstacks = 8
        # Shadows stay off: a token shadow map instead of the scene's 4096² one (64 MB, about
        # 0.1 s of context set-up), and an offscreen buffer of exactly the frame size (the
        # scene asks for 1280×960; every frame clears the whole buffer).
        m.vis.quality.shadowsize = 16
        w, h = renderer_size
        m.vis.global_.offwidth, m.vis.global_.offheight = int(w), int(h)
        self._height = int(h)
        # offscreen=False: no GL context (the interactive viewer draws the decorations into its own scene)
        self.renderer: OffscreenRenderer | None = OffscreenRenderer(m, w, h) if offscreen else None
        self._fixed = None if camera in ("follow", "workspace") else fixed_camera(m, camera)
        # Precomputed decimations (indices into the log).
        self._shaft_keep = arc_keep(run.tip, self.style.max_shaft_segments)
        self._desired_keep = (None if run.desired is None
                              else subsample_idx(run.n, 4 * self.style.max_line_segments))
        if trajectory is None:
            self.tracked: Tracked = []
        elif isinstance(trajectory, np.ndarray):
            self.tracked = [(-math.inf, polyline_ok(trajectory, self.style.max_line_segments))]
        else:
            self.tracked = sorted((float(t), polyline_ok(p, self.style.max_line_segments)) for t, p in trajectory)
        self._tracked_t = np.array([t for t, _ in self.tracked])
        self.candidates = self._prep_candidates(candidates)
        self._px_m: float | None = None

    def set_run(self, run: RunData) -> None:
        """Replace the log by a longer one of the same run (live viewing of a run being written).

        The scene (model, obstacles, target) stays the one built for the first log; only the
        samples and the decimations of the shaft and desired history are recomputed.
        """
        if run.obstacles.shape[1:] != self.run.obstacles.shape[1:]:
            raise UserError("the run's obstacle count changed; open it again")
        self.run = run
        self._shaft_keep = arc_keep(run.tip, self.style.max_shaft_segments)
        self._desired_keep = (None if run.desired is None
                              else subsample_idx(run.n, 4 * self.style.max_line_segments))

    def _prep_candidates(self, candidates: np.ndarray | None) -> list[np.ndarray]:
        if candidates is None:
            return []
        c = np.asarray(candidates, float)
        if c.ndim == 2:
            c = c[None]
        if c.ndim != 3 or c.shape[2] != 3:
            raise UserError(f"candidates must be K x P x 3 (mm), got shape {c.shape}")
        c = c[: self.style.max_candidates]
        return [polyline_ok(k, self.style.max_candidate_segments) for k in c]

    # context management
    def __enter__(self) -> RunReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()

    # state
    def pose(self, i: int) -> None:
        """Put the robot, obstacles, target and tip marker where they were at sample ``i``."""
        run, sim = self.run, self.sim
        d = sim.data
        q = run.joints[i]
        d.qpos[sim.qpos_adr] = ccs_model.to_si(np.where(np.isfinite(q), q, 0.0))  # NaN (partial log) -> home
        obs = run.obstacles[i]
        ccs_model.set_mocap(sim, tip_mm=run.tip[i] if np.all(np.isfinite(run.tip[i])) else None,
                            obstacles_mm=obs if obs.size and np.all(np.isfinite(obs)) else None,
                            target_mm=run.target[i] if np.all(np.isfinite(run.target[i])) else None)
        mujoco.mj_kinematics(sim.model, d)
        mujoco.mj_camlight(sim.model, d)

    def camera(self, i: int) -> mujoco.MjvCamera:
        """The MjvCamera of sample ``i`` (fixed preset, or the free follow camera)."""
        if self._fixed is not None:
            return self._fixed
        if self.camera_name == "workspace":
            return WORKSPACE_VIEW.camera(WORKSPACE_LOOKAT_M)
        return self.follow.camera(self.run.tip[i] * _M_PER_MM)

    def _pixel_m(self) -> float:
        """World size [m] of a pixel at the camera's distance from the workspace.

        Computed from the camera pose and fovy (needs :meth:`pose` first); fixed cameras
        measure from the midpoint of entry and initial target, the follow camera from the tip.
        """
        if self._px_m is not None and self.camera_name != "follow":
            return self._px_m
        m, d = self.sim.model, self.sim.data
        if self.camera_name == "workspace":
            dist, fovy = WORKSPACE_VIEW.distance_m, float(m.vis.global_.fovy)
        elif self._fixed is None:
            dist, fovy = self.follow.distance_m, float(m.vis.global_.fovy)
        else:
            cid = self._fixed.fixedcamid
            mid = 0.5 * (self.run.tip[0] + self.run.target[0]) * _M_PER_MM
            if not np.all(np.isfinite(mid)):
                mid = np.array([0.1, 0.0, 0.0])
            dist, fovy = float(np.linalg.norm(d.cam_xpos[cid] - mid)), float(m.cam_fovy[cid])
        self._px_m = 2.0 * dist * math.tan(math.radians(fovy) / 2.0) / self._height
        return self._px_m

    def tip_radius_m(self) -> float:
        st = self.style
        if st.tip_radius_mm is not None:
            return st.tip_radius_mm * _M_PER_MM
        return max(1.5 * self._needle_r_m, st.tip_px * self._pixel_m())

    def shaft_radius_m(self) -> float:
        st = self.style
        if st.shaft_radius_mm is not None:
            return st.shaft_radius_mm * _M_PER_MM
        return max(self._needle_r_m, st.shaft_px * self._pixel_m())

    def decorate(self, i: int, sink: object | None = None) -> None:
        """Append the shaft, lines and tip marker of sample ``i`` to the renderer's scene.

        ``sink`` (anything with ``add_tube``, ``add_polyline``, ``add_sphere`` in metres, e.g.
        :class:`ccs_mj.render.viewer.SceneSink`) receives them instead.
        """
        r, run, st = (sink or self.renderer), self.run, self.style
        shaft_r = self.shaft_radius_m()
        # Straight cannula from the carriage to the entry point, while it is outside.
        entry = run.tip[0] * _M_PER_MM
        if self._cannula_geom >= 0:
            d = self.sim.data
            half = d.geom_xmat[self._cannula_geom].reshape(3, 3)[:, 2] * self.sim.model.geom_size[self._cannula_geom, 1]
            c = d.geom_xpos[self._cannula_geom]
            start = c - half if (c - half)[0] < (c + half)[0] else c + half  # rear end (insertion is +x)
            if start[0] < entry[0]:
                r.add_tube(np.stack([start, entry]), shaft_r, st.cannula_rgba)
        # Follow-the-leader shaft: the tip path up to now.
        keep = self._shaft_keep[: np.searchsorted(self._shaft_keep, i, side="right")]
        path = np.vstack([run.tip[keep], run.tip[i:i + 1]]) * _M_PER_MM
        r.add_tube(path, shaft_r, st.shaft_rgba)
        # Candidate and tracked trajectories.
        for c in self.candidates:
            r.add_polyline(c * _M_PER_MM, st.candidate_px, st.candidate_rgba)
        if self.tracked:
            k = int(np.searchsorted(self._tracked_t, run.t[i], side="right")) - 1
            if k >= 0:
                r.add_polyline(self.tracked[k][1] * _M_PER_MM, st.line_px, st.trajectory_rgba)
        if run.desired is not None and self._desired_keep is not None:
            k = self._desired_keep[: np.searchsorted(self._desired_keep, i, side="right")]
            hist = np.vstack([run.desired[k], run.desired[i:i + 1]])
            if len(hist) > st.max_line_segments:
                hist = hist[subsample_idx(len(hist), st.max_line_segments)]
            r.add_polyline(hist * _M_PER_MM, st.line_px, st.desired_rgba)
            if np.all(np.isfinite(run.desired[i])):
                r.add_sphere(run.desired[i] * _M_PER_MM, 0.6 * self.tip_radius_m(), st.desired_rgba, 0.4)
        r.add_sphere(run.tip[i] * _M_PER_MM, self.tip_radius_m(), st.tip_rgba, st.tip_emission)

    def frame(self, i: int) -> np.ndarray:
        """Render sample ``i`` (H×W×3 uint8, no HUD)."""
        self._prepare(i)
        return self.renderer.render()

    def frames(self, indices: Iterable[int]) -> Iterator[np.ndarray]:
        """The frames of the samples ``indices``, pixel for pixel those of :meth:`frame`, pipelined:
        the next sample's scene is built while software GL rasterises this one, and the next frame is
        drawn while the caller handles this one (HUD, encoder). So while a frame is handled, the
        scene (and :meth:`project_mm`) is already the next sample's: project with :meth:`frame`."""
        idx = [int(i) for i in indices]
        r = self.renderer
        if idx:
            self._prepare(idx[0])
            r.submit()
        for k in range(len(idx)):
            more = k + 1 < len(idx)
            if more:
                self._prepare(idx[k + 1])
            f = r.read()
            if more:
                r.submit()
            yield f

    def _prepare(self, i: int) -> None:
        """The scene of sample ``i``: pose, camera, decorations."""
        self.pose(i)
        self._grow_target()
        self.renderer.update(self.sim.data, self.camera(i))
        self.decorate(i)

    def _grow_target(self) -> None:
        if self._target_geom < 0:
            return
        r = max(self._target_r_m, self.style.target_min_px * self._pixel_m())
        self.sim.model.geom_size[self._target_geom, 0] = r
        self.sim.model.geom_rbound[self._target_geom] = r

    def project_mm(self, points_mm: np.ndarray) -> np.ndarray:
        """Pixel ``(column, row)`` of world points [mm] in the last rendered frame's camera."""
        return self.renderer.project_m(np.asarray(points_mm, float) * _M_PER_MM)


def frame_times(t0: float, t1: float, n_frames: int) -> np.ndarray:
    """Evenly spaced frame times [s] from ``t0`` to ``t1`` inclusive (one frame: ``t1``)."""
    if n_frames <= 1:
        return np.array([t1], dtype=float)
    return np.linspace(t0, t1, n_frames)


def n_frames_for(duration_s: float, fps: float) -> int:
    """Frames of a ``duration_s`` video at ``fps`` (at least 1)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise UserError(f"video duration must be > 0 s, got {duration_s!r}")
    if not (math.isfinite(fps) and fps > 0):
        raise UserError(f"fps must be > 0, got {fps!r}")
    return max(1, int(round(duration_s * fps)))
