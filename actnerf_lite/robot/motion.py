"""The arms' servos: commanded joints and fingers, physics stepping, and guarded execution of
joint paths with min-jerk timing.

While a trajectory runs, the physics is watched: an arm geom within :data:`TOUCH_WATCH_M` of the
object stops the arm where it is, and the execution fails with the reason. Paths are planned and
checked by :mod:`actnerf_lite.robot.paths`.
"""
from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from actnerf_lite.robot.arms import (
    FINGER_OPEN,
    PARK,
    PEAK_SPEED,
    Execution,
    JointPath,
    min_jerk_duration,
    min_jerk_path,
    other_arm,
)
from actnerf_lite.robot.collision import CellParts, CollisionChecker
from actnerf_lite.robot.scene import ARM_NAMES

#: During execution, an arm geom this close to the object (measured joints, true object pose: what
#: a proximity or contact sensor reports) stops the arm, before it pushes.
TOUCH_WATCH_M = 0.005


class TouchWatch:
    """The touch guard of a trajectory: the distance between the arms (measured joints) and the
    object (true pose), checked whenever the arms may have covered the gap since the last check.

    An arm that starts closer than :data:`TOUCH_WATCH_M` (stopped there before) may only move
    away: the limit is then its starting distance less 0.5 mm. Between checks, the arms' motion is
    bounded by the joint changes times the sweep radii (plus the finger travel)."""

    def __init__(self, data: mujoco.MjData, parts: CellParts, checker: CollisionChecker,
                 allow: np.ndarray | None) -> None:
        self.data, self.parts, self.checker = data, parts, checker
        self.arm_geoms = parts.is_arm_geom.copy()
        if allow is not None:
            self.arm_geoms[allow] = False
        arms = parts.arms
        self.idx = np.concatenate([np.concatenate([arms[a].qpos, arms[a].finger_qpos]) for a in ARM_NAMES])
        self.weight = np.concatenate([np.concatenate([parts.radii[a], np.ones(2)]) for a in ARM_NAMES])
        self.q_prev = data.qpos[self.idx]
        d0, _ = self._nearest()
        self.limit = min(TOUCH_WATCH_M, d0 - 5e-4)
        self._rearm(d0)

    def _nearest(self) -> tuple[float, str]:
        return self.checker.nearest(self.data.qpos, self.arm_geoms, self.parts.is_object_geom)

    def _rearm(self, dist: float) -> None:
        self.budget = (dist if np.isfinite(dist) else self.checker.detect_m) - self.limit
        self.moved = 0.0

    def check(self) -> str:
        """After a physics step: the pair that came too close, or ""."""
        q = self.data.qpos[self.idx]
        step = float(np.abs(q - self.q_prev) @ self.weight)
        self.q_prev = q
        self.moved += step
        if self.moved + step < self.budget:
            return ""
        dist, pair = self._nearest()
        if dist < self.limit:
            return pair
        self._rearm(dist)
        return ""


