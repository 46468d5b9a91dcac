"""The dual-Franka workcell: scene composition (MjSpec + attach) and the :class:`Workcell` API.

Layout (see ``Layout``): a table with its top at z = 0.40 m, two Panda arms standing on it at
x = -0.45 m ("left", yaw 0) and x = +0.45 m ("right", yaw pi), facing each other, and the object
resting on a free joint at the table centre. Each wrist carries a camera and a site with the same
frame (MuJoCo camera convention: looks along -z, +y up) on ``panda0_link7``, beside the hand so
that the fingers stay out of view.

The robot's actions are :meth:`Workcell.move`, :meth:`Workcell.capture` and
:meth:`Workcell.flip`. The learner only ever sees believed poses (commanded joint angles through
forward kinematics, and :attr:`Workcell.believed_object_pose`); the true object pose lives behind
:class:`actnerf_lite.sim.truth.Truth`.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import time
from dataclasses import asdict, dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.config import fast_or
from actnerf_lite.sim.arms import (
    FINGER_OPEN,
    HOME,
    PARK,
    PEAK_SPEED,
    POS_TOL_M,
    ROT_TOL_DEG,
    ArmHandles,
    ArmIK,
    CollisionChecker,
    IKResult,
    ReachGrid,
    in_subtree,
    interpolate_map,
    min_jerk_duration,
    min_jerk_path,
    seed_postures,
    site_pose,
)
from actnerf_lite.sim.render import SceneRenderer, add_render_camera

ARM_NAMES: tuple[str, str] = ("left", "right")
CAMERA_FOVY_DEG = 45.0
#: Height on link7 of the point between the finger pads (``end_effector`` is at 0.21, the pads span
#: about 0.20-0.25).
GRASP_SITE_Z = 0.226
#: Actuation noise on the achieved camera pose at capture time (paper: 7 mm, 3 degrees).
SIGMA_POS_M = 0.007
SIGMA_ROT_DEG = 3.0
#: Bump when anything that changes reachability results changes (IK, collision rules).
REACH_MAP_VERSION = 3
#: While building the map, a pose whose first two IK starts end this far off is out of reach.
MAP_GIVE_UP_M = 0.04


@dataclass(frozen=True)
class Layout:
    """Where things stand. ``key()`` names the layout in cache files (reachability maps)."""

    table_top_z: float = 0.40
    table_half_size: tuple[float, float] = (0.75, 0.50)
    base_x: float = 0.45
    #: camera on link7: distance beside the hand's axis and along it (metres)
    cam_offset_side: float = 0.12
    cam_offset_along: float = 0.13

    def base_pose(self, arm: str) -> np.ndarray:
        """World pose of an arm's base (link0)."""
        check_arm(arm)
        x, yaw = (-self.base_x, 0.0) if arm == "left" else (self.base_x, np.pi)
        R = Rotation.from_euler("z", yaw).as_matrix()
        return geo.make_pose(R, (x, 0.0, self.table_top_z))

    def key(self) -> str:
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:12]


def check_arm(arm: str) -> str:
    """Validate an arm name ('left' or 'right')."""
    if arm not in ARM_NAMES:
        raise ValueError(f"unknown arm {arm!r}: use 'left' (base at -x) or 'right' (base at +x)")
    return arm


