"""Flip(grasp): grasp the object from the side, lift it, turn it over, put it back.

The grasp is the lateral, horizontal-hand grasp that works for these bases (see
``shared/reference/simulation.md``): the hand comes down beside the object with its approach
axis horizontal, slides in so the finger pads straddle the object, closes, lifts 14 cm, rolls
180 degrees about its own approach axis (a horizontal axis through the grasp point), lowers the
object onto its former top face, opens and backs out. The plan is a chain of 6-D grasp-site
targets solved by sequential mink IK from the previous solution; arms, approach sides, wrist
rolls, several IK solutions of the grasp pose (most wrist-roll room first) and both roll
directions are tried in turn, and the first plan that is collision-free along its whole joint
path (checked with the object where it would be) is executed.

Planning uses only what the robot knows (the believed object pose and the grasp). The outcome
(``FlipResult.success`` and the errors against the intended pose) is measured on the true state:
a real robot would observe it; the learner must use only ``success`` and
``T_world_obj_intended``, and let pose recovery estimate the new pose.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.sim.arms import PARK, PEAK_SPEED, POS_TOL_M, ROT_TOL_DEG, ArmIK
from actnerf_lite.sim.truth import Truth

#: The Panda's fingers open 4 cm each.
MAX_OPENING_M = 0.08
#: Widths up to this leave the open fingers clear of a curved side while they slide on.
FREE_WIDTH_M = 0.065
LIFT_M = 0.14
#: How deep the pad centre sits inside the object's near face in the default grasp.
PAD_DEPTH_M = 0.025
#: Fingertips reach this far past the grasp site; the approach starts this much further out.
FINGERTIP_M = 0.035
APPROACH_CLEARANCE_M = 0.03
#: Lowest pad centre above the table: the hand is about +-3.2 cm thick, and lower forward
#: grasps put link5/link6 on the table.
MIN_GRASP_HEIGHT_M = 0.05
PLACE_CLEARANCE_M = 0.004
APPROACH_HEIGHT_M = 0.20
ROLL_STEPS = 12
CARRY_SPEED = 0.35  # rad/s peak while holding the object


@dataclass
class Grasp:
    """A lateral grasp in the object frame: the point between the finger pads, the horizontal
    direction the fingers close along, and the object's width there (must be < 8 cm)."""

    center_obj: np.ndarray
    closing_axis_obj: np.ndarray
    width_m: float
    score: float = 0.0

    def __post_init__(self) -> None:
        self.center_obj = np.asarray(self.center_obj, float).reshape(3)
        axis = np.asarray(self.closing_axis_obj, float).reshape(3)
        if not (np.all(np.isfinite(self.center_obj)) and np.all(np.isfinite(axis)) and np.isfinite(self.width_m)):
            raise ValueError("grasp contains NaN or inf")
        if np.linalg.norm(axis[:2]) < 1e-6 or abs(axis[2]) > np.sin(np.radians(20)) * np.linalg.norm(axis):
            raise ValueError("closing_axis_obj must be (nearly) horizontal in the object frame, "
                             f"got {axis.tolist()}; lateral grasps close along the object's x-y plane")
        self.closing_axis_obj = axis / np.linalg.norm(axis)


