"""The runtime dual-Franka workcell: :class:`Workcell` with Move, Capture, Flip and reachability.

The scene (layout, Panda assets, MjSpec) is composed in :mod:`actnerf_lite.robot.scene`; the flip is
planned by :mod:`actnerf_lite.robot.flip` from the public primitives here (clearance checks, IK for
a site, checked joint paths, parking the other arm, guarded trajectories).

The robot's actions are :meth:`Workcell.move`, :meth:`Workcell.capture` and
:meth:`Workcell.flip`. The learner only ever sees what a robot knows: the camera pose reached
(forward kinematics of the measured joints), the commanded joints, and
:attr:`Workcell.believed_object_pose`; the true object pose lives behind
:class:`actnerf_lite.robot.truth.Truth`.

A move never disturbs the object: every joint path it executes (parking the other arm, via
postures, the move itself) is checked, configuration by configuration, densely enough that no
point of the arm moves more than :data:`PATH_STEP_M` between two checks, to keep
:data:`OBJECT_MARGIN_M` from the object at its believed pose and :data:`ENV_MARGIN_M` from the
table and the other arm. While it runs, the physics is watched: an arm geom within
:data:`TOUCH_WATCH_M` of the object stops the arm where it is, and the move fails with the reason.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.config import fast_or
from actnerf_lite.objects.render import SceneRenderer
from actnerf_lite.robot.arms import (
    FINGER_OPEN,
    HOME,
    PARK,
    PEAK_SPEED,
    POS_TOL_M,
    ROT_TOL_DEG,
    ArmHandles,
    ArmIK,
    Clearance,
    CollisionChecker,
    Execution,
    IKResult,
    JointPath,
    min_jerk_duration,
    min_jerk_path,
    seed_postures,
    site_pose,
    sweep_radii,
)
from actnerf_lite.robot.reach import ReachGrid, interpolate_map
from actnerf_lite.robot.scene import (
    ARM_NAMES,
    CAMERA_FOVY_DEG,
    DEFAULT_LAYOUT,
    OBJECT_BODY,
    Layout,
    cache_dir,
    check_arm,
    compose_spec,
    free_joint_qpos,
    in_subtree,
    object_rest_position,
)

#: Actuation noise on the camera pose for robustness studies (``pose_noise=True``; paper: 7 mm, 3 deg).
SIGMA_POS_M = 0.007
SIGMA_ROT_DEG = 3.0
#: Clearance every planned move keeps from the object at its believed pose, and from the table,
#: the floor and the other arm.
OBJECT_MARGIN_M = 0.02
ENV_MARGIN_M = 0.01
#: Largest displacement of any point of the arm between two configurations a path check tests:
#: the commanded path then keeps at least (margin - step / 2) of clearance everywhere.
PATH_STEP_M = 0.01
#: During execution, an arm geom this close to the object (measured joints, true object pose: what
#: a proximity or contact sensor reports) stops the arm, before it pushes.
TOUCH_WATCH_M = 0.005
#: Bump when anything that changes reachability results changes (IK, collision rules, margins).
REACH_MAP_VERSION = 4
#: While building the map, a pose whose first two IK starts end this far off is out of reach.
MAP_GIVE_UP_M = 0.04


#: The faces an object can rest on, named by the side of its canonical frame that touches the
#: table: (rotation that puts that face down, the object axis that then points down).
RESTING_FACES: dict[str, tuple[tuple[str, float], tuple[float, float, float]]] = {
    "upright": (("z", 0.0), (0.0, 0.0, -1.0)),
    "upside_down": (("x", 180.0), (0.0, 0.0, 1.0)),
    "side_+x": (("y", 90.0), (1.0, 0.0, 0.0)),
    "side_-x": (("y", -90.0), (-1.0, 0.0, 0.0)),
    "side_+y": (("x", -90.0), (0.0, 1.0, 0.0)),
    "side_-y": (("x", 90.0), (0.0, -1.0, 0.0)),
}
SIDE_FACES: tuple[str, ...] = ("side_+x", "side_-x", "side_+y", "side_-y")
#: Objects are put down this far above the table (then dropped onto it by the physics).
PLACE_DROP_M = 0.002
#: At rest: linear (m/s) and angular (rad/s) speed of the object below these.
REST_SPEED = (0.005, 0.05)


def face_rotation(face: str) -> np.ndarray:
    """Rotation (3, 3) of the object frame that puts ``face`` (a key of :data:`RESTING_FACES`)
    on the table, before any yaw."""
    if face not in RESTING_FACES:
        raise ValueError(f"unknown resting face {face!r}: choose from {', '.join(RESTING_FACES)}")
    axis, deg = RESTING_FACES[face][0]
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


def resting_face(T_world_obj: np.ndarray) -> str:
    """The face (key of :data:`RESTING_FACES`) an object at ``T_world_obj`` rests on: the one
    whose down axis is nearest the world's down direction."""
    down_obj = geo.check_finite_pose(T_world_obj, "T_world_obj")[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    return max(RESTING_FACES, key=lambda f: float(np.dot(RESTING_FACES[f][1], down_obj)))


def resting_pose(obj, face: str = "upright", yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0),
                 layout: Layout = DEFAULT_LAYOUT, drop_m: float = PLACE_DROP_M) -> np.ndarray:
    """``T_world_obj`` (4, 4) of the object put down on ``face``, turned by ``yaw_deg`` about the
    vertical and shifted by ``offset_xy`` from the table centre, its lowest mesh point ``drop_m``
    above the table top (pure numpy; :meth:`Workcell.place_object` lets it settle)."""
    R = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix() @ face_rotation(face)
    low = float((np.asarray(obj.mesh.vertices) @ R.T)[:, 2].min())
    return geo.make_pose(R, (offset_xy[0], offset_xy[1], layout.table_top_z + drop_m - low))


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