# --------------------------------------------------------------------------- scene composition
def franka_asset_dir() -> str:
    """The Franka Panda MJCF folder shipped by gymnasium-robotics (found without importing it)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("gymnasium-robotics is not installed: pip install gymnasium-robotics")
    return os.path.join(os.path.dirname(spec.origin), "envs", "assets", "kitchen_franka", "franka_assets")


def arm_spec(layout: Layout = Layout()) -> mujoco.MjSpec:
    """One Panda as an MjSpec, with a wrist camera + site, gravity compensation, and the
    link5-link7 contact excluded (their convex hulls touch in reach-over poses)."""
    d = franka_asset_dir()
    xml = (f'<mujoco><include file="{d}/assets.xml"/><worldbody><include file="{d}/chain.xml"/>'
           f'</worldbody><include file="{d}/actuator.xml"/></mujoco>')
    spec = mujoco.MjSpec.from_string(xml)
    for mesh in spec.meshes:  # the include's meshdir is lost after parsing
        rel = os.path.join(*mesh.file.replace("\\", "/").split("/")[-2:])
        mesh.file = os.path.join(d, "meshes", rel)
    for body in spec.bodies:
        if body.name.startswith("panda0_"):
            body.gravcomp = 1.0
    spec.add_exclude(bodyname1="panda0_link5", bodyname2="panda0_link7")
    link7 = spec.body("panda0_link7")
    pos, quat = wrist_camera_mount(layout)
    link7.add_camera(name="wrist_cam", pos=pos, quat=quat, fovy=CAMERA_FOVY_DEG)
    link7.add_site(name="wrist_cam", pos=pos, quat=quat, size=[0.005, 0.005, 0.005],
                   rgba=[1, 0, 0, 0], group=5)
    # between the finger pads, frame like "end_effector": z = approach, y = closing direction
    link7.add_site(name="grasp", pos=[0.0, 0.0, GRASP_SITE_Z], euler=[0.0, 0.0, -np.pi / 4],
                   size=[0.005, 0.005, 0.005], rgba=[0, 1, 0, 0], group=5)
    # the camera's housing, just behind the lens: visual and collision (keeps lenses out of things)
    link7.add_geom(name="wrist_cam_housing", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.012, 0.012],
                   pos=pos - np.array([0.0, 0.0, 0.014]), quat=quat, rgba=[0.15, 0.15, 0.15, 1], mass=0.05)
    return spec


def wrist_camera_mount(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and quaternion (wxyz) in the link7 frame.

    The hand's approach axis is link7 +z; the fingers close along (1, 1, 0)/sqrt2. The camera sits
    beside the hand along the closing direction, out past the hand's width, and looks along +z
    (its -z axis), image up pointing away from the hand: the fingers stay out of the field of
    view, and in a horizontal side grasp the camera stays level with the fingers (not below them,
    where it would hit the table).
    """
    side = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    z_cam = np.array([0.0, 0.0, -1.0])
    R = np.stack([np.cross(side, z_cam), side, z_cam], axis=1)
    pos = side * layout.cam_offset_side + np.array([0.0, 0.0, layout.cam_offset_along])
    return pos, geo.quat_wxyz_from_matrix(R)


def _set_physics(spec: mujoco.MjSpec, timestep: float) -> None:
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.nuser_actuator = 5
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480


def add_table(spec: mujoco.MjSpec, layout: Layout) -> None:
    """A floor and the table (a static body, so that contacts with the arm bases can be excluded)."""
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            rgba=[0.45, 0.45, 0.48, 1])
    hx, hy = layout.table_half_size
    hz = layout.table_top_z / 2
    table = spec.worldbody.add_body(name="table", pos=[0, 0, hz])
    table.add_geom(name="table_top", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                   rgba=[0.55, 0.42, 0.30, 1], friction=[1.0, 0.005, 0.0001])


def add_arm(spec: mujoco.MjSpec, arm: str, layout: Layout) -> None:
    """Attach one Panda with the prefix ``"<arm>/"`` at its base pose."""
    T = layout.base_pose(arm)
    frame = spec.worldbody.add_frame(pos=T[:3, 3], quat=geo.quat_wxyz_from_matrix(T[:3, :3]))
    child = arm_spec(layout)
    child.option.timestep = spec.option.timestep  # the parent's options win; avoid the warning
    spec.attach(child, prefix=f"{arm}/", frame=frame)
    spec.add_exclude(bodyname1="table", bodyname2=f"{arm}/panda0_link0")


def compose_spec(obj=None, layout: Layout = Layout(), arms: tuple[str, ...] = ARM_NAMES,
                 timestep: float = 0.005) -> mujoco.MjSpec:
    """The workcell as an MjSpec: table, the given arms, and (if given) the object at the table
    centre resting on the table, on a free joint, with flat lighting."""
    spec = mujoco.MjSpec()
    spec.modelname = "actnerf_workcell"
    _set_physics(spec, timestep)
    add_table(spec, layout)
    for arm in arms:
        add_arm(spec, arm, layout)
    if obj is not None:
        api = _objects_api()
        api.add_object_to_spec(spec, obj, name="object", pos=object_rest_position(obj, layout),
                               quat=[1, 0, 0, 0], free_joint=True)
        api.configure_flat_lighting(spec)
    else:
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    add_render_camera(spec)
    return spec


def object_rest_position(obj, layout: Layout = Layout()) -> np.ndarray:
    """Centre of the object's bounding box when it rests upright at the table centre."""
    return np.array([0.0, 0.0, layout.table_top_z + 0.5 * float(obj.height)])


def _objects_api():
    from actnerf_lite import objects  # lazy: the object library is a separate module
    return objects


