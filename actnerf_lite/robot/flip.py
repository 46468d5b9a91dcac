"""Flip(grasp): grasp the object from the side, lift it, turn it over, put it back (paper IV-C).

The grasp is the lateral, horizontal-hand grasp that works for these bases: the hand comes down
beside the object with its approach axis horizontal, slides in so the finger pads straddle the
object, closes, lifts 14 cm, rolls 180 degrees about its own approach axis (a horizontal axis
through the grasp point), lowers the object onto its former top face, opens and backs out. Where
the object ends up is :func:`intended_flip_pose`, a pure function of the grasp and the believed
object pose: what the planner's flip branch, the flip plan and ``FlipResult`` all use.

The plan is a chain of 6-D grasp-site targets solved by sequential mink IK from the previous
solution; arms, approach sides, wrist rolls, several IK solutions of the grasp pose (most
wrist-roll room first) and both roll directions are tried in turn, and the first plan whose whole
joint path passes the workcell's clearance checks (with the object where it would be: at rest
before, in the hand while carried, at the intended pose after) is executed. Planning uses only
the workcell's public primitives (:meth:`PathPlanner.clearance`, :meth:`PathPlanner.check_path`,
:meth:`PathPlanner.plan_joint_path`, :meth:`PathPlanner.plan_park` of ``wc.paths``,
:meth:`WristIK.site_ik` of ``wc.ik``, the guarded trajectories of ``wc.servos``, ...)
and what the robot knows (the believed object pose and the grasp).

The outcome (``FlipResult.ok`` and the errors against the intended pose) is measured on the true
state: a real robot would observe it; the learner must use only ``ok`` and
``T_world_obj_intended``, and let pose recovery estimate the new pose.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.constants import MAX_OPENING_M, MIN_GRASP_HEIGHT_M, PAD_DEPTH_M
from actnerf_lite.perception.grasps import Grasp
from actnerf_lite.robot.arms import (
    FINGER_OPEN,
    PARK,
    PEAK_SPEED,
    POS_TOL_M,
    ROT_TOL_DEG,
    JointPath,
    site_pose,
)
from actnerf_lite.robot.scene import DEFAULT_LAYOUT, GRASP_SITE_Z, Layout
from actnerf_lite.robot.truth import Truth

#: Widths up to this leave the open fingers clear of a curved side while they slide on.
FREE_WIDTH_M = 0.065
LIFT_M = 0.14
#: Fingertips reach this far past the grasp site; the approach starts this much further out.
FINGERTIP_M = 0.035
APPROACH_CLEARANCE_M = 0.03
PLACE_CLEARANCE_M = 0.004
APPROACH_HEIGHT_M = 0.20
ROLL_STEPS = 12
CARRY_SPEED = 0.35  # rad/s peak while holding the object
#: Clearances of the flip's own stretches near the object: the descent beside it and the rise
#: after the release keep FLIP_OBJECT_MARGIN_M from it; while the hand slides in and lets go, only
#: the fingers may come within the touch guard's distance (``Workcell.touch_watch_m``: the guard is
#: on in those stretches and stops any other part of the arm that close) plus GUARD_TRACKING_M for
#: the servos' tracking; while it holds the object (the guard off) only the fingers may touch it.
#: Everything keeps FLIP_ENV_MARGIN_M from the table.
FLIP_OBJECT_MARGIN_M = 0.01
GUARD_TRACKING_M = 0.002
FLIP_ENV_MARGIN_M = 0.005
#: While held, the object may move this much in the hand (m, deg) and still count as held.
HOLD_DRIFT = (0.01, 10.0)


def default_grasp(obj, T_world_obj: np.ndarray | None = None) -> Grasp:
    """Lateral grasp across the object's narrower horizontal side, at mid-height (raised on short
    objects so that the hand clears the table), the pads near the face at the end of the longer
    side where the mesh's centroid lies (the mug's body, not its handle): as deep as possible
    (up to 2.5 cm) where the object is at most ``FREE_WIDTH_M`` wide (curved sides: the open
    fingers then slide on without pushing it), else 2.5 cm deep.

    "Horizontal" and "raised" are with respect to the object axis nearest the world's up at
    ``T_world_obj`` (None: upright, +z): -z for the object upside down, x or y on its side (the
    grasp's ``up_obj``)."""
    ext = np.asarray(obj.extents, float)
    up_w = np.array([0.0, 0.0, 1.0]) if T_world_obj is None else np.asarray(T_world_obj)[:3, :3].T[:, 2]
    up_i = int(np.argmax(np.abs(up_w)))
    up = 1.0 if up_w[up_i] >= 0 else -1.0
    i, j = [k for k in range(3) if k != up_i]
    close_i, along_i = (i, j) if ext[i] <= ext[j] else (j, i)
    h = up * max(0.0, MIN_GRASP_HEIGHT_M - ext[up_i] / 2)
    sign = -1.0 if float(np.asarray(obj.mesh.centroid)[along_i]) < -0.002 else 1.0
    half = ext[along_i] / 2
    options = [(sign * max(0.0, half - d),
                _width_at(obj.mesh, along_i, close_i, sign * max(0.0, half - d), h, up_i))
               for d in np.arange(PAD_DEPTH_M, 0.0099, -0.0025)]
    best = next((o for o in options if o[1] <= FREE_WIDTH_M), options[0])
    center = np.zeros(3)
    center[along_i], center[up_i] = best[0], h
    axis = np.zeros(3)
    axis[close_i] = 1.0
    up_obj = np.zeros(3)
    up_obj[up_i] = up
    return Grasp(center, axis, best[1], up_obj=up_obj)


def _width_at(mesh, along_i: int, close_i: int, coord: float, h: float, up_i: int = 2) -> float:
    """Width of a mesh along axis ``close_i`` on the line (axis ``along_i`` = coord, axis
    ``up_i`` = h): from the cross-section of the mesh by the plane ``along_i = coord``."""
    normal = np.zeros(3)
    normal[along_i] = 1.0
    section = mesh.section(plane_origin=normal * coord, plane_normal=normal)
    hits = []
    for curve in ([] if section is None else section.discrete):
        p, q = curve[:-1], curve[1:]
        cross = (p[:, up_i] - h) * (q[:, up_i] - h) <= 0
        dz = np.where(np.abs(q[:, up_i] - p[:, up_i]) < 1e-12, 1e-12, q[:, up_i] - p[:, up_i])
        t = np.clip((h - p[:, up_i]) / dz, 0.0, 1.0)
        hits.extend((p[:, close_i] + t * (q[:, close_i] - p[:, close_i]))[cross])
    return float(np.ptp(hits)) if len(hits) >= 2 else float(mesh.extents[close_i])


def intended_flip_pose(grasp: Grasp, T_world_obj: np.ndarray, obj, layout: Layout = DEFAULT_LAYOUT) -> np.ndarray:
    """The object pose (4, 4) the flip of ``grasp`` intends, with the object at ``T_world_obj``.

    The hand holds the object at the grasp point and rolls 180 degrees about its approach axis,
    the horizontal direction perpendicular to the fingers' closing direction; the object is then
    put down on the table (its lowest bounding-box corner on the table top). Pure numpy: the
    rotation of pi about that axis through the grasp point, then a vertical shift."""
    T_wo = geo.check_finite_pose(T_world_obj, "T_world_obj")
    g = (T_wo @ np.append(grasp.center_obj, 1.0))[:3]
    axis = _approach_axis(grasp, T_wo)
    R = Rotation.from_rotvec(np.pi * axis).as_matrix()
    T = geo.make_pose(R @ T_wo[:3, :3], g + R @ (T_wo[:3, 3] - g))
    return _on_table(obj, T, layout)


def _closing_direction(grasp: Grasp, T_wo: np.ndarray) -> np.ndarray:
    """The horizontal world direction the fingers close along."""
    c = T_wo[:3, :3] @ grasp.closing_axis_obj
    c[2] = 0.0
    n = np.linalg.norm(c)
    if n < 1e-6:
        raise ValueError("the grasp's closing axis is vertical at this object pose: no lateral grasp")
    return c / n


def _approach_axis(grasp: Grasp, T_wo: np.ndarray) -> np.ndarray:
    """A horizontal approach direction of the hand for ``grasp`` (the other is its opposite)."""
    return np.cross([0.0, 0.0, 1.0], _closing_direction(grasp, T_wo))


def _on_table(obj, T_world_obj: np.ndarray, layout: Layout) -> np.ndarray:
    """``T_world_obj`` moved vertically so that its lowest bounding-box corner is on the table."""
    T = geo.check_finite_pose(T_world_obj, "T_world_obj").copy()
    T[2, 3] -= _lowest_z(obj, T) - layout.table_top_z
    return T


def _lowest_z(obj, T: np.ndarray) -> float:
    corners = np.array(list(itertools.product(*[(-e / 2, e / 2) for e in obj.extents])))
    return float((corners @ T[:3, :3].T + T[:3, 3])[:, 2].min())


@dataclass
class FlipResult:
    """Outcome of a flip. ``T_world_obj_intended``: :func:`intended_flip_pose` of the grasp (the
    nominal start of pose recovery). ``rot_err_deg`` / ``pos_err_m``: final true pose against the
    intended one (evaluation only)."""

    ok: bool
    reason: str
    T_world_obj_intended: np.ndarray | None = None
    arm: str = ""
    seconds_wall: float = 0.0
    seconds_sim: float = 0.0
    rot_err_deg: float = float("nan")
    pos_err_m: float = float("nan")
    #: the touch guard stopped the arm on the way (it holds where it stopped, maybe against the
    #: object: :meth:`~actnerf_lite.robot.workcell.Workcell.withdraw` takes it away)
    arm_stopped: bool = False


@dataclass
class Segment:
    """One stretch of a flip: joint waypoints (K, 7) followed at ``speed``, then the fingers set
    to ``fingers`` (None: unchanged). ``carry``: the object moves with the hand (the touch guard
    is off); otherwise the guard watches every geom of the arm but the fingers."""

    name: str
    q: np.ndarray
    speed: float = PEAK_SPEED
    fingers: float | None = None
    carry: bool = False


@dataclass
class FlipPlan:
    """Outcome of :meth:`FlipPlanner.plan`: when ``ok``, the arm, the segments to execute and the
    checked path that parks the other arm first."""

    ok: bool
    reason: str
    arm: str = ""
    segments: list[Segment] = field(default_factory=list)
    T_world_obj_intended: np.ndarray | None = None
    residual: float = float("inf")
    approach: np.ndarray | None = None
    park: JointPath | None = None


def _hand_rotation(closing: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """Grasp-site rotation: y = closing direction, z = approach direction."""
    return np.stack([np.cross(closing, approach), closing, approach], axis=1)


def _half_extent_along(obj, R_wo: np.ndarray, d: np.ndarray) -> float:
    """Half of the object's bounding-box extent along a world direction ``d``."""
    return float(np.sum(np.abs(R_wo.T @ d) * np.asarray(obj.extents) / 2))


def _line(R: np.ndarray, p0: np.ndarray, p1: np.ndarray, step_m: float = 0.02) -> list[np.ndarray]:
    """Poses with rotation ``R`` along the segment p0 -> p1 (excluding p0), ``step_m`` apart."""
    n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step_m)))
    return [geo.make_pose(R, p0 + (p1 - p0) * k / n) for k in range(1, n + 1)]