def default_grasp(obj, T_world_obj: np.ndarray | None = None) -> Grasp:
    """Lateral grasp across the object's narrower horizontal side, at mid-height (raised on short
    objects so that the hand clears the table), the pads near the face at the end of the longer
    side where the mesh's centroid lies (the mug's body, not its handle): as deep as possible
    (up to 2.5 cm) where the object is at most ``FREE_WIDTH_M`` wide (curved sides: the open
    fingers then slide on without pushing it), else 2.5 cm deep. With ``T_world_obj`` showing
    the object upside down, "raised" is toward the object's -z."""
    ext = np.asarray(obj.extents, float)
    close_i, along_i = (0, 1) if ext[0] <= ext[1] else (1, 0)
    up = -1.0 if T_world_obj is not None and np.asarray(T_world_obj)[2, 2] < 0 else 1.0
    z = up * max(0.0, MIN_GRASP_HEIGHT_M - ext[2] / 2)
    sign = -1.0 if float(np.asarray(obj.mesh.centroid)[along_i]) < -0.002 else 1.0
    half = ext[along_i] / 2
    options = [(sign * max(0.0, half - d), _width_at(obj.mesh, along_i, close_i, sign * max(0.0, half - d), z))
               for d in np.arange(PAD_DEPTH_M, 0.0099, -0.0025)]
    best = next((o for o in options if o[1] <= FREE_WIDTH_M), options[0])
    center = np.zeros(3)
    center[along_i], center[2] = best[0], z
    axis = np.zeros(3)
    axis[close_i] = 1.0
    return Grasp(center, axis, best[1])


def _width_at(mesh, along_i: int, close_i: int, coord: float, z: float) -> float:
    """Width of a mesh along axis ``close_i`` on the line (axis ``along_i`` = coord, height z):
    from the cross-section of the mesh by the plane ``along_i = coord``."""
    normal = np.zeros(3)
    normal[along_i] = 1.0
    section = mesh.section(plane_origin=normal * coord, plane_normal=normal)
    hits = []
    for curve in ([] if section is None else section.discrete):
        p, q = curve[:-1], curve[1:]
        cross = (p[:, 2] - z) * (q[:, 2] - z) <= 0
        dz = np.where(np.abs(q[:, 2] - p[:, 2]) < 1e-12, 1e-12, q[:, 2] - p[:, 2])
        t = np.clip((z - p[:, 2]) / dz, 0.0, 1.0)
        hits.extend((p[:, close_i] + t * (q[:, close_i] - p[:, close_i]))[cross])
    return float(np.ptp(hits)) if len(hits) >= 2 else float(mesh.extents[close_i])


@dataclass
class FlipResult:
    """Outcome of a flip. ``rot_err_deg``/``pos_err_m``: final true pose against the intended one
    (evaluation only). ``T_world_obj_intended``: the planned post-flip pose (the nominal start of
    pose recovery)."""

    success: bool
    reason: str
    seconds_wall: float
    seconds_sim: float
    rot_err_deg: float = float("nan")
    pos_err_m: float = float("nan")
    arm: str = ""
    T_world_obj_intended: np.ndarray | None = None


@dataclass
class Segment:
    """One stretch of a flip: joint waypoints (K, 7) followed at ``speed``, then the fingers set
    to ``fingers`` (None: unchanged). ``carry``: the object moves with the hand."""

    name: str
    q: np.ndarray
    speed: float = PEAK_SPEED
    fingers: float | None = None
    carry: bool = False


