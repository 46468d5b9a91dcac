"""Clearance checks and joint paths of the arms, from what the robot believes (commanded joints,
the object at its believed pose).

A planned move never disturbs the object: every joint path it executes (parking the other arm,
via postures, the move itself) is checked, configuration by configuration, densely enough that no
point of the arm moves more than :data:`PATH_STEP_M` between two checks, to keep
:data:`OBJECT_MARGIN_M` from the object at its believed pose and :data:`ENV_MARGIN_M` from the
table and the other arm.
"""
from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from actnerf_lite.robot.arms import HOME, PARK, JointPath, other_arm
from actnerf_lite.robot.collision import CellParts, Clearance, CollisionChecker
from actnerf_lite.robot.motion import Servos
from actnerf_lite.robot.scene import check_arm, free_joint_qpos

#: Clearance every planned move keeps from the object at its believed pose, and from the table,
#: the floor and the other arm.
OBJECT_MARGIN_M = 0.02
ENV_MARGIN_M = 0.01
#: Largest displacement of any point of the arm between two configurations a path check tests:
#: the commanded path then keeps at least (margin - step / 2) of clearance everywhere.
PATH_STEP_M = 0.01

#: The object's pose, or a function of the moving arm's configuration (an object carried in the hand).
ObjectPose = np.ndarray | Callable[[np.ndarray], np.ndarray]