def _cache_dir() -> str:
    root = os.environ.get("XDG_CACHE_HOME", os.path.join(os.path.expanduser("~"), ".cache"))
    return os.path.join(root, "actnerf_lite")


def sample_pose_noise(rng: np.random.Generator, n: int | None = None, sigma_pos_m: float = SIGMA_POS_M,
                      sigma_rot_deg: float = SIGMA_ROT_DEG) -> np.ndarray:
    """Actuation-noise transforms: translation N(0, sigma_pos) per world axis, rotation vector
    N(0, sigma_rot) per camera axis. Apply as ``T_true = noise_t @ T @ noise_R`` via
    :func:`apply_pose_noise`. Returns (4, 4), or (n, 4, 4) when ``n`` is given."""
    m = 1 if n is None else n
    out = np.tile(np.eye(4), (m, 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(np.radians(rng.normal(0, sigma_rot_deg, (m, 3)))).as_matrix()
    out[:, :3, 3] = rng.normal(0, sigma_pos_m, (m, 3))
    return out[0] if n is None else out


def apply_pose_noise(T_world_cam: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The noisy camera pose: rotation perturbed in the camera frame, position shifted in the world."""
    T = np.array(T_world_cam, float)
    T[..., :3, :3] = T[..., :3, :3] @ noise[..., :3, :3]
    T[..., :3, 3] = T[..., :3, 3] + noise[..., :3, 3]
    return T


def free_joint_qpos(T: np.ndarray) -> np.ndarray:
    """The 7 qpos values (position, wxyz quaternion) of a free joint at pose ``T``."""
    return np.concatenate([T[:3, 3], geo.quat_wxyz_from_matrix(T[:3, :3])])


# --------------------------------------------------------------------------- results
@dataclass
class Capture:
    """One wrist-camera image. ``T_world_cam`` is the pose the robot believes (commanded joints
    through forward kinematics); the image was rendered from the noisy true pose."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 z-depth, metres
    seg: np.ndarray  # (H, W) int32 geom ids (-1: background)
    object_mask: np.ndarray  # (H, W) bool, pixels of the object's geoms
    T_world_cam: np.ndarray  # believed camera-to-world pose
    intr: Intrinsics
    arm: str = ""


@dataclass
class MoveResult:
    """Outcome of :meth:`Workcell.move`. ``T_world_cam`` is the believed camera pose after the move."""

    ok: bool
    arm: str
    reason: str
    T_world_cam: np.ndarray | None
    ik: IKResult | None = None
    seconds_sim: float = 0.0
    seconds_wall: float = 0.0


# --------------------------------------------------------------------------- the workcell
class Workcell:
    """Two Pandas, a table and an object in MuJoCo; Move, Capture, Flip and reachability.

    ``model`` / ``data`` are the live MuJoCo model and state (for viewers). The true object pose
    must be read through :class:`actnerf_lite.sim.truth.Truth` only; the learner uses
    :attr:`believed_object_pose`, which only pose recovery updates
    (:meth:`set_believed_object_pose`).
    """

    def __init__(self, object_name: str = "cheezit", seed: int = 0, timestep: float = 0.005,
                 image_size: int | None = None, layout: Layout = Layout(), obj=None):
        self.layout = layout
        self.obj = obj if obj is not None else _objects_api().load_object(object_name)
        self.object_name = getattr(self.obj, "name", object_name)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.spec = compose_spec(self.obj, layout, timestep=timestep)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.arms = {a: ArmHandles.from_model(self.model, a) for a in ARM_NAMES}
        self._ik = {a: ArmIK(compose_spec(None, layout, arms=(a,), timestep=timestep).compile(), a)
                    for a in ARM_NAMES}
        self._collide = CollisionChecker(self.model)
        size = image_size or fast_or(128, 64)
        self.intr = Intrinsics(size, size, CAMERA_FOVY_DEG)
        self._renderer = None
        self._reach: dict | None = None
        self._flipper = None
        ext = np.asarray(self.obj.extents, float)
        #: Yaw of the default placement: the object's narrower horizontal side faces the arms (x).
        self.placement_yaw_deg = 90.0 if ext[1] < ext[0] else 0.0
        body = self.model.body("object").id
        self.object_body = body
        self.object_geoms = np.array([g for g in range(self.model.ngeom)
                                      if in_subtree(self.model, int(self.model.geom_bodyid[g]), body)])
        jnt = self.model.body_jntadr[body]
        self._obj_qpos = int(self.model.jnt_qposadr[jnt])
        self._obj_dof = int(self.model.jnt_dofadr[jnt])
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self, yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """Arms parked with open hands, object upright at the table centre, settled.

        The object stands at :attr:`placement_yaw_deg` (its narrower horizontal side toward the
        arms, so that the side grasp of the flip fits) plus ``yaw_deg``, shifted by ``offset_xy``.
        The believed object pose is set to the placement: it defines the object frame the learner
        works in."""
        mujoco.mj_resetData(self.model, self.data)
        self._commanded = {a: PARK.copy() for a in ARM_NAMES}
        self._fingers = {a: FINGER_OPEN for a in ARM_NAMES}
        for _a, h in self.arms.items():
            self.data.qpos[h.qpos] = PARK
            self.data.qpos[h.finger_qpos] = FINGER_OPEN
        T = self.placement_pose(yaw_deg, offset_xy)
        self.data.qpos[self._obj_qpos:self._obj_qpos + 7] = free_joint_qpos(T)
        self._apply_ctrl()
        mujoco.mj_forward(self.model, self.data)
        self.step(0.3)
        self.active_arm: str | None = None
        self._believed_obj = self._true_object_pose()
        self._last_true_cam: dict[str, np.ndarray] = {}

    def placement_pose(self, yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """``T_world_obj`` of the object standing upright at the table centre (before settling)."""
        R = Rotation.from_euler("z", self.placement_yaw_deg + yaw_deg, degrees=True).as_matrix()
        return geo.make_pose(R, object_rest_position(self.obj, self.layout) + np.array([*offset_xy, 0.0]))

    @property
    def believed_object_pose(self) -> np.ndarray:
        """``T_world_obj`` as the robot believes it (a copy)."""
        return self._believed_obj.copy()

    def set_believed_object_pose(self, T_world_obj: np.ndarray) -> None:
        """Update the belief (pose recovery calls this after a flip)."""
        self._believed_obj = geo.check_finite_pose(T_world_obj, "T_world_obj").copy()

    def commanded_q(self, arm: str) -> np.ndarray:
        """The arm's commanded joint angles (what the robot believes its joints are at)."""
        return self._commanded[check_arm(arm)].copy()

    def camera_pose(self, arm: str) -> np.ndarray:
        """Believed wrist-camera pose of an arm (forward kinematics of the commanded joints)."""
        return self._ik[check_arm(arm)].fk(self._commanded[arm])

    def step(self, seconds: float) -> None:
        """Advance the physics with the current servo targets."""
        for _ in range(int(round(seconds / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)

    def _apply_ctrl(self) -> None:
        for a, h in self.arms.items():
            self.data.ctrl[h.act] = self._commanded[a]
            self.data.ctrl[h.finger_act] = self._fingers[a]

    def _true_object_pose(self) -> np.ndarray:
        q = self.data.qpos[self._obj_qpos:self._obj_qpos + 7]
        return geo.make_pose(geo.matrix_from_quat_wxyz(q[3:]), q[:3])

    # ----------------------------------------------------------------- validation
    def check_camera_pose(self, T_world_cam: np.ndarray, what: str = "camera pose") -> np.ndarray:
        """Raise ``ValueError`` for a non-finite or non-rigid pose, or one inside/below the table."""
        T = geo.check_finite_pose(T_world_cam, what)
        if T.shape != (4, 4):
            raise ValueError(f"{what} must be one 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise ValueError(f"{what} has no valid rotation; build it with geometry.look_at or make_pose")
        if not self._above_table(T[None, :3, 3])[0]:
            raise ValueError(
                f"{what} at {np.round(T[:3, 3], 3).tolist()} is inside or below the table; put the "
                f"camera at least 2 cm above the table top (z > {self.layout.table_top_z + 0.02:.2f} m)")
        return T

    def _above_table(self, p: np.ndarray, margin: float = 0.02) -> np.ndarray:
        hx, hy = self.layout.table_half_size
        over = (np.abs(p[:, 0]) <= hx + margin) & (np.abs(p[:, 1]) <= hy + margin)
        return np.where(over, p[:, 2] > self.layout.table_top_z + margin, p[:, 2] > margin)

    def _arm_list(self, arm: str | None) -> list[str]:
        if arm is None or arm == "either":
            return list(ARM_NAMES)
        return [check_arm(arm)]

    # ----------------------------------------------------------------- IK
    def solve_ik(self, arm: str, T_world_cam: np.ndarray, roll_free: bool = True) -> IKResult:
        """Joint angles that put ``arm``'s wrist camera at ``T_world_cam`` (roll about the optical
        axis left free by default), collision-free with the other arm parked and the object at
        its believed pose. Unreachable poses give ``ok=False`` and a reason; never raises for them.
        """
        check_arm(arm)
        T = self.check_camera_pose(T_world_cam)
        return self._solve(arm, T, roll_free)

    def _solve(self, arm: str, T: np.ndarray, roll_free: bool = True,
               seeds: list[np.ndarray] | None = None, give_up_m: float = np.inf) -> IKResult:
        """IK from each seed in turn until one is ok; after two seeds, stop early when the best
        residual is still above ``give_up_m`` (clearly out of reach)."""
        c = self._believed_obj[:3, 3]
        inside = np.abs(geo.invert(self._believed_obj)[:3] @ np.append(T[:3, 3], 1.0))
        if np.all(inside <= np.asarray(self.obj.extents) / 2 + 0.01):
            return IKResult(False, self._commanded[arm].copy(), np.inf, np.inf,
                            "the camera would be inside the object; move it further out", arm)
        ik = self._ik[arm]
        look = max(0.05, float(np.dot(c - T[:3, 3], -T[:3, 2])))
        if seeds is None:
            seeds = [self._commanded[arm]] + self._seeds_for(arm, T[:3, 3])
        best: IKResult | None = None
        for n_tried, seed in enumerate(seeds):
            if n_tried >= 2 and best is not None and best.pos_err_m > give_up_m:
                break
            q, pe, re = ik.solve(T, seed, roll_free=roll_free, look_dist=look)
            if pe > POS_TOL_M or re > ROT_TOL_DEG:
                res = IKResult(False, q, pe, re, f"out of reach: best IK residual {pe * 1000:.1f} mm / "
                               f"{re:.1f} deg (tolerance {POS_TOL_M * 1000:.0f} mm / {ROT_TOL_DEG:.0f} deg)", arm)
            else:
                hits = self._collisions(arm, q)
                res = IKResult(not hits, q, pe, re, f"collision: {hits[0]}" if hits else "ok", arm)
            if res.ok:
                res.T_world_cam = ik.fk(q)
                return res
            if best is None or (res.pos_err_m + 0.0025 * res.rot_err_deg
                                < best.pos_err_m + 0.0025 * best.rot_err_deg):
                best = res
        return best

    def _seeds_for(self, arm: str, p_world: np.ndarray) -> list[np.ndarray]:
        """IK starting postures turned toward a target position (home first)."""
        pb = geo.invert(self.layout.base_pose(arm)) @ np.append(p_world, 1.0)
        return seed_postures(float(np.arctan2(pb[1], pb[0])))

    def _qpos_with(self, arm: str, q: np.ndarray, T_obj: np.ndarray | None = None) -> np.ndarray:
        """A configuration for collision checks: ``arm`` at ``q``, the other arm parked, the
        object at ``T_obj`` (default: its believed pose)."""
        qpos = self.data.qpos.copy()
        qpos[self.arms[arm].qpos] = q
        for other in ARM_NAMES:
            if other != arm:
                qpos[self.arms[other].qpos] = PARK
        T = self._believed_obj if T_obj is None else T_obj
        qpos[self._obj_qpos:self._obj_qpos + 7] = free_joint_qpos(T)
        return qpos

    def _collisions(self, arm: str, q: np.ndarray, allow: np.ndarray | None = None,
                    T_obj: np.ndarray | None = None) -> list[str]:
        """Penetrating contacts of ``arm`` at ``q`` (pairs within ``allow`` ignored)."""
        return self._collide.contacts(self._qpos_with(arm, q, T_obj), self.arms[arm].geoms, allow)

    def via_postures(self, arm: str, q_from: np.ndarray, q_to: np.ndarray,
                     T_obj: np.ndarray | None = None) -> list[np.ndarray] | None:
        """Via postures (each (1, 7)) for a collision-free joint path ``q_from -> q_to`` of ``arm``
        (other arm parked, object at ``T_obj``, default its believed pose): none, or through a
        raised home posture turned toward the start/goal, with the wrist set first or last.
        None when no option is collision-free (10 checks per straight stretch)."""
        high_from, high_to = HOME.copy(), HOME.copy()
        high_from[0], high_to[0] = q_from[0], q_to[0]
        wrist_to, wrist_from = high_to.copy(), high_from.copy()
        wrist_to[4:], wrist_from[4:] = q_to[4:], q_from[4:]
        options = [[], [high_to], [high_from, high_to], [wrist_from, high_from, high_to, wrist_to],
                   [high_to, wrist_to], [wrist_from, high_from, high_to]]
        for vias in options:
            path = [q_from] + vias + [q_to]
            if all(not self._collisions(arm, a + (b - a) * u, T_obj=T_obj)
                   for a, b in zip(path[:-1], path[1:]) for u in np.linspace(0.1, 1.0, 10)):
                return [v[None] for v in vias]
        return None

    def _choose(self, arms: list[str], T: np.ndarray, roll_free: bool = True) -> IKResult:
        """Solve for each arm: the one that reaches, else (both reach) the cheaper, i.e. the shorter
        execution time (its own trajectory plus parking the other arm if that one is out)."""
        results = [self._solve(a, T, roll_free) for a in arms]
        good = [r for r in results if r.ok]
        if good:
            return min(good, key=lambda r: self.move_seconds(r.arm, r.q))
        return min(results, key=lambda r: r.pos_err_m + 0.0025 * r.rot_err_deg)

    def move_seconds(self, arm: str, q: np.ndarray) -> float:
        """Simulated seconds to bring ``arm`` to ``q``, parking the other arm first if needed."""
        t = min_jerk_duration(self._commanded[arm], q)
        for other in ARM_NAMES:
            if other != arm and not np.allclose(self._commanded[other], PARK):
                t += min_jerk_duration(self._commanded[other], PARK)
        return t

    # ----------------------------------------------------------------- reachability
    def reachable(self, poses_world: np.ndarray, arm: str = "either", budget_s: float = 0.3) -> np.ndarray:
        """Which camera poses (N, 4, 4) some arm (or the given one) can reach, collision-free.

        Looks poses up in a precomputed map over the view shell around the object (cached under
        ``~/.cache/actnerf_lite``); poses between reachable and unreachable cells, or that do not
        look at the object's centre, are settled by IK while ``budget_s`` lasts, then by the
        interpolated map. Poses inside/below the table are unreachable (False); NaN raises.
        """
        P = geo.check_finite_pose(poses_world, "poses_world").reshape(-1, 4, 4)
        arms = self._arm_list(arm)
        grid, maps = self.reach_map()
        pos = P[:, :3, 3]
        to_c = grid.center - pos
        gaze_ok = geo.angle_between_deg(-P[:, :3, 2], to_c) < 5.0
        out = np.zeros(len(P), bool)
        valid = self._above_table(pos)
        deadline = time.perf_counter() + budget_s
        for a in arms:
            p = interpolate_map(grid, maps[a], pos)
            p[~gaze_ok] = np.nan
            sure = np.isfinite(p) & ((p == 0) | (p == 1))
            out |= valid & sure & (p == 1)
            todo = np.flatnonzero(valid & ~sure & ~out)
            todo = todo[np.argsort(np.abs(np.nan_to_num(p[todo], nan=0.5) - 0.5))]  # most doubtful first
            for i in todo:
                if time.perf_counter() < deadline:
                    out[i] = self._solve(a, P[i], give_up_m=MAP_GIVE_UP_M).ok
                else:
                    out[i] = np.isfinite(p[i]) and p[i] >= 0.5
        return out

    def reach_map(self) -> tuple[ReachGrid, dict[str, np.ndarray]]:
        """The reachability map (grid, {arm: bool (R, E, A)}), from the cache or computed once
        per layout and object size (~25 s; ~4 s with the coarser grid of ``ACTNERF_FAST=1``)."""
        if self._reach is None:
            center = object_rest_position(self.obj, self.layout)
            dr, de, da = fast_or((0.05, 10.0, 15.0), (0.1, 20.0, 30.0))  # fast mode: coarser, more IK
            grid = ReachGrid(center, np.round(np.arange(0.20, 0.701, dr), 3),
                             np.arange(-10.0, 90.1, de), np.arange(0.0, 360.0, da))
            key = hashlib.sha1(json.dumps([self.layout.key(), REACH_MAP_VERSION, center.round(4).tolist(),
                                           self.placement_yaw_deg,
                                           list(np.asarray(self.obj.extents).round(4).tolist()),
                                           grid.radii.tolist(), grid.elevations_deg.tolist(),
                                           grid.azimuths_deg.tolist()]).encode()).hexdigest()[:16]
            path = os.path.join(_cache_dir(), f"reach_{key}.npz")
            if os.path.exists(path):
                with np.load(path) as f:
                    maps = {a: f[a] for a in ARM_NAMES}
            else:
                maps = {a: self._compute_map(a, grid) for a in ARM_NAMES}
                os.makedirs(os.path.dirname(path), exist_ok=True)
                tmp = path + f".{os.getpid()}.tmp.npz"
                np.savez_compressed(tmp, **maps)
                os.replace(tmp, path)
            self._reach = (grid, maps)
        return self._reach

    def _compute_map(self, arm: str, grid: ReachGrid) -> np.ndarray:
        """Sweep the grid (azimuth innermost, warm-starting from the previous solution), with the
        object upright at the grid centre and the other arm parked."""
        saved = self._believed_obj
        self._believed_obj = self.placement_pose()
        poses = grid.poses()
        ok = np.zeros(poses.shape[:3], bool)
        try:
            for i in range(poses.shape[0]):
                for j in range(poses.shape[1]):
                    warm = None
                    for k in range(poses.shape[2]):
                        T = poses[i, j, k]
                        if not self._above_table(T[None, :3, 3])[0]:
                            continue
                        starts = self._seeds_for(arm, T[:3, 3])
                        res = self._solve(arm, T, seeds=starts if warm is None else [warm] + starts,
                                          give_up_m=MAP_GIVE_UP_M)
                        ok[i, j, k] = res.ok
                        warm = res.q if res.ok else None
        finally:
            self._believed_obj = saved
        return ok

    # ----------------------------------------------------------------- Move
    def move(self, T_world_cam: np.ndarray, arm: str | None = None, roll_free: bool = True) -> MoveResult:
        """Put a wrist camera at ``T_world_cam``: choose the arm (given, else the one that reaches,
        else the cheaper), park the other one, and run a min-jerk joint trajectory in physics.
        An unreachable pose leaves the robot still and returns ``ok=False`` with the reason."""
        t0 = time.perf_counter()
        T = self.check_camera_pose(T_world_cam)
        res = self._choose(self._arm_list(arm), T, roll_free)
        if not res.ok:
            return MoveResult(False, res.arm, res.reason, None, res, 0.0, time.perf_counter() - t0)
        if roll_free:
            res = self._prefer_requested_roll(res, T)
        vias = self.via_postures(res.arm, self._commanded[res.arm], res.q)
        if vias is None:
            return MoveResult(False, res.arm, "no collision-free joint path to the pose (direct or via a "
                              "raised posture)", None, res, 0.0, time.perf_counter() - t0)
        sim0 = self.data.time
        for other in ARM_NAMES:
            if other != res.arm and not np.allclose(self._commanded[other], PARK):
                self.run_joint_trajectory({other: PARK})
        self.run_joint_trajectory({res.arm: np.vstack(vias + [res.q[None]])})
        self.active_arm = res.arm
        return MoveResult(True, res.arm, "ok", self.camera_pose(res.arm), res, self.data.time - sim0,
                          time.perf_counter() - t0)

    def _prefer_requested_roll(self, res: IKResult, T: np.ndarray) -> IKResult:
        """Try to also match the requested roll about the optical axis (upright images): a 6-D
        solve started from the roll-free solution with the wrist turned by the roll error. Keeps
        the roll-free solution when that fails or collides."""
        R_err = res.T_world_cam[:3, :3].T @ T[:3, :3]
        roll = float(np.arctan2(R_err[1, 0], R_err[0, 0]))
        if abs(roll) < np.radians(ROT_TOL_DEG):
            return res
        seeds = []
        for sign in (-1.0, 1.0):
            q = res.q.copy()
            q[6] += sign * roll
            seeds.append(q)
        full = self._solve(res.arm, T, roll_free=False, seeds=seeds)
        if full.ok:
            full.reason = "ok"
            return full
        return res

    def run_joint_trajectory(self, targets: dict[str, np.ndarray], settle_s: float = 0.25,
                             fingers: dict[str, float] | None = None, peak_speed: float = PEAK_SPEED) -> float:
        """Drive arms through joint waypoints (per arm a (7,) target or a (K, 7) path) with one
        min-jerk profile along the path (timed so the fastest joint peaks at ``peak_speed``),
        optionally moving fingers linearly, then let the servos settle. Returns sim seconds."""
        fingers = fingers or {}
        way = {a: np.vstack([self._commanded[a], np.atleast_2d(np.asarray(q, float))]) for a, q in targets.items()}
        f0 = {a: self._fingers[a] for a in fingers}
        length = max([min_jerk_path(w, np.ones(1))[1] for w in way.values()] + [0.0])
        dur = max(0.3, 1.875 * length / peak_speed) if targets else 0.0
        dur = max(dur, 0.3 if fingers else 0.0)
        dt = self.model.opt.timestep
        n = int(np.ceil(dur / dt))
        s = (np.arange(1, n + 1) * dt) / max(dur, 1e-9)
        paths = {a: min_jerk_path(w, s)[0] for a, w in way.items()}
        for i in range(n):
            for a, path in paths.items():
                self._commanded[a] = path[i]
            for a, f in fingers.items():
                self._fingers[a] = f0[a] + (f - f0[a]) * min(1.0, s[i])
            self._apply_ctrl()
            mujoco.mj_step(self.model, self.data)
        self.step(settle_s)
        mujoco.mj_forward(self.model, self.data)
        return (n * dt) + settle_s

    # ----------------------------------------------------------------- Capture
    @property
    def renderer(self) -> SceneRenderer:
        """The offscreen renderer (created on first use)."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.model, self.intr.height, self.intr.width)
        return self._renderer

    def capture(self, arm: str | None = None, noise: bool = True) -> Capture:
        """Take an image with an arm's wrist camera (default: the arm that moved last).

        The image is rendered from the achieved camera pose (physics) perturbed by actuation noise
        (``noise=True``: 7 mm, 3 degrees); the returned ``T_world_cam`` is the believed pose
        (commanded joints through forward kinematics)."""
        arm = check_arm(arm) if arm is not None else self.active_arm
        if arm is None:
            raise ValueError("no arm has moved yet: call move(pose) first or pass arm='left'/'right'")
        mujoco.mj_forward(self.model, self.data)
        T_true = site_pose(self.data, self.arms[arm].site)
        if noise:
            T_true = apply_pose_noise(T_true, sample_pose_noise(self.rng))
        self._last_true_cam[arm] = T_true
        frame = self.renderer.render(self.data, T_true, self.intr.fovy_deg)
        mask = np.isin(frame.seg, self.object_geoms)
        return Capture(frame.rgb, frame.depth, frame.seg, mask, self.camera_pose(arm), self.intr, arm)

    # ----------------------------------------------------------------- Flip
    def flip(self, grasp=None):
        """Grasp the object (``flip.Grasp`` in the object frame; None = the default mid-height
        lateral grasp), lift, turn it over about a horizontal axis, put it back, release, retreat.
        Returns a ``flip.FlipResult``. The believed object pose is left as it was: pose recovery
        updates it (``FlipResult.T_world_obj_intended`` is its nominal start)."""
        from actnerf_lite.sim.flip import FlipPlanner  # flip imports this module's helpers

        if self._flipper is None:
            self._flipper = FlipPlanner(self)
        result = self._flipper.flip(grasp)
        self.active_arm = None
        return result

    def close(self) -> None:
        """Release the renderer's OpenGL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def view_shell(center: np.ndarray, radius: float, n: int = 300, min_elev_deg: float = 10.0,
               max_elev_deg: float = 90.0) -> np.ndarray:
    """``n`` camera poses spread evenly over the upper view shell (elevation band) around
    ``center``, each looking at it: the set the reachable share is reported on."""
    eyes = geo.hemisphere_fibonacci(n, radius, min_elev_deg, max_elev_deg) + np.asarray(center, float)
    return geo.look_at(eyes, center)


def reachable_share(wc: Workcell, radius: float, n: int = 300, exact: bool = True) -> dict[str, float]:
    """Share of the view shell at ``radius`` around the believed object centre reachable by each
    arm and by either: ``exact`` solves IK (+ collision check) for every pose, else the fast
    :meth:`Workcell.reachable` query (map + IK on demand)."""
    poses = view_shell(wc.believed_object_pose[:3, 3], radius, n)
    if exact:
        per_arm = {a: np.array([wc.solve_ik(a, T).ok for T in poses]) for a in ARM_NAMES}
    else:
        per_arm = {a: wc.reachable(poses, a) for a in ARM_NAMES}
    out = {a: float(v.mean()) for a, v in per_arm.items()}
    out["either"] = float(np.mean(per_arm["left"] | per_arm["right"]))
    return out
