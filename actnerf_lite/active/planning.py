"""Next-best action (paper IV-B): minimise ``L(a) = lambda Gamma(a) - U(p)`` over Move and Flip.

* ``Gamma`` (eq. 8) for a Move, measured from the current camera of the arm on the candidate's side
  of the table: ``alpha_1 (1 - <q1, q2>^2) + alpha_2 ||r1 - r2||`` with the authors' alpha
  (:func:`move_cost`); a Flip adds ``alpha_3`` (``PlannerConfig.flip_cost``).
* ``U`` is the ensemble's uncertainty of the pose (eq. 5; RGB variance by default), divided by the
  model's mean over poses on a sphere (:func:`actnerf_lite.nerf.uncertainty.normaliser`), scored at low
  resolution.
* Bi-level search (:func:`search_branch`): ``n`` camera positions in the shell 0.8 r0..1.2 r0
  around the object looking at its centre; drop those no arm reaches and those that put the
  object near the image border; keep a sparse, diverse top-k (>= 40 degrees apart seen from the
  object) ranked by loss; refine each locally; the lowest loss wins.
* Flip branch: the same search around the object as it will lie after the flip that would be
  executed: ``RobotState.flip_pose``, the believed post-flip object pose of the chosen grasp (the
  flip planner's intended pose; the paper's "object frame rotated 180 degrees about a horizontal
  axis through its centre" is the special case of a grasp at the centre). Candidates are sampled
  around the post-flip centre, scored in the post-flip object frame, and pay ``alpha_3``.
  Searched only when the configuration allows flips and the state offers a flip pose.

Local refinement (:func:`refine_pattern`, the default) is a derivative-free compass search on a
5-DoF look-at parametrisation (azimuth, elevation and distance of the eye, and a 2-D shift of the
gaze target). :func:`refine_gradient` is the authors' variant (Adam on a 6-DoF pose increment
through the differentiable renderer); ``benchmarks/timings/bench_planner.py`` measures both, and the
default is the one that lowered the loss more often.

Every :class:`Action` carries best-first fallbacks (``alternatives_obj``) for when the chosen pose
turns out unreachable. The planner touches the model only through ``render`` / ``render_rays``
(so any learner with those works) and the robot only through :class:`RobotState` (a reachability
function and the arms' camera poses), so it runs without MuJoCo.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from actnerf_lite.cameras import Intrinsics, rays_from_pose_tensor, rays_from_poses
from actnerf_lite.configs import REFINEMENTS, PlannerConfig
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.geometry import (
    angle_between_deg,
    check_finite_pose,
    fibonacci_sphere,
    invert,
    look_at,
    quat_distance,
    quat_wxyz_from_matrix,
    sample_shell,
)
from actnerf_lite.lie import pose_increment
from actnerf_lite.nerf import uncertainty as unc

#: Eq. (8) weights as in the authors' code: Gamma = 0.5 (q_dist + 7 t_dist) / 8.
ALPHA_1: float = 0.0625
ALPHA_2: float = 0.4375
#: alpha_3, the cost of a Flip, as :class:`PlannerConfig` states it (for policies without a config).
FLIP_COST: float = PlannerConfig.flip_cost
#: Smallest shell radius r0 (metres).
MIN_SHELL_RADIUS: float = 0.35


# ---------------------------------------------------------------------------------- costs
def move_costs(T_from_cam: np.ndarray, T_to_cam: np.ndarray, alpha_1: float = ALPHA_1,
               alpha_2: float = ALPHA_2) -> np.ndarray:
    """Eq. (8) for one start pose (4, 4) and many targets (N, 4, 4) (or one), shape (N,)."""
    A = check_finite_pose(T_from_cam, "T_from_cam")
    B = check_finite_pose(T_to_cam, "T_to_cam").reshape(-1, 4, 4)
    qd = quat_distance(quat_wxyz_from_matrix(A[:3, :3])[None], quat_wxyz_from_matrix(B[:, :3, :3]))
    return alpha_1 * qd + alpha_2 * np.linalg.norm(B[:, :3, 3] - A[:3, 3], axis=1)


def move_cost(T_from_cam: np.ndarray, T_to_cam: np.ndarray, alpha_1: float = ALPHA_1,
              alpha_2: float = ALPHA_2) -> float:
    """Move cost of eq. (8): ``alpha_1 (1 - <q1, q2>^2) + alpha_2 ||r1 - r2||`` (metres)."""
    return float(move_costs(T_from_cam, T_to_cam, alpha_1, alpha_2)[0])


def within_budget(spent: float, planned: float, budget: float | None) -> bool:
    """Whether an action of cost ``planned`` (its Gamma, eq. 8: the move, plus alpha_3 for a Flip)
    still fits a run that has spent ``spent`` of ``budget`` (None: no budget; paper V-C). A run stops
    BEFORE the first action that does not fit; one that lands exactly on the budget fits."""
    return budget is None or spent + planned <= budget + 1e-12


# ---------------------------------------------------------------------------------- robot
@dataclass
class RobotState:
    """What the planner needs to know about the robot (believed quantities only).

    ``T_world_obj``: the believed object pose; ``arm_cameras``: each arm's current camera-to-world
    pose; ``reachable``: camera-to-world poses (N, 4, 4) -> bool (N,) (some arm reaches it);
    ``arm_bases``: each arm's base position (decides the arm on a pose's side of the table; None:
    the arm whose camera is nearest); ``verify``: an optional exact check of one pose (4, 4) ->
    bool (e.g. IK), applied to a branch's refined candidates best first, when ``reachable`` is a
    fast approximation; ``flip_pose``: the believed ``T_world_obj`` after the flip of the grasp a
    flip would execute (None: no flip is possible now); ``floor_z``: a world height at and under
    which the model's surface is not the object (the table top, given when the captures are trained
    unsegmented and the model holds the table; None: the whole surface is the object).
    """

    T_world_obj: np.ndarray
    arm_cameras: dict[str, np.ndarray]
    reachable: Callable[[np.ndarray], np.ndarray]
    arm_bases: dict[str, np.ndarray] | None = None
    verify: Callable[[np.ndarray], bool] | None = None
    flip_pose: np.ndarray | None = None
    floor_z: float | None = None

    def __post_init__(self) -> None:
        self.T_world_obj = _rigid(self.T_world_obj, "T_world_obj")
        if self.flip_pose is not None:
            self.flip_pose = _rigid(self.flip_pose, "flip_pose")
        if not self.arm_cameras:
            raise ValueError("RobotState needs the camera pose of at least one arm")
        self.arm_cameras = {a: check_finite_pose(T, f"camera of arm {a!r}").copy()
                            for a, T in self.arm_cameras.items()}

    @classmethod
    def from_workcell(cls, workcell, flip_pose: np.ndarray | None = None, max_ik: int = 0,
                      floor: bool = False) -> "RobotState":
        """The state of a :class:`actnerf_lite.robot.workcell.Workcell` (believed poses only).

        Bulk queries use the workcell's reachability map (``max_ik`` IK solves per query for poses
        the map cannot settle; 0, the default, keeps the planner deterministic and fast); the
        chosen pose of each branch is then verified by IK with either arm. ``flip_pose``: see the
        class docstring (the loop computes it from the grasp it would flip). ``floor``: give the
        table top as ``floor_z`` (for a model of unsegmented captures).
        """
        from actnerf_lite.robot.scene import ARM_NAMES

        def verify(T: np.ndarray) -> bool:
            return any(workcell.solve_ik(a, T).ok for a in ARM_NAMES)

        return cls(T_world_obj=workcell.believed_object_pose,
                   arm_cameras={a: workcell.camera_pose(a) for a in ARM_NAMES},
                   reachable=lambda P: np.asarray(workcell.reachable(P, max_ik=max_ik), bool),
                   arm_bases={a: workcell.layout.base_pose(a)[:3, 3] for a in ARM_NAMES},
                   verify=verify, flip_pose=flip_pose,
                   floor_z=workcell.layout.table_top_z if floor else None)

    @property
    def arms(self) -> list[str]:
        return list(self.arm_cameras)

    def arm_for(self, T_world_cam: np.ndarray) -> list[str]:
        """For each camera pose (N, 4, 4), the arm on its side of the table."""
        arms = self.arms
        ref = self.arm_bases or {a: T[:3, 3] for a, T in self.arm_cameras.items()}
        P = np.asarray(T_world_cam).reshape(-1, 4, 4)[:, :3, 3]
        d = np.stack([np.linalg.norm(P - np.asarray(ref[a])[None], axis=1) for a in arms], 1)
        return [arms[i] for i in d.argmin(1)]

    def check_reachable(self, T_world_cam: np.ndarray) -> np.ndarray:
        """Call the reachability function and check its answer's shape."""
        P = np.asarray(T_world_cam).reshape(-1, 4, 4)
        ok = np.asarray(self.reachable(P), dtype=bool).reshape(-1)
        if ok.shape != (len(P),):
            raise ValueError(f"reachable() returned {ok.shape} for {len(P)} poses; it must return (N,) bools")
        return ok


