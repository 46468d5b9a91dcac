"""The runtime dual-Franka workcell: :class:`Workcell`, a thin front with Move, Capture, Flip and
reachability over the MuJoCo model and state it owns.

The scene (layout, Panda assets, MjSpec) is composed in :mod:`actnerf_lite.robot.scene`. The
workcell composes: the wrist IK (:mod:`~actnerf_lite.robot.ik`, ``wc.ik``), clearance checks and
joint paths (:mod:`~actnerf_lite.robot.paths`, ``wc.paths``), the servos with the guarded execution
(:mod:`~actnerf_lite.robot.motion`, ``wc.servos``), the reachability map
(:mod:`~actnerf_lite.robot.reach`), the wrist cameras (:mod:`~actnerf_lite.robot.capture`) and the
object on the table (:mod:`~actnerf_lite.robot.placement`). The flip is planned by
:mod:`actnerf_lite.robot.flip` from the public primitives of these (clearance checks, IK for a site,
checked joint paths, parking the other arm, guarded trajectories).

The robot's actions are :meth:`Workcell.move`, :meth:`Workcell.capture` and
:meth:`Workcell.flip`. The learner only ever sees what a robot knows: the camera pose reached
(forward kinematics of the measured joints), the commanded joints, and
:attr:`Workcell.believed_object_pose`; the true object pose lives behind
:class:`actnerf_lite.robot.truth.Truth`.

A move never disturbs the object: every joint path it executes is checked against the margins of
:mod:`~actnerf_lite.robot.paths` with the object at its believed pose, and while it runs the touch
guard of :mod:`~actnerf_lite.robot.motion` stops the arm before it pushes the true object.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import WorkcellConfig
from actnerf_lite.objects.render import SceneRenderer
from actnerf_lite.robot.arms import PARK, Execution, arm_list, site_pose
from actnerf_lite.robot.capture import Capture, WristCameras
from actnerf_lite.robot.collision import CellParts, CollisionChecker
from actnerf_lite.robot.ik import IKResult, WristIK, check_camera_pose
from actnerf_lite.robot.motion import TOUCH_WATCH_M, Servos
from actnerf_lite.robot.paths import ENV_MARGIN_M, OBJECT_MARGIN_M, PathPlanner
from actnerf_lite.robot.placement import TableObject
from actnerf_lite.robot.reach import ReachGrid, ReachMap
from actnerf_lite.robot.scene import CAMERA_FOVY_DEG, DEFAULT_LAYOUT, Layout, check_arm, compose_spec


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


class Workcell:
    """Two Pandas, a table and an object in MuJoCo; Move, Capture, Flip and reachability.

    ``model`` / ``data`` are the live MuJoCo model and state (for viewers). The true object pose
    must be read through :class:`actnerf_lite.robot.truth.Truth` only; the learner uses
    :attr:`believed_object_pose`, which only pose recovery updates
    (:meth:`set_believed_object_pose`). ``pose_noise=True`` renders every capture from the reached
    camera pose perturbed by 7 mm / 3 deg (robustness studies); the default renders from the
    reached pose itself. ``rng`` is the image-pose noise's stream (a run passes its own child of
    the run's SeedSequence).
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
        self.layout, self.obj, self.seed = layout, obj, seed
        self.object_name = getattr(obj, "name", object_name)
        self.spec = compose_spec(obj, layout, timestep=timestep)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        size = WorkcellConfig().image_size if image_size is None else int(image_size)
        if size < 8:
            raise ValueError(f"image_size must be at least 8 pixels, got {image_size}")
        self.intr = Intrinsics(size, size, CAMERA_FOVY_DEG)
        self.parts = CellParts.from_model(self.model)
        self.arms = self.parts.arms
        self.object_body, self.object_geoms = self.parts.object_body, self.parts.object_geoms
        checker = CollisionChecker(self.model, self.parts.arm_of_geom, self.object_geoms,
                                   detect_m=max(OBJECT_MARGIN_M, ENV_MARGIN_M, TOUCH_WATCH_M))
        self.servos = Servos(self.model, self.data, self.parts, checker)
        self.paths = PathPlanner(self.model, self.parts, checker, self.servos, lambda: self._believed_obj)
        self.ik = WristIK(layout, timestep, obj.extents, self.paths.clearance)
        self.cameras = WristCameras(self.model, self.data, self.parts, self.intr,
                                    rng if rng is not None else np.random.default_rng(seed), pose_noise)
        self.object = TableObject(obj, layout, self.model, self.data, self.parts, checker, self.servos)
        self.reach = ReachMap(obj, layout, self.object.placement_pose(), self.object.placement_yaw_deg,
                              self._solve, self.ik.seed_postures)
        self._flipper = None
        self.reset()

    @property
    def on_step(self) -> Callable[[mujoco.MjData], None] | None:
        """Called with ``data`` after every physics step (e.g. to record an episode for a replay)."""
        return self.servos.on_step

    @on_step.setter
    def on_step(self, fn: Callable[[mujoco.MjData], None] | None) -> None:
        self.servos.on_step = fn

    # ----------------------------------------------------------------- state
    def reset(self, yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """Arms parked with open hands, object upright at the table centre, settled.

        The object stands at its placement yaw (its narrower horizontal side toward the arms, so
        that the side grasp of the flip fits) plus ``yaw_deg``, shifted by ``offset_xy``. The
        believed object pose is set to the placement: it defines the object frame the learner
        works in."""
        mujoco.mj_resetData(self.model, self.data)
        self.servos.park_all()
        self.object.set_qpos(self.object.placement_pose(yaw_deg, offset_xy))
        self.servos.apply_ctrl()
        mujoco.mj_forward(self.model, self.data)
        self.step(0.3)
        self.active_arm: str | None = None
        self._believed_obj = self.object.true_pose()
        self.cameras.last_true_cam = {}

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
            "commanded": {a: q.copy() for a, q in self.servos.commanded.items()},
            "fingers": {a: float(f) for a, f in self.servos.fingers.items()},
            "believed_object_pose": self._believed_obj.copy(),
            "active_arm": self.active_arm,
            "rng": self.cameras.rng.bit_generator.state,
            "last_true_cam": {a: T.copy() for a, T in self.cameras.last_true_cam.items()},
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
        self.servos.commanded = {check_arm(a): np.array(q, float).reshape(7) for a, q in state["commanded"].items()}
        self.servos.fingers = {check_arm(a): float(f) for a, f in state["fingers"].items()}
        self._believed_obj = geo.check_finite_pose(state["believed_object_pose"], "believed_object_pose").copy()
        self.active_arm = state["active_arm"]
        self.cameras.rng.bit_generator.state = state["rng"]
        self.cameras.last_true_cam = {a: np.array(T, float) for a, T in state.get("last_true_cam", {}).items()}
        mujoco.mj_forward(self.model, self.data)

    def placement_pose(self, yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """``T_world_obj`` of the object standing upright at the table centre (before settling)."""
        return self.object.placement_pose(yaw_deg, offset_xy)

    def place_object(self, T_world_obj: np.ndarray, settle_s: float = 1.0, set_belief: bool = False,
                     max_settle_s: float = 4.0) -> np.ndarray:
        """Put the object at ``T_world_obj`` (its free joint, at rest), let it settle for
        ``settle_s`` simulated seconds (longer, up to ``max_settle_s``, while it still moves) and
        return its true resting pose (for the caller's evaluation: the robot does not know it).

        Like a person putting the object down: the believed pose is left as it was unless
        ``set_belief`` (then it is the resting pose: the "predetermined re-orientation by an
        external manipulator" of the ActiveNeRF protocol). :func:`~actnerf_lite.robot.placement.resting_pose`
        makes poses on each face. Raises ``ValueError`` for a pose inside the table, off the table
        or overlapping an arm (park the arms first: :meth:`reset`)."""
        rest = self.object.place(T_world_obj, settle_s, max_settle_s)
        if set_belief:
            self._believed_obj = rest.copy()
        return rest

    def withdraw(self, arm: str, max_settle_s: float = 4.0) -> Execution:
        """Park ``arm`` after the touch guard stopped it next to the object (e.g. a flip whose
        retreat met the object as it fell over), then let the object come to rest (at most
        ``max_settle_s`` simulated seconds). Where the object is, nobody knows yet (the pose
        recovery comes after), so the path is checked against the table and the other arm only,
        and the touch guard watches the true object: the arm stops if it comes any closer to it.
        Not ok, with the reason, when no such path exists or the guard stopped it again."""
        arm = check_arm(arm)
        path = self.paths.plan_joint_path(arm, PARK, allow=np.concatenate([self.arms[arm].geoms, self.object_geoms]))
        if not path.ok:
            return Execution(False, f"cannot withdraw the {arm} arm: {path.reason}", 0.0)
        sim0 = self.data.time
        run = self.servos.run_path(path)
        waited = 0.0
        while waited < max_settle_s - 1e-9 and not self.object.at_rest():
            self.step(0.25)
            waited += 0.25
        return Execution(run.ok, run.reason, self.data.time - sim0)

    @property
    def believed_object_pose(self) -> np.ndarray:
        """``T_world_obj`` as the robot believes it (a copy)."""
        return self._believed_obj.copy()

    def set_believed_object_pose(self, T_world_obj: np.ndarray) -> None:
        """Update the belief (pose recovery calls this after a flip)."""
        self._believed_obj = geo.check_finite_pose(T_world_obj, "T_world_obj").copy()

    def commanded_q(self, arm: str) -> np.ndarray:
        """The arm's commanded joint angles (what the robot believes its joints are at)."""
        return self.servos.commanded[check_arm(arm)].copy()

    def finger_command(self, arm: str) -> float:
        """The commanded opening of each finger of ``arm`` (m; 0.04 open, 0 closed)."""
        return float(self.servos.fingers[check_arm(arm)])

    def camera_pose(self, arm: str) -> np.ndarray:
        """Believed wrist-camera pose of an arm (forward kinematics of the commanded joints)."""
        return self.ik.fk(arm, self.servos.commanded[arm])

    def reached_camera_pose(self, arm: str) -> np.ndarray:
        """The wrist-camera pose reached now: forward kinematics of the measured joints (the camera
        site in the full model), what a robot reads from its joint encoders."""
        mujoco.mj_kinematics(self.model, self.data)
        return site_pose(self.data, self.arms[check_arm(arm)].site)

    def step(self, seconds: float) -> None:
        """Advance the physics with the current servo targets."""
        self.servos.step(seconds)

    # ----------------------------------------------------------------- IK and reachability
    def solve_ik(self, arm: str, T_world_cam: np.ndarray, roll_free: bool = True) -> IKResult:
        """Joint angles that put ``arm``'s wrist camera at ``T_world_cam`` (roll about the optical
        axis left free by default), clear of the object at its believed pose, the table and the
        parked other arm by the safety margins. Unreachable poses give ``ok=False`` and a reason;
        never raises for them."""
        check_arm(arm)
        T = check_camera_pose(T_world_cam, self.layout)
        return self._solve(arm, T, roll_free)

    def _solve(self, arm: str, T: np.ndarray, roll_free: bool = True, seeds: list[np.ndarray] | None = None,
               give_up_m: float = np.inf, T_obj: np.ndarray | None = None) -> IKResult:
        """:meth:`WristIK.solve` from the arm's commanded joints, the object at ``T_obj`` (default: believed)."""
        T_obj = self._believed_obj if T_obj is None else T_obj
        return self.ik.solve(arm, T, T_obj, self.servos.commanded[arm], roll_free, seeds, give_up_m)

    def reachable(self, poses_world: np.ndarray, arm: str = "either", max_ik: int = 0) -> np.ndarray:
        """Which camera poses (N, 4, 4) some arm (or the given one) can reach with the margins:
        :meth:`ReachMap.reachable`, with up to ``max_ik`` doubtful poses settled by IK."""
        return self.reach.reachable(poses_world, arm, max_ik)

    def reach_map(self) -> tuple[ReachGrid, dict[str, np.ndarray]]:
        """The reachability map (grid, {arm: bool (R, E, A)}): :meth:`ReachMap.maps`."""
        return self.reach.maps()

    # ----------------------------------------------------------------- Move
    def move(self, T_world_cam: np.ndarray, arm: str | None = None, roll_free: bool = True) -> MoveResult:
        """Put a wrist camera at ``T_world_cam``.

        Solves IK for the given arm (else both), and tries the solutions cheapest first (the
        shorter execution, parking the other arm included): the one whose park path and joint
        path both pass the clearance check is executed with the touch guard on. When none passes,
        nothing moves; when the guard stops the arm, the move fails with the reason ("touched the
        object ..."). Either way ``ok=False`` and the reason say why."""
        t0, sim0 = time.perf_counter(), self.data.time
        T = check_camera_pose(T_world_cam, self.layout)
        results = [self._solve(a, T, roll_free) for a in arm_list(arm)]
        good = sorted((r for r in results if r.ok), key=lambda r: self.servos.move_seconds(r.arm, r.q))
        if not good:
            res = min(results, key=lambda r: r.pos_err_m + 0.0025 * r.rot_err_deg)
            return MoveResult(False, res.reason, res.arm, None, res, 0.0, time.perf_counter() - t0)
        reasons = []
        for res in good:
            rolled = (self.ik.prefer_requested_roll(res, T, self._believed_obj, self.servos.commanded[res.arm])
                      if roll_free else res)
            for sol in [rolled] + ([res] if rolled is not res else []):
                park = self.paths.plan_park(sol.arm)
                path = self.paths.plan_joint_path(sol.arm, sol.q) if park.ok else park
                if not path.ok:
                    reasons.append(path.reason)
                    continue
                for p in (park, path):
                    run = self.servos.run_path(p)
                    if not run.ok:
                        self.active_arm = None
                        return MoveResult(False, f"{p.arm} arm {run.reason}", sol.arm, None, sol,
                                          self.data.time - sim0, time.perf_counter() - t0)
                self.active_arm = sol.arm
                return MoveResult(True, "ok", sol.arm, self.reached_camera_pose(sol.arm), sol,
                                  self.data.time - sim0, time.perf_counter() - t0)
        return MoveResult(False, "; ".join(dict.fromkeys(reasons)), good[0].arm, None, good[0], 0.0,
                          time.perf_counter() - t0)

    # ----------------------------------------------------------------- Capture
    @property
    def renderer(self) -> SceneRenderer:
        """The offscreen renderer (created on first use)."""
        return self.cameras.renderer

    def capture(self, arm: str | None = None) -> Capture:
        """Take an image with an arm's wrist camera (default: the arm that moved last).

        ``T_world_cam`` is the pose the camera reached (forward kinematics of the measured joints),
        the pose the image is rendered from; with ``pose_noise=True`` the image comes from that
        pose perturbed by 7 mm / 3 deg while the reached pose is still returned."""
        arm = check_arm(arm) if arm is not None else self.active_arm
        if arm is None:
            raise ValueError("no arm has moved to a view yet: call move(pose) first or pass arm='left'/'right'")
        return self.cameras.capture(arm)

    def robot_pixels(self, cap: Capture) -> np.ndarray:
        """Where a capture shows one of the robots, (H, W) bool: :meth:`WristCameras.robot_pixels`."""
        return self.cameras.robot_pixels(cap)

    # ----------------------------------------------------------------- Flip
    def flip(self, grasp=None):
        """Grasp the object (``flip.Grasp`` in the object frame; None = the default mid-height
        lateral grasp), lift, turn it over about the hand's approach axis, put it back, release,
        retreat. Returns a ``flip.FlipResult``; when no plan exists nothing moves (``ok=False``).
        The believed object pose is left as it was: pose recovery updates it
        (``FlipResult.T_world_obj_intended`` is its nominal start)."""
        result = self._flip_planner().flip(grasp)
        self.active_arm = None
        return result

    def lift(self, grasp=None, hold_s: float = 2.0):
        """Grasp the object (``flip.Grasp`` in the object frame, horizontal in the world at the
        believed pose; None = the default lateral grasp for the face it rests on), lift it
        ``flip.LIFT_M``, hold ``hold_s`` seconds, put it back, open, retreat. Returns a
        ``flip.LiftResult`` judged on the true state (lifted by at least half the lift height
        and still in the hand at the end of the hold); when no plan exists nothing moves
        (``ok=False``, "no collision-free plan: ...")."""
        result = self._flip_planner().lift(grasp, hold_s)
        self.active_arm = None
        return result

    def _flip_planner(self):
        if self._flipper is None:
            from actnerf_lite.robot.flip import FlipPlanner  # the flip builds on this module, not the reverse

            self._flipper = FlipPlanner(self)
        return self._flipper

    def close(self) -> None:
        """Release the renderer's OpenGL context."""
        self.cameras.close()
