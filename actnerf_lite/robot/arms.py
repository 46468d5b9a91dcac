"""Arms: the Panda's constants, joint handles, sweep radii and min-jerk trajectories.

IK lives in :mod:`actnerf_lite.robot.ik`, clearance checks in :mod:`actnerf_lite.robot.collision`.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.constants import MAX_OPENING_M
from actnerf_lite.robot.scene import ARM_NAMES, check_arm, in_subtree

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


def other_arm(arm: str) -> str:
    """The arm that is not ``arm``."""
    return ARM_NAMES[1] if check_arm(arm) == ARM_NAMES[0] else ARM_NAMES[0]


def arm_list(arm: str | None) -> list[str]:
    """The arms a query names: both for None or ``"either"``, else the one given."""
    if arm is None or arm == "either":
        return list(ARM_NAMES)
    return [check_arm(arm)]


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


# --------------------------------------------------------------------------- paths and trajectories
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