@dataclass
class FlipPlan:
    arm: str
    approach: np.ndarray
    segments: list[Segment]
    T_world_obj_intended: np.ndarray
    residual: float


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
    """Plans and executes flips on a workcell (see the module docstring)."""

    def __init__(self, wc) -> None:
        self.wc = wc
        self.ik = {a: ArmIK(wc._ik[a].model, a, site="grasp", max_iters=80) for a in wc.arms}

    # ---------------------------------------------------------------- planning
    def plan(self, grasp: Grasp) -> FlipPlan | str:
        """A collision-free plan for ``grasp`` at the believed object pose, or the reason why not.
        Tries each arm, approach side and wrist roll (closing sign), several IK solutions of the
        grasp pose and both roll directions; returns the first plan that passes."""
        wc = self.wc
        if grasp.width_m > MAX_OPENING_M - 0.001:
            return f"grasp width {grasp.width_m * 100:.1f} cm does not fit the 8 cm gripper opening"
        T_wo = wc.believed_object_pose
        g = (T_wo @ np.append(grasp.center_obj, 1.0))[:3]
        if g[2] < wc.layout.table_top_z + MIN_GRASP_HEIGHT_M - 0.005:
            return (f"grasp point {100 * (g[2] - wc.layout.table_top_z):.1f} cm above the table: the hand "
                    f"needs {100 * MIN_GRASP_HEIGHT_M:.0f} cm; grasp higher on the object")
        c = T_wo[:3, :3] @ grasp.closing_axis_obj
        c[2] = 0.0
        c /= np.linalg.norm(c)
        side = np.cross([0.0, 0.0, 1.0], c)
        offset = float(np.dot(g - T_wo[:3, 3], side))
        approaches = [-side] if offset > 0.01 else [side] if offset < -0.01 else [side, -side]
        reasons = []
        for arm, a, cs in itertools.product(wc.arms, approaches, (1.0, -1.0)):
            for q_grasp in self._grasp_solutions(arm, geo.make_pose(_hand_rotation(cs * c, a), g)):
                for rs in (1.0, -1.0):
                    p = self._plan_one(arm, g, cs * c, a, rs, T_wo, q_grasp)
                    if isinstance(p, FlipPlan):
                        return p
                    reasons.append(p)
        if not reasons:
            reasons = ["the grasp pose is out of reach of both arms"]
        return "no collision-free flip plan: " + "; ".join(sorted(set(reasons))[:3])

    def _grasp_solutions(self, arm: str, T: np.ndarray, keep: int = 3) -> list[np.ndarray]:
        """Distinct collision-free IK solutions of the grasp pose (open hand), wrist roll (q7)
        near either end of its range first, so that the 180-degree roll has room."""
        wc = self.wc
        allow = np.concatenate([wc.arms[arm].finger_geoms, wc.object_geoms])
        sols: list[np.ndarray] = []
        for seed in wc._seeds_for(arm, T[:3, 3]):
            for q7 in (2.4, -2.4):
                q0 = seed.copy()
                q0[6] = q7
                q, pe, re = self.ik[arm].solve(T, q0, roll_free=False, posture=q0)
                if pe > POS_TOL_M or re > ROT_TOL_DEG or wc._collisions(arm, q, allow):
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
                  roll_sign: float, T_wo: np.ndarray, q_grasp: np.ndarray) -> FlipPlan | str:
        """Chain IK from the grasp solution forward (lift, roll, place, retreat) and backward
        (the approach), then check collisions along the whole joint path."""
        wc = self.wc
        R = _hand_rotation(closing, approach)
        z = np.array([0.0, 0.0, 1.0])
        s = float(np.dot(g - T_wo[:3, 3], approach))
        back = s + _half_extent_along(wc.obj, T_wo[:3, :3], approach) + FINGERTIP_M + APPROACH_CLEARANCE_M
        T_go = geo.invert(geo.make_pose(R, g)) @ T_wo  # the object in the hand frame while held
        lift = g + z * LIFT_M
        R_roll = [Rotation.from_rotvec(approach * roll_sign * np.pi * k / ROLL_STEPS).as_matrix() @ R
                  for k in range(1, ROLL_STEPS + 1)]
        R_end = R_roll[-1]
        T_after = geo.make_pose(R_end, lift) @ T_go
        corners = np.array(list(itertools.product(*[(-e / 2, e / 2) for e in wc.obj.extents])))
        z_min = (corners @ T_after[:3, :3].T + T_after[:3, 3])[:, 2].min()
        # release no lower than the hand can go: small objects are let go a little above the table
        drop = min(z_min - wc.layout.table_top_z - PLACE_CLEARANCE_M,
                   lift[2] - wc.layout.table_top_z - MIN_GRASP_HEIGHT_M)
        place = lift - z * drop
        T_int = T_after.copy()
        T_int[2, 3] -= z_min - wc.layout.table_top_z
        pre, out = g - approach * back, place - approach * back
        up = z * APPROACH_HEIGHT_M
        # backward from the grasp: the approach, reversed
        to_pre = _line(R, g, pre)
        back_chain = self._chain(arm, q_grasp, to_pre + _line(R, pre, pre + up), "approach",
                                 needed=len(to_pre) + 4)  # at least 8 cm above the start
        carry = (_line(R, g, lift) + [geo.make_pose(Rk, lift) for Rk in R_roll]
                 + _line(R_end, lift, place) + _line(R_end, place, out))
        fwd_chain = self._chain(arm, q_grasp, carry + _line(R_end, out, out + up), "lift-roll-place-retreat",
                                needed=len(carry) + 4)
        for chain in (back_chain, fwd_chain):
            if isinstance(chain, str):
                return chain
        (qb, wb), (qf, wf) = back_chain, fwd_chain
        n_lift, n_roll = len(_line(R, g, lift)), ROLL_STEPS
        n_place = len(_line(R_end, lift, place))
        i_roll, i_place = n_lift, n_lift + n_roll
        i_out = i_place + n_place
        approach_q = qb[::-1]
        via_in = wc.via_postures(arm, wc._commanded[arm], approach_q[0], T_wo)
        via_out = wc.via_postures(arm, qf[-1], PARK, T_int)
        if via_in is None or via_out is None:
            return f"{arm}: no collision-free joint path {'to the approach' if via_in is None else 'back to park'}"
        segments = [
            Segment("approach", np.vstack(via_in + [approach_q, q_grasp[None]])),
            Segment("close", q_grasp[None], CARRY_SPEED, fingers=0.0),
            Segment("lift", qf[:i_roll], CARRY_SPEED, carry=True),
            Segment("roll", qf[i_roll:i_place], CARRY_SPEED, carry=True),
            Segment("place", qf[i_place:i_out], CARRY_SPEED, fingers=MAX_OPENING_M / 2, carry=True),
            Segment("retreat", np.vstack([qf[i_out:]] + via_out + [PARK[None]])),
        ]
        reason = self._check_collisions(arm, segments, T_go, T_wo, T_int)
        if reason:
            return f"{arm}: {reason}"
        return FlipPlan(arm, approach, segments, T_int, max(wb, wf))

    def _check_collisions(self, arm: str, segments: list[Segment], T_go: np.ndarray,
                          T_wo: np.ndarray, T_int: np.ndarray) -> str:
        """Check every waypoint and 4 points between consecutive ones, with the object where it
        would be: at rest before, held in the hand while carried, at the intended pose after."""
        wc = self.wc
        grip = np.concatenate([wc.arms[arm].finger_geoms, wc.object_geoms])
        prev = wc._commanded[arm]
        before = True
        for seg in segments:
            for k, q1 in enumerate(seg.q):
                for u in (0.25, 0.5, 0.75, 1.0):
                    q = prev + (q1 - prev) * u
                    if seg.carry:
                        T_obj = self.ik[arm].fk(q) @ T_go
                        hits = wc._collisions(arm, q, grip, T_obj=T_obj)
                    else:
                        near = (seg.name == "approach" and k >= len(seg.q) - 4) or (seg.name == "retreat" and k < 3)
                        hits = wc._collisions(arm, q, grip if near else None, T_obj=T_wo if before else T_int)
                    if hits:
                        return f"collision in '{seg.name}': {hits[0]}"
                prev = q1
            if seg.carry:
                before = False
        return ""

    # ---------------------------------------------------------------- execution
    def flip(self, grasp: Grasp | None = None) -> FlipResult:
        """Plan and execute one flip; evaluate it on the true state."""
        wc = self.wc
        t0, sim0 = time.perf_counter(), wc.data.time
        plan = self.plan(grasp if grasp is not None else default_grasp(wc.obj, wc.believed_object_pose))
        if isinstance(plan, str):
            return FlipResult(False, plan, time.perf_counter() - t0, 0.0)
        truth = Truth(wc)
        arm = plan.arm
        for other in wc.arms:
            if other != arm and not np.allclose(wc._commanded[other], PARK):
                wc.run_joint_trajectory({other: PARK})
        if wc._fingers[arm] < MAX_OPENING_M / 2:
            wc.run_joint_trajectory({}, fingers={arm: MAX_OPENING_M / 2}, settle_s=0.2)
        z0, up0 = truth.object_pose()[2, 3], truth.object_up_axis()
        reason = ""
        for seg in plan.segments:
            if reason and seg.carry:
                continue  # the object was lost: skip to the release and retreat
            wc.run_joint_trajectory({arm: seg.q}, peak_speed=seg.speed, settle_s=0.1)
            if seg.fingers is not None:
                wc.run_joint_trajectory({}, fingers={arm: seg.fingers}, settle_s=0.4)
            if seg.name == "lift" and truth.object_pose()[2, 3] - z0 < 0.5 * LIFT_M:
                reason = (f"the object slipped out of the grasp while lifting (rose "
                          f"{100 * (truth.object_pose()[2, 3] - z0):.1f} cm)")
                wc.run_joint_trajectory({}, fingers={arm: MAX_OPENING_M / 2}, settle_s=0.4)
        wc.step(0.5)
        mujoco.mj_forward(wc.model, wc.data)
        success, why, rot, pos = evaluate_flip(truth, plan.T_world_obj_intended, wc.layout.table_top_z, up0)
        return FlipResult(success and not reason, reason or why, time.perf_counter() - t0,
                          wc.data.time - sim0, rot, pos, arm, plan.T_world_obj_intended)