def _rigid(T: np.ndarray, what: str) -> np.ndarray:
    """A finite 4x4 rigid pose (copy), else ``ValueError``."""
    T = check_finite_pose(T, what)
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be one 4x4 pose, got shape {T.shape}")
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise ValueError(f"{what} is not a rigid pose (its rotation block is not a rotation matrix)")
    return T.copy()


def shell_radius(dataset=None, minimum: float = MIN_SHELL_RADIUS) -> float:
    """r0 = max(mean camera-object distance of the dataset's views, ``minimum``)."""
    if dataset is None:
        return minimum
    if len(dataset) == 0:
        raise ValueError("the dataset is empty: the planner needs at least one captured view "
                         "(its camera distance sets the candidate shell)")
    return max(float(np.linalg.norm(dataset.poses[:, :3, 3], axis=1).mean()), minimum)


# ---------------------------------------------------------------------------------- results
@dataclass
class BranchResult:
    """One branch's search ("move": the object stays; "flip": the object at the post-flip pose)."""

    name: str
    T_obj_cam: np.ndarray
    T_world_cam: np.ndarray
    arm: str
    U: float
    Gamma: float
    L: float
    counts: dict[str, int]
    T_world_obj: np.ndarray  # the object pose this branch sees the world through
    candidates_obj: np.ndarray  # (S, 4, 4) scored candidates, object frame of this branch
    candidates_world: np.ndarray  # (S, 4, 4)
    values: np.ndarray  # (S,) normalised uncertainty
    losses: np.ndarray  # (S,)
    diverse: np.ndarray  # indices into the scored candidates
    start_losses: np.ndarray  # (k,) loss of each diverse candidate before refinement
    refined_losses: np.ndarray  # (k,) after
    traces: list[list[float]]  # best loss after each refinement iteration, per diverse candidate
    refined_world: np.ndarray  # (k, 4, 4)
    alternatives_obj: np.ndarray  # (K, 4, 4) fallbacks, best first (see Action)
    alternatives_world: np.ndarray  # (K, 4, 4)