class FlipPlanner:
    """Plans and executes flips on a :class:`~actnerf_lite.robot.workcell.Workcell` through its
    public primitives (see the module docstring)."""

    def __init__(self, wc) -> None:
        self.wc = wc
        self.ik = {a: wc.ik.site_ik(a, "grasp", max_iters=80) for a in wc.arms}

    # ---------------------------------------------------------------- planning
    def plan(self, grasp: Grasp) -> FlipPlan:
        """A plan for the flip of ``grasp`` at the believed object pose whose whole path passes
        the clearance checks (``ok``), or ``ok=False`` and the reason. Tries each arm, approach
        side and wrist roll (closing sign), several IK solutions of the grasp pose and both roll
        directions; returns the first plan that passes."""
        return self._plan(grasp, roll=True)

    def plan_lift(self, grasp: Grasp) -> FlipPlan:
        """A plan to grasp, lift (``LIFT_M``), hold, put back, release and retreat, without the
        roll: the flip's approach, close and lift segments, a "hold" segment (the executor holds
        it for the time asked), then "lower" back to the grasp height (the fingers open at its
        end) and "retreat". ``T_world_obj_intended`` is where the object is put back: at the
        believed pose, on the table."""
        return self._plan(grasp, roll=False)

    def _plan(self, grasp: Grasp, roll: bool) -> FlipPlan:
        wc = self.wc
        T_wo = wc.believed_object_pose
        T_int = intended_flip_pose(grasp, T_wo, wc.obj, wc.layout) if roll else _on_table(wc.obj, T_wo, wc.layout)
        what = "flip" if roll else "lift"
        tilt = float(np.degrees(np.arcsin(min(1.0, abs((T_wo[:3, :3] @ grasp.closing_axis_obj)[2])))))
        if tilt > 20.0:
            return FlipPlan(False, f"the grasp's closing axis is {tilt:.0f} deg from horizontal at the believed object "
                            "pose: the gripper closes horizontally; give the grasp for the object as it rests "
                            "(Grasp.up_obj = the world's up in the object frame)", T_world_obj_intended=T_int)
        if grasp.width_m > MAX_OPENING_M - 0.001:
            return FlipPlan(False, f"grasp width {grasp.width_m * 100:.1f} cm does not fit the "
                            f"{MAX_OPENING_M * 100:.0f} cm gripper opening", T_world_obj_intended=T_int)
        g = (T_wo @ np.append(grasp.center_obj, 1.0))[:3]
        if g[2] < wc.layout.table_top_z + MIN_GRASP_HEIGHT_M - 0.005:
            return FlipPlan(False, f"grasp point {100 * (g[2] - wc.layout.table_top_z):.1f} cm above the table: "
                            f"the hand needs {100 * MIN_GRASP_HEIGHT_M:.0f} cm; grasp higher on the object",
                            T_world_obj_intended=T_int)
        c = _closing_direction(grasp, T_wo)
        side = _approach_axis(grasp, T_wo)
        offset = float(np.dot(g - T_wo[:3, 3], side))
        approaches = [-side] if offset > 0.01 else [side] if offset < -0.01 else [side, -side]
        reasons = []
        for arm in wc.arms:
            park = wc.paths.plan_park(arm)
            if not park.ok:
                reasons.append(park.reason)
                continue
            for a, cs in itertools.product(approaches, (1.0, -1.0)):
                for q_grasp in self._grasp_solutions(arm, geo.make_pose(_hand_rotation(cs * c, a), g)):
                    for rs in ((1.0, -1.0) if roll else (0.0,)):
                        p = self._plan_one(arm, g, cs * c, a, rs, T_wo, T_int, q_grasp)
                        if p.ok:
                            p.park = park
                            return p
                        reasons.append(p.reason)
        if not reasons:
            reasons = ["the grasp pose is out of reach of both arms"]
        return FlipPlan(False, f"no {what} plan keeps the clearances: " + "; ".join(sorted(set(reasons))[:3]),
                        T_world_obj_intended=T_int)

    def _grip(self, arm: str) -> np.ndarray:
        """Geoms that may touch while grasping: the fingers of ``arm`` and the object."""
        return np.concatenate([self.wc.arms[arm].finger_geoms, self.wc.object_geoms])

    def _grasp_solutions(self, arm: str, T: np.ndarray, keep: int = 3) -> list[np.ndarray]:
        """Distinct clear IK solutions of the grasp pose (open hand), wrist roll (q7) near either
        end of its range first, so that the 180-degree roll has room."""
        wc = self.wc
        sols: list[np.ndarray] = []
        for seed in wc.ik.seed_postures(arm, T[:3, 3]):
            for q7 in (2.4, -2.4):
                q0 = seed.copy()
                q0[6] = q7
                q, pe, re = self.ik[arm].solve(T, q0, roll_free=False, posture=q0)
                if pe > POS_TOL_M or re > ROT_TOL_DEG:
                    continue
                if not wc.paths.clearance(arm, q, allow=self._grip(arm), object_margin=0.0,
                                    env_margin=FLIP_ENV_MARGIN_M).ok:
                    continue
                if all(np.max(np.abs(q - other)) > 0.3 for other in sols):
                    sols.append(q)
        sols.sort(key=lambda q: -abs(q[6]))
        return sols[:keep]

    def _chain(self, arm: str, q0: np.ndarray, targets: list[np.ndarray], what: str,
               needed: int | None = None) -> tuple[np.ndarray, float] | str:
        """Sequential IK through ``targets``, each from the previous solution: (K, 7), worst
        residual. With ``needed``, a chain that fails after that many points is cut there."""
        out, worst, q = [], 0.0, q0
        for i, T in enumerate(targets):
            q, pe, re = self.ik[arm].solve(T, q, roll_free=False, posture=q)
            if pe > POS_TOL_M or re > ROT_TOL_DEG:
                if needed is not None and i >= needed:
                    break
                return f"{arm}: {what} point {i + 1}/{len(targets)} out of reach ({pe * 1000:.0f} mm / {re:.0f} deg)"
            worst = max(worst, pe + 0.0025 * re)
            out.append(q)
        return np.array(out), worst

    def _plan_one(self, arm: str, g: np.ndarray, closing: np.ndarray, approach: np.ndarray,
                  roll_sign: float, T_wo: np.ndarray, T_int: np.ndarray, q_grasp: np.ndarray) -> FlipPlan:
        """Chain IK from the grasp solution forward (lift, roll, place, retreat) and backward
        (the approach), then check the clearances along the whole joint path. ``roll_sign`` 0:
        no roll (the lift: lift, hold, lower back, retreat)."""
        wc = self.wc
        R = _hand_rotation(closing, approach)
        z = np.array([0.0, 0.0, 1.0])
        s = float(np.dot(g - T_wo[:3, 3], approach))
        back = s + _half_extent_along(wc.obj, T_wo[:3, :3], approach) + FINGERTIP_M + APPROACH_CLEARANCE_M
        T_go = geo.invert(geo.make_pose(R, g)) @ T_wo  # the object in the hand frame while held
        lift = g + z * LIFT_M
        R_roll = [Rotation.from_rotvec(approach * roll_sign * np.pi * k / ROLL_STEPS).as_matrix() @ R
                  for k in range(1, ROLL_STEPS + 1)] if roll_sign else []
        R_end = R_roll[-1] if R_roll else R
        T_after = geo.make_pose(R_end, lift) @ T_go  # held at the top of the roll: T_int, raised
        # release no lower than the hand can go: small objects are let go a little above the table
        drop = min(_lowest_z(wc.obj, T_after) - wc.layout.table_top_z - PLACE_CLEARANCE_M,
                   lift[2] - wc.layout.table_top_z - MIN_GRASP_HEIGHT_M)
        place = lift - z * drop
        pre, out = g - approach * back, place - approach * back
        up = z * APPROACH_HEIGHT_M
        to_pre = _line(R, g, pre)  # backward from the grasp: the insertion, reversed
        back_chain = self._chain(arm, q_grasp, to_pre + _line(R, pre, pre + up), "approach",
                                 needed=len(to_pre) + 4)  # at least 8 cm above the start
        carry = (_line(R, g, lift) + [geo.make_pose(Rk, lift) for Rk in R_roll]
                 + _line(R_end, lift, place))
        to_out = _line(R_end, place, out)
        fwd_chain = self._chain(arm, q_grasp, carry + to_out + _line(R_end, out, out + up),
                                "lift-roll-place-retreat", needed=len(carry) + len(to_out) + 4)
        for chain in (back_chain, fwd_chain):
            if isinstance(chain, str):
                return FlipPlan(False, chain, arm)
        (qb, wb), (qf, wf) = back_chain, fwd_chain
        descent, insertion = qb[len(to_pre):][::-1], qb[:len(to_pre)][::-1]  # high -> pre, pre -> grasp
        i_out = len(carry)
        i_up = i_out + len(to_out)
        via_in = wc.paths.plan_joint_path(arm, descent[0], T_obj=T_wo)
        via_out = wc.paths.plan_joint_path(arm, PARK, q_from=qf[-1], T_obj=T_int)
        for path, what in ((via_in, "to the approach"), (via_out, "back to park")):
            if not path.ok:
                return FlipPlan(False, f"{arm}: no clear joint path {what}: {path.reason}", arm)
        grip = self._grip(arm)
        ik = self.ik[arm]
        held = dict(allow=grip, object_margin=0.0, env_margin=FLIP_ENV_MARGIN_M)
        near = dict(allow=grip, object_margin=wc.touch_watch_m + GUARD_TRACKING_M, env_margin=FLIP_ENV_MARGIN_M)
        free = dict(object_margin=FLIP_OBJECT_MARGIN_M, env_margin=FLIP_ENV_MARGIN_M)
        checks = [
            ("descent", descent[1:], descent[0], T_wo, free, 0.0),
            ("insertion", np.vstack([insertion[1:], q_grasp[None]]), insertion[0], T_wo, near, 0.0),
            ("carry", qf[:i_out], q_grasp, lambda q: ik.fk(q) @ T_go, held,
             GRASP_SITE_Z + 0.5 * float(np.linalg.norm(wc.obj.extents))),
            ("release", qf[i_out:i_up], qf[i_out - 1], T_int, near, 0.0),
            ("rise", qf[i_up:], qf[i_up - 1], T_int, free, 0.0),
        ]
        for what, way, q_from, T_obj, margins, carry_r in checks:
            res = wc.paths.check_path(arm, way, q_from=q_from, T_obj=T_obj, carry_radius_m=carry_r, **margins)
            if not res.ok:
                return FlipPlan(False, f"{arm}: {what}: {res.reason}", arm)
        n_lift, n_roll = len(_line(R, g, lift)), len(R_roll)
        middle = ([Segment("roll", qf[n_lift:n_lift + n_roll], CARRY_SPEED, carry=True),
                   Segment("place", qf[n_lift + n_roll:i_out], CARRY_SPEED, fingers=FINGER_OPEN, carry=True)]
                  if n_roll else
                  [Segment("hold", qf[n_lift - 1:n_lift], CARRY_SPEED, carry=True),
                   Segment("lower", qf[n_lift:i_out], CARRY_SPEED, fingers=FINGER_OPEN, carry=True)])
        segments = [
            Segment("approach", np.vstack([via_in.waypoints, descent[1:], insertion[1:], q_grasp[None]])),
            Segment("close", q_grasp[None], CARRY_SPEED, fingers=0.0, carry=True),
            Segment("lift", qf[:n_lift], CARRY_SPEED, carry=True),
            *middle,
            Segment("retreat", np.vstack([qf[i_out:], via_out.waypoints])),
        ]
        return FlipPlan(True, "ok", arm, segments, T_int, max(wb, wf), approach)

    # ---------------------------------------------------------------- execution
    def flip(self, grasp: Grasp | None = None) -> FlipResult:
        """Plan and execute the flip of ``grasp`` (None: :func:`default_grasp`); evaluate it on
        the true state. When no plan exists nothing moves."""
        wc = self.wc
        t0, sim0 = time.perf_counter(), wc.data.time
        plan = self.plan(grasp if grasp is not None else default_grasp(wc.obj, wc.believed_object_pose))
        if not plan.ok:
            return FlipResult(False, plan.reason, plan.T_world_obj_intended, seconds_wall=time.perf_counter() - t0)
        truth = Truth(wc)
        up0 = truth.object_up_axis()
        run = self._execute(plan)
        if run.stopped:
            return FlipResult(False, run.stopped, plan.T_world_obj_intended, plan.arm, time.perf_counter() - t0,
                              wc.data.time - sim0, arm_stopped=True)
        ok, why, rot, pos = evaluate_flip(truth, plan.T_world_obj_intended, wc.layout.table_top_z, up0)
        return FlipResult(ok and not run.lost, run.lost or why, plan.T_world_obj_intended, plan.arm,
                          time.perf_counter() - t0, wc.data.time - sim0, rot, pos)

    def lift(self, grasp: Grasp | None = None, hold_s: float = 2.0) -> "LiftResult":
        """Plan (:meth:`plan_lift`) and execute a grasp-lift-hold of ``grasp`` (None:
        :func:`default_grasp`), then put the object back, open and retreat. Judged on the true
        state: ok when the object rose at least half of ``LIFT_M`` and, at the end of the
        ``hold_s`` seconds, is still up and has not moved in the hand (it moves with the hand).
        When no plan exists nothing moves."""
        if not (np.isfinite(hold_s) and hold_s >= 0):
            raise ValueError(f"hold_s must be a number of seconds >= 0, got {hold_s}")
        wc = self.wc
        t0, sim0 = time.perf_counter(), wc.data.time
        plan = self.plan_lift(grasp if grasp is not None else default_grasp(wc.obj, wc.believed_object_pose))
        if not plan.ok:
            return LiftResult(False, f"no collision-free plan: {plan.reason}", seconds_wall=time.perf_counter() - t0)
        run = self._execute(plan, hold_s)
        # held, then the guard stopped the release or the retreat: still a success (put_back False)
        ok = not run.lost and run.lift_m >= 0.5 * LIFT_M and run.held_s >= hold_s - 1e-9
        reason = "ok" if ok else run.lost or run.stopped
        return LiftResult(ok, reason, run.lift_m, run.held_s, plan.arm, time.perf_counter() - t0,
                          wc.data.time - sim0, run.drift_m, run.drift_deg, put_back=not run.stopped)

    def _execute(self, plan: FlipPlan, hold_s: float = 0.0) -> "_Run":
        """Park the other arm, open the hand, run the plan's segments (the "hold" segment for
        ``hold_s`` seconds), watching the true object: when it slipped while lifting or dropped
        while holding, the fingers open and the remaining carried segments are skipped (straight
        to the retreat); a guarded segment that stops ends the execution there."""
        wc = self.wc
        truth = Truth(wc)
        arm = plan.arm
        fingers = wc.arms[arm].finger_geoms
        out = _Run()
        run = wc.servos.run_path(plan.park)
        if not run.ok:
            out.stopped = f"parking the other arm: {run.reason}"
            return out
        if wc.finger_command(arm) < FINGER_OPEN:
            wc.servos.run_joint_trajectory({}, fingers={arm: FINGER_OPEN}, settle_s=0.2, allow_touch=fingers)
        z0 = truth.object_pose()[2, 3]

        def let_go(reason: str) -> None:
            out.lost = reason
            wc.servos.run_joint_trajectory({}, fingers={arm: FINGER_OPEN}, settle_s=0.4, guard=False)

        for seg in plan.segments:
            if out.lost and seg.carry:
                continue  # the object was lost: skip to the release and retreat
            if seg.name == "hold":
                self._hold(arm, hold_s, z0, out)
                if out.lost:
                    let_go(out.lost)
                continue
            run = wc.servos.run_joint_trajectory({arm: seg.q}, peak_speed=seg.speed, settle_s=0.1, guard=not seg.carry,
                                          allow_touch=fingers)
            if not run.ok:
                out.stopped = f"{seg.name}: {run.reason}"
                return out
            if seg.fingers is not None:
                wc.servos.run_joint_trajectory({}, fingers={arm: seg.fingers}, settle_s=0.4, guard=False)
            if seg.name == "lift":
                out.lift_m = float(truth.object_pose()[2, 3] - z0)
                if out.lift_m < 0.5 * LIFT_M:
                    let_go(f"the object slipped while lifting: it rose {100 * out.lift_m:.1f} of "
                           f"{100 * LIFT_M:.0f} cm")
        wc.step(0.5)
        mujoco.mj_forward(wc.model, wc.data)
        return out

    def _hold(self, arm: str, hold_s: float, z0: float, out: "_Run", check_s: float = 0.1) -> None:
        """Hold still for ``hold_s`` seconds; every ``check_s`` the object must still be up (at
        least half the lift) and where it was in the hand (1 cm, 10 degrees): ``out.held_s`` is
        the time it stayed, ``out.lost`` the reason when it did not."""
        wc = self.wc
        truth = Truth(wc)

        def in_hand() -> np.ndarray:
            mujoco.mj_kinematics(wc.model, wc.data)
            return geo.invert(site_pose(wc.data, wc.arms[arm].ee_site)) @ truth.object_pose()

        T0, held = in_hand(), 0.0
        while held < hold_s - 1e-9:
            dt = min(check_s, hold_s - held)
            wc.step(dt)
            rot, pos = geo.pose_error(T0, in_hand())
            out.drift_deg, out.drift_m = max(out.drift_deg, rot), max(out.drift_m, pos)
            rise = float(truth.object_pose()[2, 3] - z0)
            if rise < 0.5 * LIFT_M or pos > HOLD_DRIFT[0] or rot > HOLD_DRIFT[1]:
                out.lost = (f"dropped while holding: after {held + dt:.1f} s the object was {100 * rise:.1f} cm up "
                            f"and had moved {100 * pos:.1f} cm / {rot:.0f} deg in the hand")
                out.held_s = held
                return
            held += dt
        out.held_s = held


