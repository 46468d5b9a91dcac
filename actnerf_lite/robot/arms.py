"""Arms: the Panda's constants, joint handles, inverse kinematics with mink, clearance checks and
min-jerk trajectories.

IK runs on a small model holding one arm and the table (fast: ~9 DoF), then the solution is
checked for clearance in the full workcell model (other arm, table, object at its believed pose).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.constants import MAX_OPENING_M
from actnerf_lite.robot.scene import in_subtree

#: Home posture (this model's q6 is the real Panda's q6 minus pi/2).
HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 0.0, 0.785])
#: Parked posture of the idle arm: home turned away (q1 = 1.5).
PARK = HOME.copy()
PARK[0] = 1.5
#: A finger command is the opening of one finger (0.04 open, 0 closed).
FINGER_OPEN = MAX_OPENING_M / 2
#: Speed used to time trajectories (rad/s, peak of the min-jerk profile): about half of what the
#: damped, force-limited servos follow (~0.9-1.2 rad/s).
PEAK_SPEED = 0.5
POS_TOL_M = 0.005
ROT_TOL_DEG = 2.0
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


@dataclass
class ArmHandles:
    """Indices of one arm's parts in the full workcell model."""

    name: str
    joints: np.ndarray  # ids of the 7 arm joints
    qpos: np.ndarray  # their qpos addresses
    dof: np.ndarray
    act: np.ndarray  # 7 position servos
    finger_act: np.ndarray  # 2 finger servos
    finger_qpos: np.ndarray
    site: int  # wrist camera site
    cam: int
    ee_site: int  # "end_effector" (between the fingers, 5 cm short of the fingertips)
    geoms: np.ndarray  # every geom of the arm
    finger_geoms: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel, arm: str) -> "ArmHandles":
        p = f"{arm}/"
        jid = np.array([model.joint(f"{p}robot:panda0_joint{i}").id for i in range(1, 8)])
        fj = [model.joint(f"{p}robot:panda0_finger_joint{i}").id for i in (1, 2)]
        root = model.body(f"{p}panda0_link0").id
        bodies = [b for b in range(model.nbody) if in_subtree(model, b, root)]
        fingers = {model.body(f"{p}panda0_leftfinger").id, model.body(f"{p}panda0_rightfinger").id}
        geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies])
        return cls(
            name=arm,
            joints=jid,
            qpos=model.jnt_qposadr[jid].copy(),
            dof=model.jnt_dofadr[jid].copy(),
            act=np.array([model.actuator(f"{p}panda0_joint{i}").id for i in range(1, 8)]),
            finger_act=np.array([model.actuator(f"{p}{s}_gripper_finger_joint").id for s in "rl"]),
            finger_qpos=model.jnt_qposadr[fj].copy(),
            site=model.site(f"{p}wrist_cam").id,
            cam=model.camera(f"{p}wrist_cam").id,
            ee_site=model.site(f"{p}end_effector").id,
            geoms=geoms,
            finger_geoms=np.array([g for g in geoms if model.geom_bodyid[g] in fingers]),
        )


def sweep_radii(model: mujoco.MjModel, arm: ArmHandles) -> np.ndarray:
    """For each of the 7 joints, an upper bound (m) on the distance from its axis to any point of
    the arm's collision geoms beyond it, valid in every configuration.

    A point of the arm then moves at most ``sum_i |dq_i| * R_i`` along a straight joint-space
    segment ``dq``: that bounds the spacing of the configurations a path check must test. The bound
    chains the (constant) distances between consecutive joint anchors, the distance from a geom's
    last joint anchor to its centre, its bounding radius, and the finger travel.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    anchors = data.xanchor[arm.joints]
    chain = np.linalg.norm(np.diff(anchors, axis=0), axis=1)  # |a_{j+1} - a_j|, constant
    body_joint = {int(model.jnt_bodyid[j]): k for k, j in enumerate(arm.joints)}
    fingers = set(arm.finger_geoms.tolist())
    radii = np.zeros(7)
    for g in arm.geoms:
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue  # visual only
        b = int(model.geom_bodyid[g])
        while b > 0 and b not in body_joint:
            b = int(model.body_parentid[b])
        if b <= 0:
            continue  # the base: never moves
        k = body_joint[b]
        reach = np.linalg.norm(data.geom_xpos[g] - anchors[k]) + model.geom_rbound[g]
        reach += FINGER_OPEN if g in fingers else 0.0
        for i in range(k + 1):
            radii[i] = max(radii[i], chain[i:k].sum() + reach)
    return radii


def site_pose(data: mujoco.MjData, site: int) -> np.ndarray:
    """World pose of a site as a 4x4 matrix."""
    return geo.make_pose(data.site_xmat[site].reshape(3, 3), data.site_xpos[site])


def gaze_error_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle between the optical axes (-z) of two camera poses, degrees (roll ignored)."""
    return float(geo.angle_between_deg(-T_a[:3, 2], -T_b[:3, 2]))


# --------------------------------------------------------------------------- IK with mink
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