# --------------------------------------------------------------------------- results
@dataclass
class Capture:
    """One wrist-camera image. ``T_world_cam`` is the pose the camera reached (forward kinematics
    of the measured joints), the pose the image was taken from (unless the workcell was built with
    ``pose_noise=True``: then the image comes from that pose perturbed by 7 mm / 3 deg)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 z-depth, metres
    seg: np.ndarray  # (H, W) int32 geom ids (-1: background)
    object_mask: np.ndarray  # (H, W) bool, pixels of the object's geoms
    T_world_cam: np.ndarray  # camera-to-world pose reached
    intr: Intrinsics
    arm: str = ""


@dataclass
class MoveResult:
    """Outcome of :meth:`Workcell.move`. ``T_world_cam`` is the camera pose reached (forward
    kinematics of the measured joints after the move), None when not ok."""

    ok: bool
    reason: str
    arm: str
    T_world_cam: np.ndarray | None
    ik: IKResult | None = None
    seconds_sim: float = 0.0
    seconds_wall: float = 0.0


class _TouchWatch:
    """The touch guard of a trajectory: the distance between the arms (measured joints) and the
    object (true pose), checked whenever the arms may have covered the gap since the last check.

    An arm that starts closer than :data:`TOUCH_WATCH_M` (stopped there before) may only move
    away: the limit is then its starting distance less 0.5 mm. Between checks, the arms' motion is
    bounded by the joint changes times the sweep radii (plus the finger travel)."""

    def __init__(self, wc: "Workcell", allow: np.ndarray | None) -> None:
        self.wc = wc
        self.arm_geoms = wc._is_arm_geom.copy()
        if allow is not None:
            self.arm_geoms[allow] = False
        self.idx = np.concatenate([np.concatenate([wc.arms[a].qpos, wc.arms[a].finger_qpos]) for a in ARM_NAMES])
        self.weight = np.concatenate([np.concatenate([wc._radii[a], np.ones(2)]) for a in ARM_NAMES])
        self.q_prev = wc.data.qpos[self.idx]
        d0, _ = self._nearest()
        self.limit = min(TOUCH_WATCH_M, d0 - 5e-4)
        self._rearm(d0)

    def _nearest(self) -> tuple[float, str]:
        return self.wc._checker.nearest(self.wc.data.qpos, self.arm_geoms, self.wc._is_object_geom)

    def _rearm(self, dist: float) -> None:
        self.budget = (dist if np.isfinite(dist) else self.wc._checker.detect_m) - self.limit
        self.moved = 0.0

    def check(self) -> str:
        """After a physics step: the pair that came too close, or ""."""
        q = self.wc.data.qpos[self.idx]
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


def other_arm(arm: str) -> str:
    """The arm that is not ``arm``."""
    return ARM_NAMES[1] if check_arm(arm) == ARM_NAMES[0] else ARM_NAMES[0]


# --------------------------------------------------------------------------- the workcell
class Workcell:
    """Two Pandas, a table and an object in MuJoCo; Move, Capture, Flip and reachability.

    ``model`` / ``data`` are the live MuJoCo model and state (for viewers). The true object pose
    must be read through :class:`actnerf_lite.robot.truth.Truth` only; the learner uses
    :attr:`believed_object_pose`, which only pose recovery updates
    (:meth:`set_believed_object_pose`). ``pose_noise=True`` renders every capture from the reached
    camera pose perturbed by 7 mm / 3 deg (robustness studies); the default renders from the
    reached pose itself.
    """

    #: The touch guard stops an arm, other than its fingers, this close to the object (m); planners
    #: keep clear of it where the guard is on (the flip's insertion and release).
    touch_watch_m: float = TOUCH_WATCH_M

    def __init__(self, object_name: str = "cheezit", seed: int = 0, image_size: int | None = None, obj=None,
                 pose_noise: bool = False, layout: Layout = DEFAULT_LAYOUT, timestep: float = 0.005,
                 rng: np.random.Generator | None = None):
        if obj is None:
            from actnerf_lite import objects

            obj = objects.load_object(object_name)
        self.layout = layout
        self.obj = obj
        self.object_name = getattr(obj, "name", object_name)
        self.seed = seed
        self.pose_noise = bool(pose_noise)
        #: called with ``data`` after every physics step (e.g. to record an episode for a replay)
        self.on_step: Callable[[mujoco.MjData], None] | None = None
        #: the image-pose noise's stream (a run passes its own child of the run's SeedSequence)
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.spec = compose_spec(obj, layout, timestep=timestep)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.arms = {a: ArmHandles.from_model(self.model, a) for a in ARM_NAMES}
        self._ik = {a: ArmIK(compose_spec(None, layout, arms=(a,), timestep=timestep).compile(), a)
                    for a in ARM_NAMES}
        self._site_ik: dict[tuple[str, str, int], ArmIK] = {}
        size = fast_or(128, 64) if image_size is None else int(image_size)
        if size < 8:
            raise ValueError(f"image_size must be at least 8 pixels, got {image_size}")
        self.intr = Intrinsics(size, size, CAMERA_FOVY_DEG)
        self._renderer = None
        self._reach: tuple[ReachGrid, dict[str, np.ndarray]] | None = None
        self._flipper = None
        ext = np.asarray(obj.extents, float)
        #: Yaw of the default placement: the object's narrower horizontal side faces the arms (x).
        self.placement_yaw_deg = 90.0 if ext[1] < ext[0] else 0.0
        body = self.model.body(OBJECT_BODY).id
        self.object_body = body
        self.object_geoms = np.array([g for g in range(self.model.ngeom)
                                      if in_subtree(self.model, int(self.model.geom_bodyid[g]), body)])
        jnt = self.model.body_jntadr[body]
        self._obj_qpos = int(self.model.jnt_qposadr[jnt])
        self._obj_dof = int(self.model.jnt_dofadr[jnt])
        arm_of_geom = np.full(self.model.ngeom, -1)
        for i, a in enumerate(ARM_NAMES):
            arm_of_geom[self.arms[a].geoms] = i
        self._arm_index = {a: i for i, a in enumerate(ARM_NAMES)}
        self._is_arm_geom = arm_of_geom >= 0
        self._is_object_geom = np.zeros(self.model.ngeom, bool)
        self._is_object_geom[self.object_geoms] = True
        self._checker = CollisionChecker(self.model, arm_of_geom, self.object_geoms,
                                         detect_m=max(OBJECT_MARGIN_M, ENV_MARGIN_M, TOUCH_WATCH_M))
        self._radii = {a: sweep_radii(self.model, self.arms[a]) for a in ARM_NAMES}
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
        for h in self.arms.values():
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

    def get_state(self) -> dict:
        """Everything the simulation continues from, as numpy arrays and JSON-able values: MuJoCo's
        full integration state (``mj_getState``), commanded joints and fingers, the believed object
        pose, the active arm and the random generator's state. :meth:`set_state` restores it; the
        simulation then continues bit for bit as it would have."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, physics, spec)
        return {
            "object_name": self.object_name,
            "layout": self.layout.key(),
            "physics": physics,
            "commanded": {a: q.copy() for a, q in self._commanded.items()},
            "fingers": {a: float(f) for a, f in self._fingers.items()},
            "believed_object_pose": self._believed_obj.copy(),
            "active_arm": self.active_arm,
            "rng": self.rng.bit_generator.state,
            "last_true_cam": {a: T.copy() for a, T in self._last_true_cam.items()},
        }

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (of a workcell with the same object and layout)."""
        if state.get("object_name") != self.object_name or state.get("layout") != self.layout.key():
            raise ValueError(f"the state is of a workcell with object {state.get('object_name')!r} and layout "
                             f"{state.get('layout')!r}; this one has {self.object_name!r} / {self.layout.key()!r}")
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.asarray(state["physics"], float)
        if physics.shape != (mujoco.mj_stateSize(self.model, spec),):
            raise ValueError(f"the physics state has {physics.size} values; this model needs "
                             f"{mujoco.mj_stateSize(self.model, spec)}")
        mujoco.mj_setState(self.model, self.data, physics, spec)
        self._commanded = {check_arm(a): np.array(q, float).reshape(7) for a, q in state["commanded"].items()}
        self._fingers = {check_arm(a): float(f) for a, f in state["fingers"].items()}
        self._believed_obj = geo.check_finite_pose(state["believed_object_pose"], "believed_object_pose").copy()
        self.active_arm = state["active_arm"]
        self.rng.bit_generator.state = state["rng"]
        self._last_true_cam = {a: np.array(T, float) for a, T in state.get("last_true_cam", {}).items()}
        mujoco.mj_forward(self.model, self.data)

    def placement_pose(self, yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """``T_world_obj`` of the object standing upright at the table centre (before settling)."""
        R = Rotation.from_euler("z", self.placement_yaw_deg + yaw_deg, degrees=True).as_matrix()
        return geo.make_pose(R, object_rest_position(self.obj, self.layout) + np.array([*offset_xy, 0.0]))

    def place_object(self, T_world_obj: np.ndarray, settle_s: float = 1.0, set_belief: bool = False,
                     max_settle_s: float = 4.0) -> np.ndarray:
        """Put the object at ``T_world_obj`` (its free joint, at rest), let it settle for
        ``settle_s`` simulated seconds (longer, up to ``max_settle_s``, while it still moves) and
        return its true resting pose (for the caller's evaluation: the robot does not know it).

        Like a person putting the object down: the believed pose is left as it was unless
        ``set_belief`` (then it is the resting pose: the "predetermined re-orientation by an
        external manipulator" of the ActiveNeRF protocol). :func:`resting_pose` makes poses on
        each face. Raises ``ValueError`` for a pose inside the table, off the table or overlapping
        an arm (park the arms first: :meth:`reset`)."""
        T = geo.check_finite_pose(T_world_obj, "T_world_obj")
        R = T[:3, :3] if T.shape == (4, 4) else None
        if R is None or not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise ValueError("T_world_obj must be one rigid 4x4 pose; build it with sim.workcell.resting_pose")
        if not (settle_s >= 0 and max_settle_s >= settle_s):
            raise ValueError(f"need 0 <= settle_s <= max_settle_s, got {settle_s} and {max_settle_s}")
        pts = np.asarray(self.obj.mesh.vertices) @ R.T + T[:3, 3]
        low = float(pts[:, 2].min()) - self.layout.table_top_z
        if low < -0.002:
            raise ValueError(f"that pose puts the object {-low * 1000:.0f} mm into the table: raise it so that its "
                             "lowest point is on the table top (sim.workcell.resting_pose does)")
        hx, hy = self.layout.table_half_size
        if np.any(np.abs(pts[:, 0]) > hx) or np.any(np.abs(pts[:, 1]) > hy):
            raise ValueError(f"that pose puts the object over the table's edge (table +-{hx} x +-{hy} m)")
        qpos = self.data.qpos.copy()
        qpos[self._obj_qpos:self._obj_qpos + 7] = free_joint_qpos(T)
        dist, pair = self._checker.nearest(qpos, self._is_arm_geom, self._is_object_geom)
        if dist < 0.002:
            raise ValueError(f"that pose puts the object into an arm ({pair}): park the arms first (reset()) "
                             "or place it elsewhere")
        self.data.qpos[:] = qpos
        self.data.qvel[self._obj_dof:self._obj_dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.step(settle_s)
        waited = settle_s
        while waited < max_settle_s - 1e-9 and not self._object_at_rest():
            self.step(min(0.25, max_settle_s - waited))
            waited += 0.25
        mujoco.mj_forward(self.model, self.data)
        rest = self._true_object_pose()
        if set_belief:
            self._believed_obj = rest.copy()
        return rest

    def withdraw(self, arm: str, max_settle_s: float = 4.0) -> "Execution":
        """Park ``arm`` after the touch guard stopped it next to the object (e.g. a flip whose
        retreat met the object as it fell over), then let the object come to rest (at most
        ``max_settle_s`` simulated seconds). Where the object is, nobody knows yet (the pose
        recovery comes after), so the path is checked against the table and the other arm only,
        and the touch guard watches the true object: the arm stops if it comes any closer to it.
        Not ok, with the reason, when no such path exists or the guard stopped it again."""
        arm = check_arm(arm)
        path = self.plan_joint_path(arm, PARK, allow=np.concatenate([self.arms[arm].geoms, self.object_geoms]))
        if not path.ok:
            return Execution(False, f"cannot withdraw the {arm} arm: {path.reason}", 0.0)
        sim0 = self.data.time
        run = self.run_path(path)
        waited = 0.0
        while waited < max_settle_s - 1e-9 and not self._object_at_rest():
            self.step(0.25)
            waited += 0.25
        return Execution(run.ok, run.reason, self.data.time - sim0)

    def _object_at_rest(self) -> bool:
        v = self.data.qvel[self._obj_dof:self._obj_dof + 6]
        return bool(np.linalg.norm(v[:3]) < REST_SPEED[0] and np.linalg.norm(v[3:]) < REST_SPEED[1])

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

    def finger_command(self, arm: str) -> float:
        """The commanded opening of each finger of ``arm`` (m; 0.04 open, 0 closed)."""
        return float(self._fingers[check_arm(arm)])

    def camera_pose(self, arm: str) -> np.ndarray:
        """Believed wrist-camera pose of an arm (forward kinematics of the commanded joints)."""
        return self._ik[check_arm(arm)].fk(self._commanded[arm])

    def reached_camera_pose(self, arm: str) -> np.ndarray:
        """The wrist-camera pose reached now: forward kinematics of the measured joints (the camera
        site in the full model), what a robot reads from its joint encoders."""
        mujoco.mj_kinematics(self.model, self.data)
        return site_pose(self.data, self.arms[check_arm(arm)].site)

    def step(self, seconds: float) -> None:
        """Advance the physics with the current servo targets."""
        for _ in range(int(round(seconds / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)
            if self.on_step is not None:
                self.on_step(self.data)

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
        if not self.layout.above_table(T[None, :3, 3])[0]:
            raise ValueError(
                f"{what} at {np.round(T[:3, 3], 3).tolist()} is inside or below the table; put the "
                f"camera at least 2 cm above the table top (z > {self.layout.table_top_z + 0.02:.2f} m)")
        return T

    def _arm_list(self, arm: str | None) -> list[str]:
        if arm is None or arm == "either":
            return list(ARM_NAMES)
        return [check_arm(arm)]

    # ----------------------------------------------------------------- IK
    def solve_ik(self, arm: str, T_world_cam: np.ndarray, roll_free: bool = True) -> IKResult:
        """Joint angles that put ``arm``'s wrist camera at ``T_world_cam`` (roll about the optical
        axis left free by default), clear of the object at its believed pose, the table and the
        parked other arm by the safety margins. Unreachable poses give ``ok=False`` and a reason;
        never raises for them."""
        check_arm(arm)
        T = self.check_camera_pose(T_world_cam)
        return self._solve(arm, T, roll_free)

    def _solve(self, arm: str, T: np.ndarray, roll_free: bool = True, seeds: list[np.ndarray] | None = None,
               give_up_m: float = np.inf, T_obj: np.ndarray | None = None) -> IKResult:
        """IK from each seed in turn until one is ok; after two seeds, stop early when the best
        residual is still above ``give_up_m`` (clearly out of reach)."""
        T_obj = self._believed_obj if T_obj is None else T_obj
        c = T_obj[:3, 3]
        inside = np.abs(geo.invert(T_obj)[:3] @ np.append(T[:3, 3], 1.0))
        if np.all(inside <= np.asarray(self.obj.extents) / 2 + 0.01):
            return IKResult(False, self._commanded[arm].copy(), np.inf, np.inf,
                            "the camera would be inside the object; move it further out", arm)
        ik = self._ik[arm]
        look = max(0.05, float(np.dot(c - T[:3, 3], -T[:3, 2])))
        if seeds is None:
            seeds = [self._commanded[arm]] + self.seed_postures(arm, T[:3, 3])
        best: IKResult | None = None
        for n_tried, seed in enumerate(seeds):
            if n_tried >= 2 and best is not None and best.pos_err_m > give_up_m:
                break
            q, pe, re = ik.solve(T, seed, roll_free=roll_free, look_dist=look)
            if pe > POS_TOL_M or re > ROT_TOL_DEG:
                res = IKResult(False, q, pe, re, f"out of reach: best IK residual {pe * 1000:.1f} mm / "
                               f"{re:.1f} deg (tolerance {POS_TOL_M * 1000:.0f} mm / {ROT_TOL_DEG:.0f} deg)", arm)
            else:
                cl = self.clearance(arm, q, T_obj=T_obj)
                res = IKResult(cl.ok, q, pe, re, cl.reason, arm)
            if res.ok:
                res.T_world_cam = ik.fk(q)
                return res
            if best is None or (res.pos_err_m + 0.0025 * res.rot_err_deg
                                < best.pos_err_m + 0.0025 * best.rot_err_deg):
                best = res
        return best

    def seed_postures(self, arm: str, p_world: np.ndarray) -> list[np.ndarray]:
        """IK starting postures of ``arm`` turned toward a target position (home first)."""
        pb = geo.invert(self.layout.base_pose(arm)) @ np.append(p_world, 1.0)
        return seed_postures(float(np.arctan2(pb[1], pb[0])))

    def site_ik(self, arm: str, site: str = "grasp", max_iters: int = 80) -> ArmIK:
        """An IK solver of ``arm`` for one of its link7 sites (``"grasp"``: between the finger pads;
        ``"wrist_cam"``), on the arm's small IK model (one per arm, site and iteration cap)."""
        key = (check_arm(arm), site, int(max_iters))
        if key not in self._site_ik:
            self._site_ik[key] = ArmIK(self._ik[arm].model, arm, site=site, max_iters=max_iters)
        return self._site_ik[key]

    # ----------------------------------------------------------------- clearance and paths
    def _config(self, arm: str, T_obj: np.ndarray | None,
                others: dict[str, np.ndarray] | None) -> np.ndarray:
        """A full qpos from what the robot believes: the other arm at ``others`` (default:
        parked), commanded fingers, the object at ``T_obj`` (None: left for the caller); ``arm``'s
        joints are set by the caller."""
        qpos = self.model.qpos0.copy()
        for a, h in self.arms.items():
            qpos[h.qpos] = PARK
            qpos[h.finger_qpos] = self._fingers[a]
        for a, qa in (others or {}).items():
            if a != arm:
                qpos[self.arms[check_arm(a)].qpos] = qa
        if T_obj is not None:
            qpos[self._obj_qpos:self._obj_qpos + 7] = free_joint_qpos(T_obj)
        return qpos

    def _slack_fn(self, arm: str, T_obj: np.ndarray | Callable[[np.ndarray], np.ndarray], others, allow,
                  object_margin: float, env_margin: float) -> Callable[[np.ndarray], tuple[float, str]]:
        """``q -> (slack, pair)`` of ``arm`` with everything else fixed (the object at ``T_obj``,
        or at ``T_obj(q)`` when it is a function of the configuration)."""
        moving = callable(T_obj)
        base = self._config(arm, None if moving else T_obj, others)
        adr, index, obj = self.arms[arm].qpos, self._arm_index[arm], slice(self._obj_qpos, self._obj_qpos + 7)

        def slack(q: np.ndarray) -> tuple[float, str]:
            qpos = base.copy()
            qpos[adr] = q
            if moving:
                qpos[obj] = free_joint_qpos(T_obj(q))
            return self._checker.slack(qpos, index, allow, object_margin, env_margin)

        return slack

    def clearance(self, arm: str, q: np.ndarray, T_obj: np.ndarray | None = None,
                  others: dict[str, np.ndarray] | None = None, allow: np.ndarray | None = None,
                  object_margin: float = OBJECT_MARGIN_M, env_margin: float = ENV_MARGIN_M) -> Clearance:
        """Clearance check of one configuration: ``arm`` at ``q`` with the object at ``T_obj``
        (default: its believed pose) and the other arm at ``others`` (default: parked), keeping
        ``object_margin`` from the object and ``env_margin`` from the table, floor and other arm.
        Pairs of geoms both in ``allow`` (e.g. the fingers and the object of a grasp) are ignored."""
        T_obj = self._believed_obj if T_obj is None else T_obj
        slack, pair = self._slack_fn(check_arm(arm), T_obj, others, allow, object_margin, env_margin)(
            np.asarray(q, float))
        if slack >= 0:
            return Clearance(True, "ok", slack)
        return Clearance(False, f"collision: {pair} ({-slack * 1000:.0f} mm inside the safety margin)", slack)

    def check_path(self, arm: str, waypoints: np.ndarray, q_from: np.ndarray | None = None,
                   T_obj: np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None,
                   others: dict[str, np.ndarray] | None = None, allow: np.ndarray | None = None,
                   object_margin: float = OBJECT_MARGIN_M, env_margin: float = ENV_MARGIN_M,
                   carry_radius_m: float = 0.0) -> Clearance:
        """Clearance check of the straight joint-space polyline ``q_from`` (default: the commanded
        joints) -> ``waypoints`` (K, 7), the path :meth:`run_joint_trajectory` follows.

        Each stretch is checked at configurations so close that no point of the arm (bound:
        :func:`~actnerf_lite.robot.arms.sweep_radii`, plus ``carry_radius_m`` for a held object)
        moves more than :data:`PATH_STEP_M` between two of them. ``T_obj`` is the object pose, or
        a function of the configuration (an object carried in the hand). A path may start inside
        the margins (an arm that the touch guard stopped) as long as it moves away: its slack must
        not shrink until it is clear. A path from a clear start whose last configuration is inside
        the margins is refused before the walk (the answer is the same, sooner: most refused flip
        approaches end inside them)."""
        arm = check_arm(arm)
        T_obj = self._believed_obj if T_obj is None else T_obj
        slack_at = self._slack_fn(arm, T_obj, others, allow, object_margin, env_margin)
        radii = self._radii[arm] + carry_radius_m
        q_prev = self._commanded[arm] if q_from is None else np.asarray(q_from, float)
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
        q_from = self._commanded[arm].copy() if q_from is None else np.asarray(q_from, float)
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
        if np.allclose(self._commanded[other], PARK):
            return JointPath(True, "ok", other, np.zeros((0, 7)))
        path = self.plan_joint_path(other, PARK, others={arm: self._commanded[arm]})
        if not path.ok:
            path.reason = f"cannot park the {other} arm: {path.reason}"
        return path

    # ----------------------------------------------------------------- execution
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
        way = {a: np.vstack([self._commanded[a], np.atleast_2d(np.asarray(q, float))]) for a, q in targets.items()}
        f0 = {a: self._fingers[a] for a in fingers}
        length = max([min_jerk_path(w, np.ones(1))[1] for w in way.values()] + [0.0])
        dur = max(0.3, 1.875 * length / peak_speed) if targets else 0.0
        dur = max(dur, 0.3 if fingers else 0.0)
        dt = self.model.opt.timestep
        n = int(np.ceil(dur / dt))
        s = (np.arange(1, n + 1) * dt) / max(dur, 1e-9)
        paths = {a: min_jerk_path(w, s)[0] for a, w in way.items()}
        n_settle = int(round(settle_s / dt))
        watch = _TouchWatch(self, allow_touch) if guard else None
        for i in range(n + n_settle):
            if i < n:
                for a, path in paths.items():
                    self._commanded[a] = path[i]
                for a, f in fingers.items():
                    self._fingers[a] = f0[a] + (f - f0[a]) * min(1.0, s[i])
                self._apply_ctrl()
            mujoco.mj_step(self.model, self.data)
            if self.on_step is not None:
                self.on_step(self.data)
            touch = watch.check() if watch is not None else ""
            if touch:
                self._hold(list(targets) + list(fingers))
                phase = "moving" if i < n else "settling"
                return Execution(False, f"touched the object while {phase}: {touch} within "
                                 f"{TOUCH_WATCH_M * 1000:.0f} mm; the arm stopped and holds its configuration",
                                 self.data.time - sim0)
        mujoco.mj_forward(self.model, self.data)
        return Execution(True, "ok", self.data.time - sim0)

    def _hold(self, arms: list[str], settle_s: float = 0.2) -> None:
        """Stop: command the measured joints of ``arms`` (fingers as they were commanded) and let
        the servos come to rest."""
        for a in dict.fromkeys(arms):
            self._commanded[a] = self.data.qpos[self.arms[a].qpos].copy()
        self._apply_ctrl()
        self.step(settle_s)
        mujoco.mj_forward(self.model, self.data)

    # ----------------------------------------------------------------- reachability
    def move_seconds(self, arm: str, q: np.ndarray) -> float:
        """Simulated seconds to bring ``arm`` to ``q``, parking the other arm first if needed."""
        t = min_jerk_duration(self._commanded[arm], q)
        other = other_arm(arm)
        if not np.allclose(self._commanded[other], PARK):
            t += min_jerk_duration(self._commanded[other], PARK)
        return t

    def reachable(self, poses_world: np.ndarray, arm: str = "either", max_ik: int = 0) -> np.ndarray:
        """Which camera poses (N, 4, 4) some arm (or the given one) can reach with the margins.

        Looks poses up in a precomputed map over the view shell around the object (cached under
        ``~/.cache/actnerf_lite``). Poses between reachable and unreachable cells, or that do not
        look at the object's centre, are settled by IK (from the seed postures, so the answer does
        not depend on where the arms are), the most doubtful first, for up to ``max_ik`` poses in
        all; the rest by the interpolated map. Deterministic. Poses inside/below the table are
        unreachable (False); NaN raises."""
        P = geo.check_finite_pose(poses_world, "poses_world").reshape(-1, 4, 4)
        arms = self._arm_list(arm)
        if int(max_ik) < 0:
            raise ValueError(f"max_ik must be a count >= 0, got {max_ik}")
        grid, maps = self.reach_map()
        pos = P[:, :3, 3]
        gaze_ok = geo.angle_between_deg(-P[:, :3, 2], grid.center - pos) < 5.0
        out = np.zeros(len(P), bool)
        valid = self.layout.above_table(pos)
        budget = int(max_ik)
        for a in arms:
            p = interpolate_map(grid, maps[a], pos)
            p[~gaze_ok] = np.nan
            sure = np.isfinite(p) & ((p == 0) | (p == 1))
            out |= valid & sure & (p == 1)
            todo = np.flatnonzero(valid & ~sure & ~out)
            todo = todo[np.argsort(np.abs(np.nan_to_num(p[todo], nan=0.5) - 0.5), kind="stable")]  # doubtful first
            for i in todo:
                if budget > 0:
                    budget -= 1
                    seeds = self.seed_postures(a, P[i, :3, 3])
                    out[i] = self._solve(a, P[i], seeds=seeds, give_up_m=MAP_GIVE_UP_M).ok
                else:
                    out[i] = np.isfinite(p[i]) and p[i] >= 0.5
        return out

    def reach_map(self) -> tuple[ReachGrid, dict[str, np.ndarray]]:
        """The reachability map (grid, {arm: bool (R, E, A)}), from the cache or computed once
        per layout and object size (~50 s on 2 busy cores; ~5 s with the coarser grid of ``ACTNERF_FAST=1``)."""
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
            path = os.path.join(cache_dir(), f"reach_{key}.npz")
            if os.path.exists(path):
                with np.load(path, allow_pickle=False) as f:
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
        T_obj = self.placement_pose()
        poses = grid.poses()
        ok = np.zeros(poses.shape[:3], bool)
        for i in range(poses.shape[0]):
            for j in range(poses.shape[1]):
                warm = None
                for k in range(poses.shape[2]):
                    T = poses[i, j, k]
                    if not self.layout.above_table(T[None, :3, 3])[0]:
                        continue
                    starts = self.seed_postures(arm, T[:3, 3])
                    res = self._solve(arm, T, seeds=starts if warm is None else [warm] + starts,
                                      give_up_m=MAP_GIVE_UP_M, T_obj=T_obj)
                    ok[i, j, k] = res.ok
                    warm = res.q if res.ok else None
        return ok

    # ----------------------------------------------------------------- Move
    def move(self, T_world_cam: np.ndarray, arm: str | None = None, roll_free: bool = True) -> MoveResult:
        """Put a wrist camera at ``T_world_cam``.

        Solves IK for the given arm (else both), and tries the solutions cheapest first (the
        shorter execution, parking the other arm included): the one whose park path and joint
        path both pass the clearance check is executed with the touch guard on. When none passes,
        nothing moves; when the guard stops the arm, the move fails with the reason ("touched the
        object ..."). Either way ``ok=False`` and the reason say why."""
        t0, sim0 = time.perf_counter(), self.data.time
        T = self.check_camera_pose(T_world_cam)
        results = [self._solve(a, T, roll_free) for a in self._arm_list(arm)]
        good = sorted((r for r in results if r.ok), key=lambda r: self.move_seconds(r.arm, r.q))
        if not good:
            res = min(results, key=lambda r: r.pos_err_m + 0.0025 * r.rot_err_deg)
            return MoveResult(False, res.reason, res.arm, None, res, 0.0, time.perf_counter() - t0)
        reasons = []
        for res in good:
            rolled = self._prefer_requested_roll(res, T) if roll_free else res
            for sol in [rolled] + ([res] if rolled is not res else []):
                park = self.plan_park(sol.arm)
                path = self.plan_joint_path(sol.arm, sol.q) if park.ok else park
                if not path.ok:
                    reasons.append(path.reason)
                    continue
                for p in (park, path):
                    run = self.run_path(p)
                    if not run.ok:
                        self.active_arm = None
                        return MoveResult(False, f"{p.arm} arm {run.reason}", sol.arm, None, sol,
                                          self.data.time - sim0, time.perf_counter() - t0)
                self.active_arm = sol.arm
                return MoveResult(True, "ok", sol.arm, self.reached_camera_pose(sol.arm), sol,
                                  self.data.time - sim0, time.perf_counter() - t0)
        return MoveResult(False, "; ".join(dict.fromkeys(reasons)), good[0].arm, None, good[0], 0.0,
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
        return full if full.ok else res

    # ----------------------------------------------------------------- Capture
    @property
    def renderer(self) -> SceneRenderer:
        """The offscreen renderer (created on first use)."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.model, self.intr.height, self.intr.width)
        return self._renderer

    def capture(self, arm: str | None = None) -> Capture:
        """Take an image with an arm's wrist camera (default: the arm that moved last).

        ``T_world_cam`` is the pose the camera reached (forward kinematics of the measured joints),
        the pose the image is rendered from; with ``pose_noise=True`` the image comes from that
        pose perturbed by 7 mm / 3 deg while the reached pose is still returned."""
        arm = check_arm(arm) if arm is not None else self.active_arm
        if arm is None:
            raise ValueError("no arm has moved to a view yet: call move(pose) first or pass arm='left'/'right'")
        mujoco.mj_forward(self.model, self.data)
        T_reached = site_pose(self.data, self.arms[arm].site)
        T_image = apply_pose_noise(T_reached, sample_pose_noise(self.rng)) if self.pose_noise else T_reached
        self._last_true_cam[arm] = T_image
        frame = self.renderer.render(self.data, T_image, self.intr.fovy_deg)
        mask = np.isin(frame.seg, self.object_geoms)
        return Capture(frame.rgb, frame.depth, frame.seg, mask, T_reached, self.intr, arm)

    def robot_pixels(self, cap: Capture) -> np.ndarray:
        """Where a capture shows one of the robots (either arm, hand or fingers), (H, W) bool: the
        pixels where the robot's model at the measured joints is the visible surface, read from the
        renderer's geom ids (:mod:`actnerf_lite.perception.occlusion` turns them into unknown pixels)."""
        return self._is_arm_geom[np.clip(cap.seg, 0, None)] & (cap.seg >= 0)

    # ----------------------------------------------------------------- Flip
    def flip(self, grasp=None):
        """Grasp the object (``flip.Grasp`` in the object frame; None = the default mid-height
        lateral grasp), lift, turn it over about the hand's approach axis, put it back, release,
        retreat. Returns a ``flip.FlipResult``; when no plan exists nothing moves (``ok=False``).
        The believed object pose is left as it was: pose recovery updates it
        (``FlipResult.T_world_obj_intended`` is its nominal start)."""
        from actnerf_lite.robot.flip import FlipPlanner  # the flip builds on this module, not the reverse

        if self._flipper is None:
            self._flipper = FlipPlanner(self)
        result = self._flipper.flip(grasp)
        self.active_arm = None
        return result

    def lift(self, grasp=None, hold_s: float = 2.0):
        """Grasp the object (``flip.Grasp`` in the object frame, horizontal in the world at the
        believed pose; None = the default lateral grasp for the face it rests on), lift it
        ``flip.LIFT_M``, hold ``hold_s`` seconds, put it back, open, retreat. Returns a
        ``flip.LiftResult`` judged on the true state (lifted by at least half the lift height
        and still in the hand at the end of the hold); when no plan exists nothing moves
        (``ok=False``, "no collision-free plan: ...")."""
        if self._flipper is None:
            from actnerf_lite.robot.flip import FlipPlanner

            self._flipper = FlipPlanner(self)
        result = self._flipper.lift(grasp, hold_s)
        self.active_arm = None
        return result

    def close(self) -> None:
        """Release the renderer's OpenGL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