@dataclass
class Action:
    """The chosen action and its breakdown (for display, logs and the loop).

    ``kind``: "move" or "flip". ``T_obj_cam`` is the chosen camera pose in the object's frame
    AFTER the action (after the flip, for a flip: what the dataset will store), ``T_world_cam`` the
    pose the arm moves to; ``below_centre``: the camera is below the object's centre in that frame
    (it sees what top views never see). ``T_world_obj_after``: the believed object pose after a
    flip (None for a move). ``alternatives_obj`` (K, 4, 4): fallback camera poses in the same frame
    as ``T_obj_cam``, best first (the loop tries them when the chosen pose turns out unreachable;
    in the world they are ``T_world_obj_after`` (or, for a move, the believed pose) times them).
    """

    kind: str
    arm: str
    T_obj_cam: np.ndarray
    T_world_cam: np.ndarray
    U: float
    Gamma: float
    L: float
    below_centre: bool
    counts: dict[str, int]
    seconds: float
    lam: float = 1.0
    normaliser: float = float("nan")
    r0: float = float("nan")
    T_world_obj_after: np.ndarray | None = None
    alternatives_obj: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    branches: dict[str, BranchResult] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def candidates(self) -> np.ndarray:
        """Object-frame poses of the scored Move candidates (for display)."""
        b = self.branches.get("move")
        return b.candidates_obj if b is not None else np.zeros((0, 4, 4))

    @property
    def values(self) -> np.ndarray:
        """Normalised uncertainty of :attr:`candidates`."""
        b = self.branches.get("move")
        return b.values if b is not None else np.zeros(0)

    def summary(self) -> dict:
        """A flat, JSON-friendly summary."""
        out = {"kind": self.kind, "arm": self.arm, "below_centre": bool(self.below_centre),
               "U": self.U, "Gamma": self.Gamma, "L": self.L, "seconds": self.seconds,
               "lam": self.lam, "r0": self.r0, "alternatives": len(self.alternatives_obj),
               "camera_obj_xyz": np.round(self.T_obj_cam[:3, 3], 4).tolist(),
               "camera_world_xyz": np.round(self.T_world_cam[:3, 3], 4).tolist()}
        for name, b in self.branches.items():
            out[f"{name}_L"] = b.L
            for key, value in b.counts.items():
                out[f"{name}_{key}"] = value
        return out


# ---------------------------------------------------------------------------------- pieces
def sample_candidates(state: RobotState, r0: float, n: int, rng: np.random.Generator,
                      shell: tuple[float, float] = PlannerConfig.shell,
                      centre: np.ndarray | None = None) -> np.ndarray:
    """``n`` camera-to-world poses in the shell from ``shell[0]·r0`` to ``shell[1]·r0`` around ``centre``
    (default: the believed object's centre), uniform in direction and volume, each looking at the
    centre, (n, 4, 4)."""
    if n < 1:
        raise ValueError(f"n_candidates must be >= 1, got {n}")
    c = state.T_world_obj[:3, 3] if centre is None else np.asarray(centre, float)
    eyes = sample_shell(n, shell[0] * r0, shell[1] * r0, rng, center=c)
    return look_at(eyes, c)


#: With a floor (:attr:`RobotState.floor_z`), the model's surface this close above it (m) is taken for the floor too.
FLOOR_CLEARANCE_M = 0.005


