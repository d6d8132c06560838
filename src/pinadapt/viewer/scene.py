"""The scene of a run in a meshcat visualizer: the robot, its reference ghost, the end-effector trails, the camera.

:class:`Scene` draws into a live meshcat window or into a :class:`~pinadapt.viewer.commands.Recorder` (for an HTML
file) alike; the motions it is given are checked here, once, for both.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidParameterError
from .commands import Raw, SetObjectGroup
from .meshes import frame_id, robot_items
from .options import TRAIL_COLOR_ACTUAL, TRAIL_COLOR_REFERENCE, ViewOptions

_ROOT = "pinadapt"  # under meshcat's /meshcat
_ROBOT = f"{_ROOT}/robot"
_GHOST = f"{_ROOT}/reference"
_TRAILS = f"{_ROOT}/trails"
_MAX_TRAIL_POINTS = 4000
_LOOP_ONCE, _LOOP_REPEAT = 2200, 2201  # THREE.LoopOnce, THREE.LoopRepeat
_FOV_DEG = 40.0  # vertical field of view of the camera (meshcat's default 75 deg distorts close robots)


def check_motion(robot, t, q, q_ref) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    nq = robot.model.nq
    try:
        t = np.asarray(t, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError("t", t, f"expected numbers, got {t!r}") from exc
    if t.size == 0:
        raise InvalidParameterError("t", t, "is empty")
    if not np.all(np.isfinite(t)):
        raise InvalidParameterError("t", t, "must be finite (no NaN or infinity)")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise InvalidParameterError("t", t, "must be strictly increasing")

    def conf(name, x):
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(name, x, f"expected numbers, got {x!r}") from exc
        if x.ndim == 1 and x.size == nq:
            x = np.repeat(x[None, :], t.size, axis=0)
        if x.shape != (t.size, nq):
            raise InvalidParameterError(name, x, f"expected shape ({t.size}, {nq}) (len(t), nq), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise InvalidParameterError(name, x, "must be finite (no NaN or infinity)")
        return x

    return t, conf("q", q), (None if q_ref is None else conf("q_ref", q_ref))


def configs(robot, name: str, q) -> np.ndarray:
    """``q`` as an (N, nq) array of finite configurations (one (nq,) configuration gives N = 1)."""
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, q, f"expected numbers, got {q!r}") from exc
    arr = arr[None, :] if arr.ndim == 1 else arr
    n = len(arr) if arr.ndim == 2 else 0
    return check_motion(robot, np.arange(max(n, 1), dtype=float), arr, None)[1]


def resample(model, t, q, times) -> np.ndarray:
    """Configurations at ``times``, interpolated on the configuration manifold."""
    out = np.empty((len(times), model.nq))
    if len(t) == 1:
        out[:] = q[0]
        return out
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    for k, (i, s) in enumerate(zip(idx, times, strict=True)):
        a = float(np.clip((s - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0))
        out[k] = q[i] if a == 0.0 else (q[i + 1] if a == 1.0 else pin.interpolate(model, q[i], q[i + 1], a))
    return out


class Scene:
    """Puts one robot (actual + reference ghost + trails) into a meshcat visualizer (a live window or a recorder)."""

    def __init__(
        self,
        vis,
        robot,
        options: ViewOptions | None = None,
        *,
        background: Sequence[float] | None = (1.0, 1.0, 1.0, 0.86, 0.88, 0.92),
        axes: bool = False,
        grid: bool = True,
    ):
        o = ViewOptions() if options is None else options
        ghost, ghost_opacity, ghost_color = o.ghost, o.ghost_opacity, o.ghost_color
        trails, trail_frame, camera_direction = o.trails, o.trail_frame, o.camera_direction
        self.vis = vis
        self.robot = robot
        self.model: pin.Model = robot.model
        self.data = self.model.createData()
        self.items = robot_items(robot)
        self.ghost = bool(ghost)
        self.ghost_opacity = float(np.clip(ghost_opacity, 0.0, 1.0))
        self.ghost_color = None if ghost_color is None else tuple(float(c) for c in ghost_color)
        self.trails = bool(trails)
        self.trail_frame = trail_frame or getattr(robot, "payload_frame", None)
        if self.trail_frame is not None and not self.model.existFrame(self.trail_frame):
            from ..exceptions import UnknownNameError

            raise UnknownNameError("frame", self.trail_frame, [f.name for f in self.model.frames])
        d = np.asarray(camera_direction, dtype=float).reshape(3)
        if not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise InvalidParameterError("camera_direction", camera_direction, "must be a finite non-zero 3-vector")
        self.camera_direction = d / np.linalg.norm(d)
        self.offset = np.zeros(3)
        self.axes = axes
        self.grid = grid
        self._fov_set = False
        self._animated = False
        self._ghost_visible: bool | None = None
        self._load(background)

    # -------------------------------------------------------------- setup
    def _load(self, background) -> None:
        vis = self.vis
        vis[_ROOT].delete()
        for it in self.items:
            vis.window.send(SetObjectGroup(vis[f"{_ROBOT}/{it.name}"].path, it.parts, 1.0))
            if self.ghost:
                path = vis[f"{_GHOST}/{it.name}"].path
                vis.window.send(SetObjectGroup(path, it.parts, self.ghost_opacity, self.ghost_color))
        if background is not None:
            bg = list(background)
            top, bottom = bg[:3], bg[3:6] if len(bg) >= 6 else bg[:3]
            vis["/Background"].set_property("top_color", [float(c) for c in top])
            vis["/Background"].set_property("bottom_color", [float(c) for c in bottom])
        vis["/Axes"].set_property("visible", bool(self.axes))
        vis["/Grid"].set_property("visible", False)  # replaced by a grid sized to the robot
        q0 = pin.neutral(self.model)
        self.display(q0, q0 if self.ghost else None)
        self.frame(q0[None, :])

    def frame(self, qs: np.ndarray) -> None:
        """Centre the scene on the robot over configurations ``qs`` and place the camera to see all of it."""
        qs = np.asarray(qs, dtype=float)
        if len(qs) > 60:
            qs = qs[np.linspace(0, len(qs) - 1, 60).round().astype(int)]
        lo, hi, spheres = np.full(3, np.inf), np.full(3, -np.inf), []
        for q in qs:
            for T, r in zip(self._placements(q), (it.radius for it in self.items), strict=True):
                spheres.append((T.translation.copy(), r))
        for c, r in spheres:
            lo, hi = np.minimum(lo, c - r), np.maximum(hi, c + r)
        if not np.all(np.isfinite(lo)):
            lo, hi = -np.ones(3) * 0.5, np.ones(3) * 0.5
        center = 0.5 * (lo + hi)
        radius = max(max((np.linalg.norm(c - center) + r for c, r in spheres), default=0.5), 0.1)
        dist = 1.15 * radius / math.tan(math.radians(_FOV_DEG) / 2.0)
        self.offset = -center
        T = np.eye(4)
        T[:3, 3] = self.offset
        self.vis[_ROOT].set_transform(T)
        self.vis["/Axes"].set_transform(T)
        self._set_grid(center, radius)
        p = dist * self.camera_direction  # world, relative to the centre; meshcat's camera frame is y-up
        camera = self.vis["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [p[0], p[2], -p[1]])
        if not self._fov_set:
            camera.set_property("fov", _FOV_DEG)
            self._fov_set = True

    def _set_grid(self, center: np.ndarray, radius: float) -> None:
        """A floor grid at z = 0 around the robot (instead of meshcat's 20 m grid, whose long lines some renderers
        drop where they pass behind the camera)."""
        import meshcat.geometry as mg

        if not self.grid:
            return
        spacing = next(s for s in (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0) if s >= radius / 6.0)
        n = max(2, int(math.ceil(1.25 * radius / spacing)))
        cx, cy = (round(float(c) / spacing) * spacing for c in center[:2])
        ticks = np.arange(-n, n + 1) * spacing
        segs = []
        for k in ticks:
            segs += [[cx + k, cy - n * spacing, 0.0], [cx + k, cy + n * spacing, 0.0]]
            segs += [[cx - n * spacing, cy + k, 0.0], [cx + n * spacing, cy + k, 0.0]]
        pts = np.asarray(segs, dtype=np.float32).T
        self.vis[f"{_ROOT}/grid"].set_object(
            mg.LineSegments(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=0xA8ADB8))
        )

    # -------------------------------------------------------------- poses
    def _placements(self, q: np.ndarray) -> list[pin.SE3]:
        pin.forwardKinematics(self.model, self.data, q)
        return [self.data.oMi[it.joint] * it.placement for it in self.items]

    def _show_ghost(self, visible: bool) -> None:
        if visible != self._ghost_visible:  # the server keeps every property sent: send changes only
            self.vis[_GHOST].set_property("visible", visible)
            self._ghost_visible = visible

    def trail_points(self, q: np.ndarray) -> np.ndarray:
        assert self.trail_frame is not None  # trails are drawn only for a frame
        fid = frame_id(self.model, self.trail_frame)
        out = np.empty((len(q), 3))
        for k, qk in enumerate(q):
            pin.forwardKinematics(self.model, self.data, qk)
            out[k] = pin.updateFramePlacement(self.model, self.data, fid).translation
        return out

    def display(self, q: np.ndarray, q_ref: np.ndarray | None = None) -> None:
        if self._animated:  # a still pose: drop the animation, or its mixer would keep moving the nodes
            self.vis.window.send(Raw(_animation_command([], play=False, loop=False)))
            self._animated = False
        for it, T in zip(self.items, self._placements(q), strict=True):
            self.vis[f"{_ROBOT}/{it.name}"].set_transform(T.homogeneous)
        if self.ghost:
            self._show_ghost(q_ref is not None)
            if q_ref is not None:
                for it, T in zip(self.items, self._placements(q_ref), strict=True):
                    self.vis[f"{_GHOST}/{it.name}"].set_transform(T.homogeneous)

    def set_trails(self, q: np.ndarray | None, q_ref: np.ndarray | None) -> None:
        import meshcat.geometry as mg

        self.vis[_TRAILS].delete()
        if not self.trails or self.trail_frame is None:
            return
        for name, qq, color in (("actual", q, TRAIL_COLOR_ACTUAL), ("reference", q_ref, TRAIL_COLOR_REFERENCE)):
            if qq is None or len(qq) < 2:
                continue
            if len(qq) > _MAX_TRAIL_POINTS:
                qq = qq[np.linspace(0, len(qq) - 1, _MAX_TRAIL_POINTS).round().astype(int)]
            pts = self.trail_points(qq).T.astype(np.float32)
            line = mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=color, linewidth=2))
            self.vis[f"{_TRAILS}/{name}"].set_object(line)

    # -------------------------------------------------------------- animation
    def animation(self, t, q, q_ref, *, speed: float, fps: float, loop: bool, play: bool = True) -> dict:
        """The ``set_animation`` command of the motion: simulated time t is shown at clip time (t - t0) / speed."""
        t0, t1 = float(t[0]), float(t[-1])
        step = speed / fps  # simulated seconds per animation frame
        n = int(math.floor((t1 - t0) / step + 1e-9)) + 1
        times = t0 + step * np.arange(n)
        frames = list(np.arange(n, dtype=float))
        if times[-1] < t1 - 1e-12:
            times = np.append(times, t1)
            frames.append((t1 - t0) / step)
        clips = []
        sets = [(_ROBOT, resample(self.model, t, q, times))]
        if self.ghost and q_ref is not None:
            sets.append((_GHOST, resample(self.model, t, q_ref, times)))
        for root, qs in sets:
            pos: list[list[list[list[float]]]] = [[[] for _ in self.items], [[] for _ in self.items]]
            for qk in qs:
                for i, T in enumerate(self._placements(qk)):
                    pos[0][i].append([float(x) for x in T.translation])
                    pos[1][i].append([float(x) for x in pin.Quaternion(T.rotation).coeffs()])  # x, y, z, w
            for i, it in enumerate(self.items):
                keys_p = [{"time": f, "value": v} for f, v in zip(frames, pos[0][i], strict=True)]
                keys_q = [{"time": f, "value": v} for f, v in zip(frames, pos[1][i], strict=True)]
                clip = {
                    "fps": fps,
                    "name": "default",
                    "tracks": [
                        {"name": ".position", "type": "vector3", "keys": keys_p},
                        {"name": ".quaternion", "type": "quaternion", "keys": keys_q},
                    ],
                }
                clips.append({"path": self.vis[f"{root}/{it.name}"].path.lower(), "clip": clip})
        return _animation_command(clips, play=play, loop=loop)

    def animate(self, t, q, q_ref, *, speed: float, fps: float, loop: bool, play: bool = True) -> None:
        if self.ghost:
            self._show_ghost(q_ref is not None)
        self.vis.window.send(Raw(self.animation(t, q, q_ref, speed=speed, fps=fps, loop=loop, play=play)))
        self._animated = True


def _animation_command(clips: list, *, play: bool, loop: bool) -> dict:
    return {
        "type": "set_animation",
        "path": "",
        "animations": clips,
        "options": {
            "play": bool(play),
            "repetitions": float("inf") if loop else 1,
            "loopMode": _LOOP_REPEAT if loop else _LOOP_ONCE,
            "clampWhenFinished": True,
        },
    }


def check_playback(speed, fps) -> tuple[float, float]:
    from .. import validation as val

    speed = val.scalar("speed", speed, low=0.0, low_open=True)
    fps = val.scalar("fps", fps, low=1.0, high=240.0)
    return speed, fps


def result_motion(result, robot, measured: bool):
    """(robot, t, q, q_ref) of a SimulationResult: the valid samples, the true state unless ``measured``."""
    from ..model import load_robot

    if robot is None or isinstance(robot, (str, os.PathLike)):
        name = robot if robot is not None else result.robot
        if not name:
            raise InvalidParameterError("robot", robot, "the result names no robot: pass one")
        robot = load_robot(cast(Any, name))
    t = np.asarray(result.t, dtype=float)
    q = np.asarray(result.q, dtype=float)
    q_true = np.asarray(getattr(result, "q_true", np.zeros(0)), dtype=float)
    if not measured and q_true.shape == q.shape:
        q = q_true
    q_ref: np.ndarray | None = np.asarray(result.q_ref, dtype=float)
    if q_ref is not None and q_ref.shape != q.shape:
        q_ref = None
    n = len(t)
    steps = int(getattr(result, "steps", 0) or 0)
    if 0 < steps + 1 < n:
        n = steps + 1
    ok = np.isfinite(t[:n]) & np.all(np.isfinite(q[:n]), axis=1)
    if q_ref is not None:
        ok &= np.all(np.isfinite(q_ref[:n]), axis=1)
    bad = np.flatnonzero(~ok)
    n = int(bad[0]) if bad.size else n
    if n == 0:
        raise InvalidParameterError("result", result, "has no finite sample to show")
    return robot, t[:n], q[:n], (None if q_ref is None else q_ref[:n])
