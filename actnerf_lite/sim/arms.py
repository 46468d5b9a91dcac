"""Arms: joint handles, inverse kinematics with mink, collision checks, min-jerk trajectories,
and the reachability map over the view shell.

IK runs on a small model holding one arm and the table (fast: ~9 DoF), then the solution is
checked for collisions in the full workcell model (other arm, table, object at its believed pose).
"""
from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from actnerf_lite import geometry as geo

#: Home posture (this model's q6 is the real Panda's q6 minus pi/2).
HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 0.0, 0.785])
#: Parked posture of the idle arm: home turned away (q1 = 1.5).
PARK = HOME.copy()
PARK[0] = 1.5
FINGER_OPEN = 0.04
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
    qpos: np.ndarray  # 7 arm joints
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
        jid = [model.joint(f"{p}robot:panda0_joint{i}").id for i in range(1, 8)]
        fj = [model.joint(f"{p}robot:panda0_finger_joint{i}").id for i in (1, 2)]
        root = model.body(f"{p}panda0_link0").id
        bodies = [b for b in range(model.nbody) if in_subtree(model, b, root)]
        fingers = {model.body(f"{p}panda0_leftfinger").id, model.body(f"{p}panda0_rightfinger").id}
        geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies])
        return cls(
            name=arm,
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


def in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or one of its descendants."""
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


def site_pose(data: mujoco.MjData, site: int) -> np.ndarray:
    """World pose of a site as a 4x4 matrix."""
    return geo.make_pose(data.site_xmat[site].reshape(3, 3), data.site_xpos[site])


def gaze_error_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle between the optical axes (-z) of two camera poses, degrees (roll ignored)."""
    return float(geo.angle_between_deg(-T_a[:3, 2], -T_b[:3, 2]))


# --------------------------------------------------------------------------- IK with mink
class ArmIK:
    """Differential IK (mink + daqp) of one arm's wrist-camera site.

    ``roll_free=True`` (camera views): a position task plus a look-at task toward the point the
    target pose looks at, so the roll about the optical axis is left free (more poses reach).
    ``roll_free=False`` (grasping): a full 6-D frame task on the site.
    """

    def __init__(self, model: mujoco.MjModel, arm: str, site: str = "wrist_cam",
                 max_iters: int = 100, dt: float = 0.2, stall_iters: int = 12,
                 roll_cost: float = 0.0):
        self.model = model
        self.arm = arm
        self.site = f"{arm}/{site}"
        self.site_id = model.site(self.site).id
        self.config = mink.Configuration(model)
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

    def fk(self, q7: np.ndarray) -> np.ndarray:
        """Camera-site pose for joint angles ``q7`` (the IK model's forward kinematics)."""
        q = self.config.q.copy()
        q[self.qadr] = q7
        self.config.update(q)
        return self.config.get_transform_frame_to_world(self.site, "site").as_matrix()

    def solve(self, T_target: np.ndarray, q_init: np.ndarray, roll_free: bool = True,
              look_dist: float = 0.4, posture: np.ndarray | None = None,
              pos_tol: float = 0.002, rot_tol_deg: float = 0.5) -> tuple[np.ndarray, float, float]:
        """Run IK from ``q_init`` toward ``T_target``; returns (q7, position error m, rotation
        error deg). The rotation error is the gaze-axis error when ``roll_free``."""
        q = self.config.q.copy()
        q[self.qadr] = np.clip(q_init, self.lo, self.hi)
        self.config.update(q)
        qp = self.config.q.copy()
        qp[self.qadr] = q_init if posture is None else posture
        self.posture.set_target(qp)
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


# --------------------------------------------------------------------------- collisions
class CollisionChecker:
    """Penetration test of arm configurations in the full model, on a scratch MjData."""

    def __init__(self, model: mujoco.MjModel, tol: float = 1e-3):
        self.model = model
        self.data = mujoco.MjData(model)
        self.tol = tol

    def contacts(self, qpos: np.ndarray, geoms: np.ndarray, allow: np.ndarray | None = None) -> list[str]:
        """Names of penetrating pairs that involve ``geoms`` (pairs inside ``allow`` ignored)."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        mine = set(geoms.tolist())
        ok = set() if allow is None else set(allow.tolist())
        hits = []
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if c.dist > -self.tol or not (g1 in mine or g2 in mine):
                continue
            if g1 in ok and g2 in ok:
                continue
            hits.append(f"{self._name(g1)} / {self._name(g2)}")
        return hits

    def _name(self, g: int) -> str:
        name = self.model.geom(g).name
        return name or self.model.body(self.model.geom_bodyid[g]).name


# --------------------------------------------------------------------------- trajectories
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


# --------------------------------------------------------------------------- reachability map
@dataclass
class ReachGrid:
    """The view-shell grid of a reachability map: camera positions at (radius, elevation,
    azimuth) around ``center``, each looking at ``center``."""

    center: np.ndarray
    radii: np.ndarray
    elevations_deg: np.ndarray
    azimuths_deg: np.ndarray  # [0, 360), uniform step, wraps around

    def poses(self) -> np.ndarray:
        """All grid poses, shape (R, E, A, 4, 4)."""
        r, e, a = np.meshgrid(self.radii, np.radians(self.elevations_deg), np.radians(self.azimuths_deg),
                              indexing="ij")
        eye = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1) * r[..., None]
        eye = eye.reshape(-1, 3) + self.center
        return geo.look_at(eye, self.center).reshape(r.shape + (4, 4))

    def coords(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fractional grid coordinates (radius, elevation, azimuth index) of positions (N, 3)."""
        d = positions - self.center
        r = np.linalg.norm(d, axis=1)
        el = geo.elevation_deg(positions, self.center)
        az = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0
        fr = np.interp(r, self.radii, np.arange(len(self.radii)), left=-1, right=-1)
        fe = np.interp(el, self.elevations_deg, np.arange(len(self.elevations_deg)), left=-1, right=-1)
        fa = az / (self.azimuths_deg[1] - self.azimuths_deg[0])
        return fr, fe, fa


def interpolate_map(grid: ReachGrid, table: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of a 0/1 map (R, E, A) at positions; NaN outside the grid."""
    fr, fe, fa = grid.coords(positions)
    out = np.full(len(positions), np.nan)
    inside = (fr >= 0) & (fe >= 0)
    if not inside.any():
        return out
    fr, fe, fa = fr[inside], fe[inside], fa[inside]
    nr, ne, na = table.shape
    r0 = np.minimum(np.floor(fr).astype(int), nr - 2)
    e0 = np.minimum(np.floor(fe).astype(int), ne - 2)
    a0 = np.floor(fa).astype(int) % na
    wr, we, wa = fr - r0, fe - e0, fa - np.floor(fa)
    val = np.zeros(len(fr))
    for dr in (0, 1):
        for de in (0, 1):
            for da in (0, 1):
                w = (wr if dr else 1 - wr) * (we if de else 1 - we) * (wa if da else 1 - wa)
                val += w * table[r0 + dr, e0 + de, (a0 + da) % na]
    out[inside] = val
    return out