@torch.no_grad()
def object_points(ensemble, max_points: int = 400, image_size: int = 24, n_views: int = 14,
                  state: "RobotState | None" = None) -> np.ndarray:
    """Object-frame surface points of the model (its idea of the object's extent), at most
    ``max_points`` of them (P, 3): the mean-depth surface (mean opacity > 0.5) seen from
    ``n_views`` cameras spread on a sphere framing the model's cube, less what lies at or under
    ``state.floor_z`` (within :data:`FLOOR_CLEARANCE_M`) at the believed pose when the state gives a
    floor. Uses only ``render``; the object's centre (1, 3) when nothing is left."""
    radius = unc.default_radius(ensemble)
    poses = look_at(fibonacci_sphere(n_views, radius))
    fovy = 2.0 * np.degrees(np.arcsin(min(0.99, np.sqrt(3.0) * ensemble.half_size / radius)))
    intr = Intrinsics(image_size, image_size, fovy)
    r = ensemble.render(poses, intr)
    opacity = r.opacity.mean(0).cpu().numpy()
    depth = r.depth.mean(0).cpu().numpy()
    keep = opacity > 0.5
    if not keep.any():
        return np.zeros((1, 3))
    o, d = rays_from_poses(poses, intr)
    pts = o.numpy()[keep] + d.numpy()[keep] * (depth[keep] / opacity[keep])[:, None]
    if state is not None and state.floor_z is not None:
        R, t = state.T_world_obj[:3, :3], state.T_world_obj[:3, 3]
        pts = pts[(pts @ R.T + t)[:, 2] > state.floor_z + FLOOR_CLEARANCE_M]
        if len(pts) == 0:
            return np.zeros((1, 3))
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
    return pts.astype(float)