class PathPlanner:
    """Clearance of configurations and joint paths of one arm with everything else as the robot
    believes it: the other arm at ``others`` (default: parked), the commanded fingers
    (``servos.fingers``), the object at ``T_obj`` (default: ``believed()``)."""

    def __init__(self, model: mujoco.MjModel, parts: CellParts, checker: CollisionChecker, servos: Servos,
                 believed: Callable[[], np.ndarray]):
        self.model, self.parts, self.checker, self.servos = model, parts, checker, servos
        self.believed = believed

    def _config(self, arm: str, T_obj: np.ndarray | None, others: dict[str, np.ndarray] | None) -> np.ndarray:
        """A full qpos from what the robot believes: the other arm at ``others`` (default:
        parked), commanded fingers, the object at ``T_obj`` (None: left for the caller); ``arm``'s
        joints are set by the caller."""
        qpos = self.model.qpos0.copy()
        for a, h in self.parts.arms.items():
            qpos[h.qpos] = PARK
            qpos[h.finger_qpos] = self.servos.fingers[a]
        for a, qa in (others or {}).items():
            if a != arm:
                qpos[self.parts.arms[check_arm(a)].qpos] = qa
        if T_obj is not None:
            qpos[self.parts.obj_slice] = free_joint_qpos(T_obj)
        return qpos

    def _slack_fn(self, arm: str, T_obj: ObjectPose, others, allow, object_margin: float,
                  env_margin: float) -> Callable[[np.ndarray], tuple[float, str]]:
        """``q -> (slack, pair)`` of ``arm`` with everything else fixed (the object at ``T_obj``,
        or at ``T_obj(q)`` when it is a function of the configuration)."""
        moving = callable(T_obj)
        base = self._config(arm, None if moving else T_obj, others)
        adr, index, obj = self.parts.arms[arm].qpos, self.parts.arm_index[arm], self.parts.obj_slice

        def slack(q: np.ndarray) -> tuple[float, str]:
            qpos = base.copy()
            qpos[adr] = q
            if moving:
                qpos[obj] = free_joint_qpos(T_obj(q))
            return self.checker.slack(qpos, index, allow, object_margin, env_margin)

        return slack

    def clearance(self, arm: str, q: np.ndarray, T_obj: np.ndarray | None = None,
                  others: dict[str, np.ndarray] | None = None, allow: np.ndarray | None = None,
                  object_margin: float = OBJECT_MARGIN_M, env_margin: float = ENV_MARGIN_M) -> Clearance:
        """Clearance check of one configuration: ``arm`` at ``q`` with the object at ``T_obj``
        (default: its believed pose) and the other arm at ``others`` (default: parked), keeping
        ``object_margin`` from the object and ``env_margin`` from the table, floor and other arm.
        Pairs of geoms both in ``allow`` (e.g. the fingers and the object of a grasp) are ignored."""
        T_obj = self.believed() if T_obj is None else T_obj
        slack, pair = self._slack_fn(check_arm(arm), T_obj, others, allow, object_margin, env_margin)(
            np.asarray(q, float))
        if slack >= 0:
            return Clearance(True, "ok", slack)
        return Clearance(False, f"collision: {pair} ({-slack * 1000:.0f} mm inside the safety margin)", slack)

    def check_path(self, arm: str, waypoints: np.ndarray, q_from: np.ndarray | None = None,
                   T_obj: ObjectPose | None = None, others: dict[str, np.ndarray] | None = None,
                   allow: np.ndarray | None = None, object_margin: float = OBJECT_MARGIN_M,
                   env_margin: float = ENV_MARGIN_M, carry_radius_m: float = 0.0) -> Clearance:
        """Clearance check of the straight joint-space polyline ``q_from`` (default: the commanded
        joints) -> ``waypoints`` (K, 7), the path :meth:`Servos.run_joint_trajectory` follows.

        Each stretch is checked at configurations so close that no point of the arm (bound:
        :func:`~actnerf_lite.robot.arms.sweep_radii`, plus ``carry_radius_m`` for a held object)
        moves more than :data:`PATH_STEP_M` between two of them. ``T_obj`` is the object pose, or
        a function of the configuration (an object carried in the hand). A path may start inside
        the margins (an arm that the touch guard stopped) as long as it moves away: its slack must
        not shrink until it is clear. A path from a clear start whose last configuration is inside
        the margins is refused before the walk (the answer is the same, sooner: most refused flip
        approaches end inside them)."""
        arm = check_arm(arm)
        T_obj = self.believed() if T_obj is None else T_obj
        slack_at = self._slack_fn(arm, T_obj, others, allow, object_margin, env_margin)
        radii = self.parts.radii[arm] + carry_radius_m
        q_prev = self.servos.commanded[arm] if q_from is None else np.asarray(q_from, float)
        s_prev, _ = slack_at(q_prev)
        escaping, worst = s_prev < 0, s_prev
        way = np.atleast_2d(np.asarray(waypoints, float))
        if not escaping and len(way):  # a path from a clear start that ends inside the margins fails: say so at once
            q_last = way[-2] if len(way) > 1 else q_prev
            s, pair = slack_at(q_last + (way[-1] - q_last) * 1.0)  # the very configuration the walk ends on
            if s < 0:
                return Clearance(False, f"collision: {pair} ({-s * 1000:.0f} mm inside the safety margin) where the "
                                 "path ends", s)
        for q1 in way:
            n = max(1, int(np.ceil(float(np.abs(q1 - q_prev) @ radii) / PATH_STEP_M)))
            for k in range(1, n + 1):
                s, pair = slack_at(q_prev + (q1 - q_prev) * (k / n))
                if s < 0 and not (escaping and s >= s_prev - 1e-6):
                    return Clearance(False, f"collision: {pair} ({-s * 1000:.0f} mm inside the safety margin)", s)
                escaping = escaping and s < 0
                s_prev, worst = s, min(worst, s)
            q_prev = q1
        return Clearance(True, "ok", worst)

    def plan_joint_path(self, arm: str, q_to: np.ndarray, q_from: np.ndarray | None = None,
                        T_obj: np.ndarray | None = None, others: dict[str, np.ndarray] | None = None,
                        allow: np.ndarray | None = None) -> JointPath:
        """A checked joint path of ``arm`` from ``q_from`` (default: its commanded joints) to
        ``q_to``, with the object at ``T_obj`` (default: believed) and the other arm at ``others``
        (default: parked): straight, or through a raised home posture turned toward the start/goal,
        with the wrist set first or last; the first option that :meth:`check_path` passes (pairs of
        geoms both in ``allow`` are not checked)."""
        arm = check_arm(arm)
        q_from = self.servos.commanded[arm].copy() if q_from is None else np.asarray(q_from, float)
        q_to = np.asarray(q_to, float)
        high_from, high_to = HOME.copy(), HOME.copy()
        high_from[0], high_to[0] = q_from[0], q_to[0]
        wrist_to, wrist_from = high_to.copy(), high_from.copy()
        wrist_to[4:], wrist_from[4:] = q_to[4:], q_from[4:]
        options = [[], [high_to], [high_from, high_to], [wrist_from, high_from, high_to, wrist_to],
                   [high_to, wrist_to], [wrist_from, high_from, high_to]]
        first = ""
        for vias in options:
            way = np.array(vias + [q_to])
            check = self.check_path(arm, way, q_from, T_obj=T_obj, others=others, allow=allow)
            if check.ok:
                return JointPath(True, "ok", arm, way)
            first = first or check.reason
        return JointPath(False, f"{arm}: no joint path keeps the safety margins (direct or via a raised "
                         f"posture); direct: {first}", arm, np.zeros((0, 7)))

    def plan_park(self, arm: str) -> JointPath:
        """The checked path that parks the arm other than ``arm`` (``arm`` held at its commanded
        joints); ok with no waypoints when it is parked already. Every move and flip parks the
        other arm through this path first."""
        other = other_arm(arm)
        commanded = self.servos.commanded
        if np.allclose(commanded[other], PARK):
            return JointPath(True, "ok", other, np.zeros((0, 7)))
        path = self.plan_joint_path(other, PARK, others={arm: commanded[arm]})
        if not path.ok:
            path.reason = f"cannot park the {other} arm: {path.reason}"
        return path