def evaluate_flip(truth: Truth, T_intended: np.ndarray, table_z: float, up_before: np.ndarray,
                  tol_up_deg: float = 25.0, tol_pos_m: float = 0.05) -> tuple[bool, str, float, float]:
    """(success, reason, rotation error deg, position error m) of the true final state: at rest,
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


def flip_trials(object_name: str, trials: int = 10, seed: int = 0, max_yaw_deg: float = 15.0,
                max_offset_m: float = 0.01, workcell=None) -> dict:
    """Flip the object from ``trials`` random placements (yaw within +-``max_yaw_deg``, position
    offsets within +-``max_offset_m`` per axis): success rate, per-trial errors and timings."""
    from actnerf_lite.sim.workcell import Workcell

    wc = workcell if workcell is not None else Workcell(object_name, seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(trials):
        yaw = float(rng.uniform(-max_yaw_deg, max_yaw_deg))
        off = rng.uniform(-max_offset_m, max_offset_m, size=2)
        wc.reset(yaw_deg=yaw, offset_xy=tuple(off))
        r = wc.flip()
        rows.append({"trial": i, "yaw_deg": round(yaw, 2), "offset_mm": np.round(off * 1000, 1).tolist(),
                     "success": bool(r.success), "reason": r.reason, "arm": r.arm,
                     "rot_err_deg": float(r.rot_err_deg), "pos_err_m": float(r.pos_err_m),
                     "seconds_wall": float(r.seconds_wall), "seconds_sim": float(r.seconds_sim)})
    ok = [r for r in rows if r["success"]]
    return {
        "object": wc.object_name, "trials": trials, "seed": seed,
        "success_rate": len(ok) / max(1, trials),
        "seconds_wall_per_flip": float(np.mean([r["seconds_wall"] for r in rows])) if rows else float("nan"),
        "seconds_sim_per_flip": float(np.mean([r["seconds_sim"] for r in rows])) if rows else float("nan"),
        "rot_err_deg_median": float(np.median([r["rot_err_deg"] for r in ok])) if ok else float("nan"),
        "pos_err_m_median": float(np.median([r["pos_err_m"] for r in ok])) if ok else float("nan"),
        "per_trial": rows,
    }