class Servos:
    """The position servos of both arms and their fingers: what is commanded (``commanded``: (7,)
    joints per arm, ``fingers``: the opening of each finger per arm), stepping the physics, and
    running joint trajectories with the touch guard."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, parts: CellParts, checker: CollisionChecker):
        self.model, self.data, self.parts, self.checker = model, data, parts, checker
        #: called with ``data`` after every physics step (e.g. to record an episode for a replay)
        self.on_step: Callable[[mujoco.MjData], None] | None = None
        self.commanded: dict[str, np.ndarray] = {}
        self.fingers: dict[str, float] = {}

    def park_all(self) -> None:
        """Command (and put) both arms parked with open hands."""
        self.commanded = {a: PARK.copy() for a in ARM_NAMES}
        self.fingers = {a: FINGER_OPEN for a in ARM_NAMES}
        for h in self.parts.arms.values():
            self.data.qpos[h.qpos] = PARK
            self.data.qpos[h.finger_qpos] = FINGER_OPEN

    def apply_ctrl(self) -> None:
        """Send the commanded joints and fingers to the servos."""
        for a, h in self.parts.arms.items():
            self.data.ctrl[h.act] = self.commanded[a]
            self.data.ctrl[h.finger_act] = self.fingers[a]

    def step(self, seconds: float) -> None:
        """Advance the physics with the current servo targets."""
        for _ in range(int(round(seconds / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)
            if self.on_step is not None:
                self.on_step(self.data)

    def move_seconds(self, arm: str, q: np.ndarray) -> float:
        """Simulated seconds to bring ``arm`` to ``q``, parking the other arm first if needed."""
        t = min_jerk_duration(self.commanded[arm], q)
        other = other_arm(arm)
        if not np.allclose(self.commanded[other], PARK):
            t += min_jerk_duration(self.commanded[other], PARK)
        return t

    def run_path(self, path: JointPath, peak_speed: float = PEAK_SPEED, settle_s: float = 0.25,
                 allow_touch: np.ndarray | None = None) -> Execution:
        """Execute a checked :class:`JointPath` with the touch guard on."""
        if not path.ok:
            raise ValueError(f"cannot run a path that failed its check: {path.reason}")
        if len(path.waypoints) == 0:
            return Execution(True, "ok", 0.0)
        return self.run_joint_trajectory({path.arm: path.waypoints}, settle_s=settle_s, peak_speed=peak_speed,
                                         allow_touch=allow_touch)

    def run_joint_trajectory(self, targets: dict[str, np.ndarray], settle_s: float = 0.25,
                             fingers: dict[str, float] | None = None, peak_speed: float = PEAK_SPEED,
                             guard: bool = True, allow_touch: np.ndarray | None = None) -> Execution:
        """Drive arms through joint waypoints (per arm a (7,) target or a (K, 7) path) with one
        min-jerk profile along the path (timed so the fastest joint peaks at ``peak_speed``),
        optionally moving fingers linearly, then let the servos settle.

        With ``guard`` (the default) every physics step is watched: when a geom of an arm, other
        than those in ``allow_touch``, comes within :data:`TOUCH_WATCH_M` of the object (or, for an
        arm that starts that close, any closer than it started), the moving arms stop and hold
        their measured configuration, and the result is not ok."""
        fingers = fingers or {}
        sim0 = self.data.time
        way = {a: np.vstack([self.commanded[a], np.atleast_2d(np.asarray(q, float))]) for a, q in targets.items()}
        f0 = {a: self.fingers[a] for a in fingers}
        length = max([min_jerk_path(w, np.ones(1))[1] for w in way.values()] + [0.0])
        dur = max(0.3, 1.875 * length / peak_speed) if targets else 0.0
        dur = max(dur, 0.3 if fingers else 0.0)
        dt = self.model.opt.timestep
        n = int(np.ceil(dur / dt))
        s = (np.arange(1, n + 1) * dt) / max(dur, 1e-9)
        paths = {a: min_jerk_path(w, s)[0] for a, w in way.items()}
        n_settle = int(round(settle_s / dt))
        watch = TouchWatch(self.data, self.parts, self.checker, allow_touch) if guard else None
        for i in range(n + n_settle):
            if i < n:
                for a, path in paths.items():
                    self.commanded[a] = path[i]
                for a, f in fingers.items():
                    self.fingers[a] = f0[a] + (f - f0[a]) * min(1.0, s[i])
                self.apply_ctrl()
            mujoco.mj_step(self.model, self.data)
            if self.on_step is not None:
                self.on_step(self.data)
            touch = watch.check() if watch is not None else ""
            if touch:
                self.hold(list(targets) + list(fingers))
                phase = "moving" if i < n else "settling"
                return Execution(False, f"touched the object while {phase}: {touch} within "
                                 f"{TOUCH_WATCH_M * 1000:.0f} mm; the arm stopped and holds its configuration",
                                 self.data.time - sim0)
        mujoco.mj_forward(self.model, self.data)
        return Execution(True, "ok", self.data.time - sim0)

    def hold(self, arms: list[str], settle_s: float = 0.2) -> None:
        """Stop: command the measured joints of ``arms`` (fingers as they were commanded) and let
        the servos come to rest."""
        for a in dict.fromkeys(arms):
            self.commanded[a] = self.data.qpos[self.parts.arms[a].qpos].copy()
        self.apply_ctrl()
        self.step(settle_s)
        mujoco.mj_forward(self.model, self.data)