def in_frame(T_obj_cam: np.ndarray, points_obj: np.ndarray, intr: Intrinsics, margin: float) -> np.ndarray:
    """Whether every object point projects inside the image with ``margin`` (share of the width)
    to spare, for each camera-to-object pose (N, 4, 4)."""
    T = invert(np.asarray(T_obj_cam, float).reshape(-1, 4, 4))  # object -> camera
    p = np.einsum("nij,pj->npi", T[:, :3, :3], np.asarray(points_obj, float)) + T[:, None, :3, 3]
    z = -p[..., 2]
    front = (z > 1e-6).all(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.focal * p[..., 0] / z + intr.width / 2
        v = -intr.focal * p[..., 1] / z + intr.height / 2
    m = margin * intr.width
    return (front & (u.min(1) >= m) & (u.max(1) <= intr.width - m)
            & (v.min(1) >= m) & (v.max(1) <= intr.height - m))


def diverse_top_k(directions: np.ndarray, order: np.ndarray, k: int, min_sep_deg: float) -> np.ndarray:
    """Greedy sparse subset: walk ``order`` (best first) and keep a candidate when its direction
    (from the object, (N, 3)) is at least ``min_sep_deg`` from every kept one; at most ``k``."""
    kept: list[int] = []
    for i in order:
        if all(angle_between_deg(directions[i], directions[j]) >= min_sep_deg for j in kept):
            kept.append(int(i))
            if len(kept) == k:
                break
    return np.asarray(kept, int)


class BranchObjective:
    """The loss ``lambda Gamma - U / norm`` of camera-to-world poses for one branch.

    ``T_world_obj`` is the object pose the branch sees (the believed pose for Move, the post-flip
    pose for Flip); ``extra_cost`` is added to Gamma (alpha_3 for Flip).
    """

    def __init__(self, ensemble, state: RobotState, intr: Intrinsics, norm: float, T_world_obj: np.ndarray,
                 extra_cost: float, cfg: PlannerConfig, alpha: tuple[float, float] = (ALPHA_1, ALPHA_2)) -> None:
        self.ensemble, self.state, self.intr, self.norm = ensemble, state, intr, norm
        self.T_world_obj = np.asarray(T_world_obj, float)
        self.to_obj = invert(self.T_world_obj)  # world -> branch object frame
        self.extra_cost, self.cfg, self.alpha = extra_cost, cfg, alpha
        self.lam = cfg.lam
        self.evaluations = 0

    @property
    def centre(self) -> np.ndarray:
        return self.T_world_obj[:3, 3]

    def obj_poses(self, T_world: np.ndarray) -> np.ndarray:
        return self.to_obj[None] @ np.asarray(T_world).reshape(-1, 4, 4)

    def world_poses(self, T_obj: np.ndarray) -> np.ndarray:
        return self.T_world_obj[None] @ np.asarray(T_obj).reshape(-1, 4, 4)

    def costs(self, T_world: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Gamma (N,) from the camera of the arm on each pose's side, and those arms."""
        arms = np.array(self.state.arm_for(T_world))
        g = np.zeros(len(T_world))
        for a in set(arms.tolist()):
            g[arms == a] = move_costs(self.state.arm_cameras[a], T_world[arms == a], *self.alpha)
        return g + self.extra_cost, arms.tolist()

    def __call__(self, T_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L, U normalised, Gamma), each (N,)."""
        T_world = np.asarray(T_world).reshape(-1, 4, 4)
        self.evaluations += len(T_world)
        U = unc.pose_uncertainty(self.ensemble, self.obj_poses(T_world), self.intr, self.cfg.measure,
                                 n_samples=self.cfg.score_samples).scores / self.norm
        G, _ = self.costs(T_world)
        return self.lam * G - U, U, G

    def usable(self, T_world: np.ndarray, points_obj: np.ndarray) -> np.ndarray:
        """Reachable by some arm and keeping the object off the image border, (N,) bool."""
        return (self.state.check_reachable(T_world)
                & in_frame(self.obj_poses(T_world), points_obj, self.intr, self.cfg.border_margin))


# ---------------------------------------------------------------------------------- refinement
def _lookat_params(T_world: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(azimuth, elevation, distance, 0, 0) of camera positions (B, 4, 4) around ``centre``, (B, 5)."""
    d = np.asarray(T_world).reshape(-1, 4, 4)[:, :3, 3] - centre
    r = np.linalg.norm(d, axis=1)
    return np.stack([np.arctan2(d[:, 1], d[:, 0]), np.arcsin(np.clip(d[:, 2] / r, -1, 1)), r,
                     np.zeros_like(r), np.zeros_like(r)], 1)


def _lookat_poses(p: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Camera-to-world poses (B, 4, 4) of 5-DoF look-at parameters (B, 5) (see :func:`refine_pattern`)."""
    az, el, r, du, dv = np.asarray(p, float).T
    dirn = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    right = np.stack([-np.sin(az), np.cos(az), np.zeros_like(az)], 1)
    up = np.cross(dirn, right)
    return look_at(centre + r[:, None] * dirn, centre + du[:, None] * right + dv[:, None] * up)


def refine_pattern(objective: BranchObjective, T_world: np.ndarray, start_losses: np.ndarray,
                   points_obj: np.ndarray, r_bounds: tuple[float, float], iters: int, keep: int | None = None,
                   keep_after: int = 0,
                   steps: tuple[float, ...] = (np.radians(8.0), np.radians(8.0), 0.03, 0.01, 0.01),
                   ) -> tuple[np.ndarray, np.ndarray, list[list[float]]]:
    """Compass search from each start pose (B, 4, 4) on (azimuth, elevation, distance of the eye,
    gaze shift right, up), all starts in lockstep.

    Each iteration takes the 10 neighbours (+-step along each parameter) of every start, scores
    those that are reachable, in the shell ``r_bounds`` and keep the object off the image border
    in one batch; a start moves to its best neighbour if that lowers its loss, else halves its
    steps. From iteration ``keep_after`` on, only the ``keep`` starts with the lowest losses so far
    go on (None: all): only the best can win, and the others' later steps rarely change the pick.
    Returns the poses (B, 4, 4), their losses (B,) and per start the best loss after each
    iteration (the trace, beginning with ``start_losses``).
    """
    centre = objective.centre
    T0 = np.asarray(T_world).reshape(-1, 4, 4)
    B = len(T0)
    p = _lookat_params(T0, centre)
    best_T, best_L = T0.copy(), np.asarray(start_losses, float).copy()
    traces = [[float(x)] for x in best_L]
    step = np.tile(np.asarray(steps, float), (B, 1))
    eye = np.eye(5)
    for it in range(iters):
        active = np.arange(B)
        if keep is not None and it >= keep_after:
            active = np.argsort(best_L, kind="stable")[:keep]
        cand = p[active, None, :] + np.concatenate([eye, -eye])[None] * step[active, None, :]  # (A, 10, 5)
        cand[..., 1] = np.clip(cand[..., 1], -np.radians(89.0), np.radians(89.0))
        cand[..., 2] = np.clip(cand[..., 2], *r_bounds)
        poses = _lookat_poses(cand.reshape(-1, 5), centre)
        ok = objective.usable(poses, points_obj)
        L = np.full(len(poses), np.inf)
        if ok.any():  # render only the neighbours that could be chosen
            L[ok] = objective(poses[ok])[0]
        L = L.reshape(len(active), 10)
        j = L.argmin(1)
        for a, b in enumerate(active):
            if L[a, j[a]] < best_L[b] - 1e-12:
                p[b], best_T[b], best_L[b] = cand[a, j[a]], poses[a * 10 + j[a]], L[a, j[a]]
            else:
                step[b] *= 0.5
        for b in range(B):
            traces[b].append(float(best_L[b]))
    return best_T, best_L, traces


def refine_gradient(objective: BranchObjective, T_world: np.ndarray, points_obj: np.ndarray,
                    r_bounds: tuple[float, float], steps: int = 60, patience: int = 12,
                    lr: float = 3e-3) -> tuple[np.ndarray, np.ndarray, list[list[float]]]:
    """The authors' refinement: Adam on a 6-DoF increment ``T = T0 exp(xi)`` of each start pose
    (B, 4, 4), the loss differentiated through the volume renderer; at most ``steps`` steps, each
    candidate stops after ``patience`` steps without improvement or when its camera leaves the
    shell ``r_bounds`` (distance to the object's centre). The best pose of each is kept if it is
    reachable and keeps the object in frame (else its start). Returns poses (B, 4, 4), losses
    (B,) re-scored like every candidate, and the per-step traces."""
    ens, intr, cfg = objective.ensemble, objective.intr, objective.cfg
    T0 = np.asarray(T_world).reshape(-1, 4, 4)
    B = len(T0)
    arms = objective.state.arm_for(T0)
    cams = torch.as_tensor(np.stack([objective.state.arm_cameras[a] for a in arms]), dtype=torch.float32)
    T0_obj = torch.as_tensor(objective.obj_poses(T0), dtype=torch.float32)
    to_world = torch.as_tensor(objective.T_world_obj, dtype=torch.float32)
    xi = torch.zeros(B, 6, requires_grad=True)
    opt = torch.optim.Adam([xi], lr=lr)
    a1, a2 = objective.alpha
    best = np.full(B, np.inf)
    best_xi = np.zeros((B, 6))
    stale = np.zeros(B, int)
    traces: list[list[float]] = [[] for _ in range(B)]
    for _ in range(steps):
        T_obj = T0_obj @ pose_increment(xi)
        o, d = rays_from_pose_tensor(T_obj, intr)
        out = ens.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), cfg.score_samples)
        rgb = out.rgb.view(out.rgb.shape[0], B, -1, 3)
        U = ((rgb - rgb.mean(0, keepdim=True)) ** 2).sum(-1).mean(0).sum(-1) / objective.norm
        T_w = to_world @ T_obj
        tr = (cams[:, :3, :3] * T_w[:, :3, :3]).sum((-1, -2))  # trace(R1^T R2)
        qd = 1.0 - (1.0 + tr) / 4.0  # 1 - <q1, q2>^2
        G = a1 * qd + a2 * torch.linalg.norm(T_w[:, :3, 3] - cams[:, :3, 3], dim=-1) + objective.extra_cost
        L = objective.lam * G - U
        Ln = L.detach().numpy().astype(float)
        dist = T_obj[:, :3, 3].detach().norm(dim=-1).numpy()
        out_of_shell = (dist < r_bounds[0]) | (dist > r_bounds[1])
        for b in range(B):
            if stale[b] >= patience:
                continue
            if out_of_shell[b]:  # left the workspace shell: stop this candidate here
                stale[b] = patience
                continue
            traces[b].append(float(min(best[b], Ln[b])))
            if Ln[b] < best[b] - 1e-9:
                best[b], best_xi[b], stale[b] = Ln[b], xi[b].detach().numpy(), 0
            else:
                stale[b] += 1
        if (stale >= patience).all():
            break
        opt.zero_grad()
        L.sum().backward()
        xi.grad[stale >= patience] = 0.0  # stopped candidates stay put
        opt.step()
    T_best_obj = (T0_obj @ pose_increment(torch.as_tensor(best_xi, dtype=torch.float32))).detach().numpy()
    T_best_obj = T_best_obj.astype(float)
    T_best_obj[:, :3, :3] = Rotation.from_matrix(T_best_obj[:, :3, :3]).as_matrix()  # re-orthonormalise
    T_best = objective.world_poses(T_best_obj)
    ok = objective.usable(T_best, points_obj)
    T_out = np.where(ok[:, None, None], T_best, T0)
    return T_out, objective(T_out)[0], traces


# ---------------------------------------------------------------------------------- search
def plan_branch(objective: BranchObjective, name: str, T_world: np.ndarray, counts: dict[str, int],
                points_obj: np.ndarray, r0: float) -> BranchResult:
    """Score the usable candidates (camera-to-world, (S, 4, 4)) of one branch, keep the diverse
    top-k, refine each and return the best (with the others as fallbacks)."""
    cfg, state = objective.cfg, objective.state
    L, U, G = objective(T_world)
    order = np.argsort(L)
    dirs = objective.obj_poses(T_world)[:, :3, 3]
    diverse = diverse_top_k(dirs, order, cfg.k, cfg.min_sep_deg)
    starts = T_world[diverse]
    r_bounds = (cfg.shell[0] * r0, cfg.shell[1] * r0)
    if cfg.refine == "gradient":
        refined, refined_L, traces = refine_gradient(objective, starts, points_obj, r_bounds, cfg.grad_steps,
                                                     cfg.grad_patience, cfg.grad_lr)
    elif cfg.refine == "pattern":
        refined, refined_L, traces = refine_pattern(objective, starts, L[diverse], points_obj, r_bounds,
                                                    cfg.refine_iters, cfg.refine_keep, cfg.refine_keep_after)
    else:
        refined, refined_L, traces = starts, L[diverse], [[float(x)] for x in L[diverse]]
    # a refinement that did not help keeps its start
    improved = refined_L < L[diverse]
    refined = np.where(improved[:, None, None], refined, starts)
    refined_L = np.where(improved, refined_L, L[diverse])
    try:
        b, rejected = _first_verified(state, refined, refined_L, name)
        T_best = refined[b]
    except ValueError:  # the exact check rejected every refined pose: the best scored one it accepts
        checked = refined.reshape(len(refined), -1)
        fresh = [i for i in order if not np.any(np.all(np.isclose(checked, T_world[i].reshape(-1)), axis=1))]
        top = np.asarray(fresh[:MAX_EXTRA_VERIFY], int)
        if len(top) == 0:
            raise
        j, _ = _first_verified(state, T_world[top], L[top], name)  # raises when none of them passes either
        b, rejected, T_best = -1, set(range(len(refined))), T_world[top[j]]
    Lb, Ub, Gb = (float(x[0]) for x in objective(T_best))
    arm = state.arm_for(T_best)[0]
    # fallbacks: the other refined candidates (not those the exact check rejected), then every
    # scored candidate by loss except the starts whose refinement did not move them (listed already)
    alt = [refined[i] for i in np.argsort(refined_L, kind="stable") if i != b and i not in rejected]
    unmoved = set(diverse[~improved].tolist())
    alt += [T_world[i] for i in order if int(i) not in unmoved]
    alt_world = np.stack(alt) if alt else np.zeros((0, 4, 4))
    counts = dict(counts, scored=len(T_world), diverse=len(diverse))
    return BranchResult(name, objective.obj_poses(T_best)[0], T_best, arm, Ub, Gb, Lb, counts,
                        objective.T_world_obj.copy(), objective.obj_poses(T_world), T_world, U, L, diverse,
                        L[diverse].copy(), refined_L.copy(), traces, refined, objective.obj_poses(alt_world),
                        alt_world)


#: When the exact check rejects every refined candidate of a branch, this many scored candidates
#: (best first) are checked before the branch gives up.
MAX_EXTRA_VERIFY = 32


def _first_verified(state: RobotState, poses: np.ndarray, losses: np.ndarray, branch: str) -> tuple[int, set[int]]:
    """Index of the lowest-loss pose that passes ``state.verify`` (all pass without one), and the
    indices rejected before it."""
    order = np.argsort(losses, kind="stable")
    if state.verify is None:
        return int(order[0]), set()
    rejected: set[int] = set()
    for i in order:
        if state.verify(poses[i]):
            return int(i), rejected
        rejected.add(int(i))
    raise ValueError(f"{branch} branch: none of the {len(poses)} candidates checked passed the exact "
                     "reachability check (the reachability map and IK disagree on all of them)")


def usable_candidates(state: RobotState, T_world_obj: np.ndarray, r0: float, n: int, rng: np.random.Generator,
                      shell: tuple[float, float], points_obj: np.ndarray, intr: Intrinsics,
                      margin: float) -> tuple[np.ndarray, dict[str, int]]:
    """The first level of the search (paper IV-B): ``n`` shell samples around the object at
    ``T_world_obj`` (:func:`sample_candidates`), kept when some arm reaches them and when the
    object's points stay ``margin`` off the image border (:func:`in_frame`). Returns the kept
    camera-to-world poses (S, 4, 4) and the counts (sampled, reachable, in_frame). Raises
    ``ValueError`` when none survives."""
    T_world = sample_candidates(state, r0, n, rng, shell, centre=np.asarray(T_world_obj)[:3, 3])
    counts = {"sampled": len(T_world)}
    ok = state.check_reachable(T_world)
    counts["reachable"] = int(ok.sum())
    if not ok.any():
        raise ValueError(f"none of the {len(T_world)} candidate poses (shell {shell[0] * r0:.2f}-"
                         f"{shell[1] * r0:.2f} m around the object) is reachable by any arm")
    T_world = T_world[ok]
    keep = in_frame(invert(T_world_obj)[None] @ T_world, points_obj, intr, margin)
    counts["in_frame"] = int(keep.sum())
    if not keep.any():
        raise ValueError(f"all {len(T_world)} reachable candidates put the object at the image border "
                         "(shell too small for the object?): pass a larger r0 or a smaller border_margin")
    return T_world[keep], counts


def search_branch(ensemble, state: RobotState, name: str, T_world_obj: np.ndarray, extra_cost: float,
                  cfg: PlannerConfig, score_intr: Intrinsics, norm: float, r0: float, rng: np.random.Generator,
                  points_obj: np.ndarray) -> BranchResult:
    """One branch with the object at ``T_world_obj``: its :func:`usable_candidates`, then
    :func:`plan_branch`. Raises ``ValueError`` when no candidate survives."""
    objective = BranchObjective(ensemble, state, score_intr, norm, T_world_obj, extra_cost, cfg)
    T_world, counts = usable_candidates(state, T_world_obj, r0, cfg.n_candidates, rng, cfg.shell, points_obj,
                                        score_intr, cfg.border_margin)
    return plan_branch(objective, name, T_world, counts, points_obj, r0)


def check_config(cfg: PlannerConfig) -> PlannerConfig:
    """Validate a :class:`PlannerConfig` (``ValueError`` naming the bad setting)."""
    unc.check_measure(cfg.measure)
    if cfg.refine not in REFINEMENTS:
        raise ValueError(f"unknown refinement {cfg.refine!r}: use {', '.join(map(repr, REFINEMENTS))}")
    if cfg.refine == "gradient" and cfg.measure != "rgb":
        raise ValueError("gradient refinement differentiates the RGB variance only: use refine='pattern'")
    for name in ("n_candidates", "k", "score_image_size", "score_samples", "norm_poses", "refine_keep"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"PlannerConfig.{name} must be >= 1, got {getattr(cfg, name)}")
    if not (0 < cfg.shell[0] <= cfg.shell[1]):
        raise ValueError(f"PlannerConfig.shell must be (inner, outer) with 0 < inner <= outer, got {cfg.shell}")
    for name in ("lam", "flip_cost"):
        if not np.isfinite(getattr(cfg, name)):
            raise ValueError(f"PlannerConfig.{name} must be finite, got {getattr(cfg, name)}")
    return cfg


def next_action(ensemble, state: RobotState, intr: Intrinsics | None = None, config: PlannerConfig | None = None,
                seed: int = 0, dataset=None, r0: float | None = None, norm: float | None = None) -> Action:
    """The next-best action: minimise ``L = lam Gamma - U`` over Moves, and Flips when
    ``config.allow_flip`` and the state offers a flip (``state.flip_pose`` is not None).

    Args:
        ensemble: the fitted learner (:class:`~actnerf_lite.nerf.ensemble.NerfEnsemble` or anything with
            the same ``render`` / ``render_rays``).
        state: believed object pose, arm cameras, reachability and flip pose (:class:`RobotState`).
        intr: the camera; candidates are scored at ``config.score_image_size`` with its field of
            view (default 45 degrees).
        config: the search settings (None: :class:`PlannerConfig` defaults).
        seed: seeds the candidate samples (and the normaliser's sphere).
        dataset: the training views; their mean camera distance sets r0 (else ``r0`` or 0.35 m).
        norm: a precomputed normaliser (else the sphere mean at r0).
    Raises:
        ValueError: unfitted ensemble, empty dataset, bad settings, or no reachable, in-frame
            candidate for the Move branch (a Flip branch without one is dropped with a note).
    """
    t0 = time.perf_counter()
    cfg = check_config(config if config is not None else PlannerConfig())
    if getattr(ensemble, "total_steps", 1) == 0:
        raise ValueError("the ensemble has not been fitted yet: call ensemble.fit(dataset, ...) first")
    if r0 is None:
        r0 = shell_radius(dataset)
    fovy = intr.fovy_deg if intr is not None else CAMERA_FOVY_DEG
    score_intr = Intrinsics(cfg.score_image_size, cfg.score_image_size, fovy)
    rng = np.random.default_rng(seed)
    if norm is None:
        norm = unc.normaliser(ensemble, score_intr, cfg.measure, cfg.norm_poses, seed, r0, cfg.score_samples)
    points = object_points(ensemble, state=state)
    common = dict(cfg=cfg, score_intr=score_intr, norm=norm, r0=r0, rng=rng, points_obj=points)
    branches = {"move": search_branch(ensemble, state, "move", state.T_world_obj, 0.0, **common)}
    notes = []
    if cfg.allow_flip and state.flip_pose is not None:
        try:
            branches["flip"] = search_branch(ensemble, state, "flip", state.flip_pose, cfg.flip_cost, **common)
        except ValueError as err:
            notes.append(f"flip branch dropped: {err}")
    elif cfg.allow_flip:
        notes.append("flip branch skipped: no flip is possible now (the robot state has no flip_pose)")
    best = min(branches.values(), key=lambda b: b.L)
    return Action(kind=best.name, arm=best.arm, T_obj_cam=best.T_obj_cam, T_world_cam=best.T_world_cam,
                  U=best.U, Gamma=best.Gamma, L=best.L, below_centre=bool(best.T_obj_cam[2, 3] < 0.0),
                  counts=best.counts, seconds=time.perf_counter() - t0, lam=cfg.lam, normaliser=norm, r0=r0,
                  T_world_obj_after=best.T_world_obj.copy() if best.name == "flip" else None,
                  alternatives_obj=best.alternatives_obj, branches=branches, notes=notes)