@dataclass
class _Run:
    """What an execution of a plan saw (:meth:`FlipPlanner._execute`)."""

    stopped: str = ""  # a guarded segment stopped (the arm holds where it stopped)
    lost: str = ""  # the object slipped or dropped
    lift_m: float = 0.0
    held_s: float = 0.0
    drift_m: float = 0.0  # largest motion of the object in the hand while held
    drift_deg: float = 0.0


@dataclass
class LiftResult:
    """Outcome of :meth:`FlipPlanner.lift` / ``Workcell.lift``, judged on the true state: ``ok``
    when the object rose at least half of ``LIFT_M`` and stayed in the hand for ``hold_s``.
    ``lift_m``: how far it rose; ``held_s``: how long it stayed; ``drift_m`` / ``drift_deg``: its
    largest motion in the hand while held; ``put_back``: the lowering, release and retreat ran
    without the touch guard stopping them."""

    ok: bool
    reason: str
    lift_m: float = 0.0
    held_s: float = 0.0
    arm: str = ""
    seconds_wall: float = 0.0
    seconds_sim: float = 0.0
    drift_m: float = 0.0
    drift_deg: float = 0.0
    put_back: bool = False


def evaluate_flip(truth: Truth, T_intended: np.ndarray, table_z: float, up_before: np.ndarray,
                  tol_up_deg: float = 25.0, tol_pos_m: float = 0.05) -> tuple[bool, str, float, float]:
    """(ok, reason, rotation error deg, position error m) of the true final state: at rest,
    the object's up-axis turned over (opposite to ``up_before``), on the table where intended."""
    T = truth.object_pose()
    rot, pos = geo.pose_error(T_intended, T)
    v = truth.object_velocity()
    if np.linalg.norm(v[:3]) > 0.05 or np.linalg.norm(v[3:]) > 0.5:
        return False, "the object is still moving after the release", rot, pos
    tilt = float(geo.angle_between_deg(T[:3, 2], -np.asarray(up_before, float)))
    if tilt > tol_up_deg:
        return False, f"not turned over: the up-axis is {tilt:.0f} deg from the flipped direction", rot, pos
    if abs(T[2, 3] - T_intended[2, 3]) > 0.015 or T[2, 3] < table_z:
        return False, f"not resting on its top face (centre {T[2, 3] - table_z:.3f} m above the table)", rot, pos
    if pos > tol_pos_m:
        return False, f"dropped or pushed: {pos * 100:.1f} cm from the intended place", rot, pos
    return True, "ok", rot, pos


def workcell_check(workcell, primitive: str = "flip") -> Callable[[Any], Any]:
    """A feasibility test for the grasp search (``feasible=`` of
    :func:`~actnerf_lite.perception.grasping.best_grasp` and ``choose_feasible``): plans (without
    executing) the flip (``primitive="flip"``) or the grasp-lift-hold (``"lift"``) of a ``Grasp`` at
    the workcell's believed object pose and returns the plan (``ok`` / ``reason``; when ok,
    ``T_world_obj_intended`` is the pose it leaves the object in)."""
    planner = FlipPlanner(workcell)
    if primitive not in ("flip", "lift"):
        raise ValueError(f"unknown primitive {primitive!r}: choose 'flip' or 'lift'")
    return planner.plan if primitive == "flip" else planner.plan_lift
