"""Inverse kinematics of the workcell's arms (mink + daqp): wrist-camera poses with the clearance
check, link7 sites (the flip's grasp site), and the seeded posture search.

IK runs on a small model holding one arm and the table (fast: ~9 DoF), then the solution is
checked for clearance in the full workcell model (other arm, table, object at its believed pose).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.robot.arms import HOME, POS_TOL_M, ROT_TOL_DEG
from actnerf_lite.robot.collision import Clearance
from actnerf_lite.robot.scene import ARM_NAMES, Layout, check_arm, compose_spec

#: Extra IK starts (q2, q4, q6) tried after home: folded close, stretched out, wrist bent.
SEED_VARIANTS = ((-0.3, -2.8, 1.0), (0.6, -1.6, 0.8), (0.2, -2.2, 1.5))


def seed_postures(azimuth: float) -> list[np.ndarray]:
    """IK starting postures turned toward ``azimuth`` (rad, in the arm's base frame): home first."""
    home = HOME.copy()
    home[0] = azimuth
    out = [home]
    for q2, q4, q6 in SEED_VARIANTS:
        v = home.copy()
        v[[1, 3, 5]] = q2, q4, q6
        out.append(v)
    return out


@dataclass
class IKResult:
    """Outcome of one IK query. ``q`` is the 7-joint solution (the best found, even when not ok)."""

    ok: bool
    q: np.ndarray
    pos_err_m: float
    rot_err_deg: float
    reason: str = ""
    arm: str = ""
    T_world_cam: np.ndarray | None = None  # forward kinematics of q (the believed camera pose)


def gaze_error_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle between the optical axes (-z) of two camera poses, degrees (roll ignored)."""
    return float(geo.angle_between_deg(-T_a[:3, 2], -T_b[:3, 2]))


def check_camera_pose(T_world_cam: np.ndarray, layout: Layout, what: str = "camera pose") -> np.ndarray:
    """Raise ``ValueError`` for a non-finite or non-rigid pose, or one inside/below the table."""
    T = geo.check_finite_pose(T_world_cam, what)
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be one 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise ValueError(f"{what} has no valid rotation; build it with geometry.look_at or make_pose")
    if not layout.above_table(T[None, :3, 3])[0]:
        raise ValueError(
            f"{what} at {np.round(T[:3, 3], 3).tolist()} is inside or below the table; put the "
            f"camera at least 2 cm above the table top (z > {layout.table_top_z + 0.02:.2f} m)")
    return T


class ArmIK:
    """Differential IK (mink + daqp) of one arm's wrist-camera site (or another site of link7).

    ``roll_free=True`` (camera views): a position task plus a look-at task toward the point the
    target pose looks at, so the roll about the optical axis is left free (more poses reach).
    ``roll_free=False`` (grasping): a full 6-D frame task on the site. Every solve and every
    forward kinematics call starts from the same full configuration (the model's ``qpos0`` with
    the arm's joints set), so results do not depend on what was solved before.
    """

    def __init__(self, model: mujoco.MjModel, arm: str, site: str = "wrist_cam",
                 max_iters: int = 100, dt: float = 0.2, stall_iters: int = 12,
                 roll_cost: float = 0.0):
        self.model = model
        self.arm = arm
        self.site = f"{arm}/{site}"
        self.site_id = model.site(self.site).id
        self.config = mink.Configuration(model)
        self.q_base = model.qpos0.copy()
        self.max_iters = max_iters
        self.stall_iters = stall_iters
        self.dt = dt
        self.pos_task = mink.FrameTask(self.site, "site", position_cost=1.0, orientation_cost=roll_cost)
        self.frame_task = mink.FrameTask(self.site, "site", position_cost=1.0, orientation_cost=1.0)
        self.look_task = mink.LookAtTask(self.site, "site", axis=(0.0, 0.0, -1.0), cost=1.0)
        self.posture = mink.PostureTask(model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(model)]
        jid = [model.joint(f"{arm}/robot:panda0_joint{i}").id for i in range(1, 8)]
        self.qadr = model.jnt_qposadr[jid]
        self.lo = model.jnt_range[jid, 0]
        self.hi = model.jnt_range[jid, 1]

    def _full(self, q7: np.ndarray) -> np.ndarray:
        q = self.q_base.copy()
        q[self.qadr] = q7
        return q

    def fk(self, q7: np.ndarray) -> np.ndarray:
        """Site pose for joint angles ``q7`` (the IK model's forward kinematics)."""
        self.config.update(self._full(q7))
        return self.config.get_transform_frame_to_world(self.site, "site").as_matrix()

    def solve(self, T_target: np.ndarray, q_init: np.ndarray, roll_free: bool = True,
              look_dist: float = 0.4, posture: np.ndarray | None = None,
              pos_tol: float = 0.002, rot_tol_deg: float = 0.5) -> tuple[np.ndarray, float, float]:
        """Run IK from ``q_init`` toward ``T_target``; returns (q7, position error m, rotation
        error deg). The rotation error is the gaze-axis error when ``roll_free``."""
        self.config.update(self._full(np.clip(q_init, self.lo, self.hi)))
        self.posture.set_target(self._full(q_init if posture is None else posture))
        target = mink.SE3.from_matrix(T_target)
        if roll_free:
            self.pos_task.set_target(target)
            self.look_task.set_target(T_target[:3, 3] - look_dist * T_target[:3, 2])
            tasks = [self.pos_task, self.look_task, self.posture]
        else:
            self.frame_task.set_target(target)
            tasks = [self.frame_task, self.posture]
        best, best_it = (np.inf, None), 0
        for it in range(self.max_iters):
            T = self.config.get_transform_frame_to_world(self.site, "site").as_matrix()
            pe, re = self._errors(T, T_target, roll_free)
            score = pe + re * 0.0025  # 1 degree ~ 2.5 mm
            if score < 0.98 * best[0]:
                best_it = it
            if score < best[0]:
                best = (score, (self.config.q[self.qadr].copy(), pe, re))
            if (pe < pos_tol and re < rot_tol_deg) or it - best_it > self.stall_iters:
                break
            vel = mink.solve_ik(self.config, tasks, self.dt, "daqp", damping=1e-3, limits=self.limits)
            self.config.integrate_inplace(vel, self.dt)
        return best[1]

    @staticmethod
    def _errors(T: np.ndarray, T_target: np.ndarray, roll_free: bool) -> tuple[float, float]:
        pe = float(np.linalg.norm(T[:3, 3] - T_target[:3, 3]))
        re = gaze_error_deg(T, T_target) if roll_free else geo.pose_error(T, T_target)[0]
        return pe, re


class WristIK:
    """IK of both arms of a workcell: :meth:`solve` puts a wrist camera at a pose clear of the
    object (``clearance(arm, q, T_obj)`` judges each solution), :meth:`site_ik` gives solvers of
    other link7 sites. One small IK model per arm; results do not depend on earlier solves."""

    def __init__(self, layout: Layout, timestep: float, extents: np.ndarray,
                 clearance: Callable[[str, np.ndarray, np.ndarray], Clearance]):
        self.layout = layout
        self.extents = np.asarray(extents)
        self.clearance = clearance
        self.arm_ik = {a: ArmIK(compose_spec(None, layout, arms=(a,), timestep=timestep).compile(), a)
                       for a in ARM_NAMES}
        self._site_ik: dict[tuple[str, str, int], ArmIK] = {}

    def fk(self, arm: str, q: np.ndarray) -> np.ndarray:
        """Wrist-camera pose of ``arm`` at joints ``q`` (the IK model's forward kinematics)."""
        return self.arm_ik[check_arm(arm)].fk(q)

    def seed_postures(self, arm: str, p_world: np.ndarray) -> list[np.ndarray]:
        """IK starting postures of ``arm`` turned toward a target position (home first)."""
        pb = geo.invert(self.layout.base_pose(arm)) @ np.append(p_world, 1.0)
        return seed_postures(float(np.arctan2(pb[1], pb[0])))

    def site_ik(self, arm: str, site: str = "grasp", max_iters: int = 80) -> ArmIK:
        """An IK solver of ``arm`` for one of its link7 sites (``"grasp"``: between the finger pads;
        ``"wrist_cam"``), on the arm's small IK model (one per arm, site and iteration cap)."""
        key = (check_arm(arm), site, int(max_iters))
        if key not in self._site_ik:
            self._site_ik[key] = ArmIK(self.arm_ik[arm].model, arm, site=site, max_iters=max_iters)
        return self._site_ik[key]

    def solve(self, arm: str, T: np.ndarray, T_obj: np.ndarray, q_now: np.ndarray, roll_free: bool = True,
              seeds: list[np.ndarray] | None = None, give_up_m: float = np.inf) -> IKResult:
        """IK of ``arm``'s wrist camera toward ``T`` with the object at ``T_obj``, from each seed in
        turn (default: the arm's joints now, ``q_now``, then :meth:`seed_postures`) until one is ok;
        after two seeds, stop early when the best residual is still above ``give_up_m`` (clearly
        out of reach). Not ok, with the reason, for a camera inside the object."""
        c = T_obj[:3, 3]
        inside = np.abs(geo.invert(T_obj)[:3] @ np.append(T[:3, 3], 1.0))
        if np.all(inside <= self.extents / 2 + 0.01):
            return IKResult(False, q_now.copy(), np.inf, np.inf,
                            "the camera would be inside the object; move it further out", arm)
        ik = self.arm_ik[arm]
        look = max(0.05, float(np.dot(c - T[:3, 3], -T[:3, 2])))
        if seeds is None:
            seeds = [q_now] + self.seed_postures(arm, T[:3, 3])
        best: IKResult | None = None
        for n_tried, seed in enumerate(seeds):
            if n_tried >= 2 and best is not None and best.pos_err_m > give_up_m:
                break
            q, pe, re = ik.solve(T, seed, roll_free=roll_free, look_dist=look)
            if pe > POS_TOL_M or re > ROT_TOL_DEG:
                res = IKResult(False, q, pe, re, f"out of reach: best IK residual {pe * 1000:.1f} mm / "
                               f"{re:.1f} deg (tolerance {POS_TOL_M * 1000:.0f} mm / {ROT_TOL_DEG:.0f} deg)", arm)
            else:
                cl = self.clearance(arm, q, T_obj)
                res = IKResult(cl.ok, q, pe, re, cl.reason, arm)
            if res.ok:
                res.T_world_cam = ik.fk(q)
                return res
            if best is None or (res.pos_err_m + 0.0025 * res.rot_err_deg
                                < best.pos_err_m + 0.0025 * best.rot_err_deg):
                best = res
        return best

    def prefer_requested_roll(self, res: IKResult, T: np.ndarray, T_obj: np.ndarray, q_now: np.ndarray) -> IKResult:
        """Try to also match the requested roll about the optical axis (upright images): a 6-D
        solve started from the roll-free solution ``res`` with the wrist turned by the roll error.
        Keeps ``res`` when that fails or collides."""
        R_err = res.T_world_cam[:3, :3].T @ T[:3, :3]
        roll = float(np.arctan2(R_err[1, 0], R_err[0, 0]))
        if abs(roll) < np.radians(ROT_TOL_DEG):
            return res
        seeds = []
        for sign in (-1.0, 1.0):
            q = res.q.copy()
            q[6] += sign * roll
            seeds.append(q)
        full = self.solve(res.arm, T, T_obj, q_now, roll_free=False, seeds=seeds)
        return full if full.ok else res