# --------------------------------------------------------------------------- clearance
class CollisionChecker:
    """Clearance of arm configurations, on a copy of the full model in which every geom carries
    the detection margin ``detect_m``: MuJoCo then reports each pair of geoms closer than that,
    with its signed distance (negative: penetration). The live model is left untouched.

    ``arm_of_geom`` (ngeom,) holds each geom's arm index (-1: not an arm's), ``object_geoms`` the
    object's geoms.
    """

    def __init__(self, model: mujoco.MjModel, arm_of_geom: np.ndarray, object_geoms: np.ndarray,
                 detect_m: float, tol: float = 1e-3):
        self.model = copy.deepcopy(model)
        self.model.geom_margin[:] = detect_m
        self.model.geom_gap[:] = 0.0
        self.data = mujoco.MjData(self.model)
        self.arm_of_geom = np.asarray(arm_of_geom, int)
        self.is_object = np.zeros(model.ngeom, bool)
        self.is_object[object_geoms] = True
        self.detect_m = detect_m
        self.tol = tol

    def slack(self, qpos: np.ndarray, arm: int, allow: np.ndarray | None = None, object_margin: float = 0.0,
              env_margin: float = 0.0) -> tuple[float, str]:
        """(smallest slack m, the pair it belongs to) of arm index ``arm`` at ``qpos``.

        A pair's slack is its distance minus the clearance it needs: ``object_margin`` from the
        object, ``env_margin`` from everything else (table, floor, the other arm), and no
        penetration deeper than ``tol`` between two parts of the arm itself. Negative slack is a
        violation; pairs with both geoms in ``allow`` are ignored; (inf, "") when nothing is near.
        """
        if max(object_margin, env_margin) > self.detect_m + 1e-12:
            raise ValueError(f"margins above the detection margin {self.detect_m} m cannot be checked")
        g, dist = self._contacts(qpos)
        if len(g) == 0:
            return np.inf, ""
        owner = self.arm_of_geom[g]
        mine = owner == arm
        other = np.where(mine[:, 0], g[:, 1], g[:, 0])
        need = np.where(self.is_object[other], object_margin, env_margin)
        need = np.where(mine.all(axis=1), -self.tol, need)
        ignore = ~mine.any(axis=1)
        if allow is not None:
            ignore |= np.isin(g, allow).all(axis=1)
        return self._smallest(g, np.where(ignore, np.inf, dist - need))

    def nearest(self, qpos: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, str]:
        """(distance, pair) of the closest pair between geom masks ``a`` and ``b`` (ngeom,) at
        ``qpos``, among pairs within the detection margin; (inf, "") when none is."""
        g, dist = self._contacts(qpos)
        hit = (a[g[:, 0]] & b[g[:, 1]]) | (a[g[:, 1]] & b[g[:, 0]])
        return self._smallest(g, np.where(hit, dist, np.inf))

    def _contacts(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geom pairs (n, 2) within the detection margin at ``qpos`` and their distances (n,)."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        if d.ncon == 0:
            return np.zeros((0, 2), int), np.zeros(0)
        return d.contact.geom.copy(), d.contact.dist.copy()

    def _smallest(self, g: np.ndarray, values: np.ndarray) -> tuple[float, str]:
        """(smallest value, its pair's names), or (inf, "") when there is none (or all are inf)."""
        if len(values) == 0 or not np.isfinite(values.min()):
            return np.inf, ""
        i = int(np.argmin(values))
        return float(values[i]), f"{geom_name(self.model, int(g[i, 0]))} / {geom_name(self.model, int(g[i, 1]))}"


def geom_name(model: mujoco.MjModel, g: int) -> str:
    """A geom's name, or its body's when the geom has none (the Panda's meshes)."""
    return model.geom(g).name or model.body(model.geom_bodyid[g]).name


# --------------------------------------------------------------------------- paths and trajectories
@dataclass
class Clearance:
    """Outcome of a clearance check of a configuration or a joint path: ``slack_m`` is the
    smallest distance beyond the required margins (negative: too close)."""

    ok: bool
    reason: str
    slack_m: float = float("inf")


@dataclass
class JointPath:
    """A checked joint path of one arm: ``waypoints`` (K, 7) after its start (K = 0: it stays)."""

    ok: bool
    reason: str
    arm: str
    waypoints: np.ndarray


@dataclass
class Execution:
    """Outcome of running a joint trajectory in physics (not ok: the guard stopped it)."""

    ok: bool
    reason: str
    seconds_sim: float = 0.0


def min_jerk(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Min-jerk interpolation between ``q0`` and ``q1`` at phases ``s`` in [0, 1], shape (len(s), n)."""
    s = np.clip(np.asarray(s, float), 0.0, 1.0)[:, None]
    return q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def min_jerk_path(waypoints: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, float]:
    """Follow a polyline of joint waypoints (K, n) with a min-jerk profile of the arc length
    (max-abs joint distance) at phases ``s``; returns (configurations (len(s), n), length)."""
    w = np.asarray(waypoints, float)
    seg = np.max(np.abs(np.diff(w, axis=0)), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    if length < 1e-12:
        return np.repeat(w[-1:], len(s), axis=0), 0.0
    u = min_jerk(np.zeros(1), np.ones(1), s)[:, 0] * length
    out = np.stack([np.interp(u, cum, w[:, j]) for j in range(w.shape[1])], axis=1)
    return out, length


def min_jerk_duration(q0: np.ndarray, q1: np.ndarray, peak_speed: float = PEAK_SPEED,
                      minimum: float = 0.3) -> float:
    """Duration so that the min-jerk profile's peak joint speed (1.875 x mean) is ``peak_speed``."""
    return max(minimum, 1.875 * float(np.max(np.abs(np.asarray(q1) - q0))) / peak_speed)
