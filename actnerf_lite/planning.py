"""Next-best action (paper IV-B): minimise ``L(a) = lambda Gamma(a) - U(p)`` over Move and Flip.

* ``Gamma`` (eq. 8) for a Move, measured from the current camera of the arm on the candidate's side
  of the table: ``alpha_1 (1 - <q1, q2>^2) + alpha_2 ||r1 - r2||`` with the authors' alpha
  (:func:`move_cost`); a Flip adds ``alpha_3`` (:data:`FLIP_COST`).
* ``U`` is the ensemble's RGB uncertainty of the pose (eq. 5), divided by the model's mean over
  poses on a sphere (:func:`actnerf_lite.uncertainty.normaliser`), scored at low resolution.
* Bi-level search (:func:`plan_branch`): ``n`` camera positions in the shell 0.8 r0..1.2 r0
  around the object looking at its centre; drop those no arm reaches and those that put the
  object near the image border; keep a sparse, diverse top-k (>= 40 degrees apart seen from the
  object) ranked by loss; refine each locally; the lowest loss wins.
* Flip branch: the same world poses seen by an object turned over about a horizontal axis through
  its centre, plus ``alpha_3``; considered only when flipping is allowed and possible.

Local refinement (:func:`refine_pattern`, the default) is a derivative-free compass search on a
5-DoF look-at parametrisation (azimuth, elevation and distance of the eye, and a 2-D shift of the
gaze target). :func:`refine_gradient` is the authors' variant (Adam on a 6-DoF pose increment
through the differentiable renderer); ``benchmarks/bench_planner.py`` measures both, and the
default is the one that lowered the loss more often.

Everything here is numpy/torch only: the robot enters through :class:`RobotState` (a
reachability function and the arms' camera poses), so the planner runs without MuJoCo.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from actnerf_lite import uncertainty as unc
from actnerf_lite.cameras import Intrinsics, project_points, rays_from_pose_tensor
from actnerf_lite.configs import PlannerConfig
from actnerf_lite.geometry import (
    angle_between_deg,
    check_finite_pose,
    flip_transform,
    invert,
    look_at,
    quat_distance,
    quat_wxyz_from_matrix,
    sample_shell,
)

#: Eq. (8) weights as in the authors' code: Gamma = 0.5 (q_dist + 7 t_dist) / 8.
ALPHA_1: float = 0.0625
ALPHA_2: float = 0.4375
#: alpha_3, the cost of a Flip.
FLIP_COST: float = 1.0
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


# ---------------------------------------------------------------------------------- robot
@dataclass
class RobotState:
    """What the planner needs to know about the robot.

    ``T_world_obj``: the believed object pose; ``arm_cameras``: each arm's current camera-to-world
    pose; ``reachable``: camera-to-world poses (N, 4, 4) -> bool (N,) (some arm reaches it);
    ``arm_bases``: each arm's base position (decides the arm on a pose's side of the table; None:
    the arm whose camera is nearest); ``flip_possible``: a grasp passed the threshold;
    ``verify``: an optional exact check of one pose (4, 4) -> bool (e.g. IK), applied to a
    branch's refined candidates best first, when ``reachable`` is a fast approximation.
    """

    T_world_obj: np.ndarray
    arm_cameras: dict[str, np.ndarray]
    reachable: Callable[[np.ndarray], np.ndarray]
    arm_bases: dict[str, np.ndarray] | None = None
    flip_possible: bool = False
    verify: Callable[[np.ndarray], bool] | None = None

    def __post_init__(self) -> None:
        self.T_world_obj = check_finite_pose(self.T_world_obj, "T_world_obj").copy()
        if not self.arm_cameras:
            raise ValueError("RobotState needs the camera pose of at least one arm")
        self.arm_cameras = {a: check_finite_pose(T, f"camera of arm {a!r}").copy()
                            for a, T in self.arm_cameras.items()}

    @classmethod
    def from_workcell(cls, workcell, flip_possible: bool = False, reach_budget_s: float = 0.0) -> "RobotState":
        """The state of a :class:`actnerf_lite.sim.workcell.Workcell` (believed poses only).

        Bulk queries use the workcell's reachability map (``reach_budget_s`` seconds of IK per
        query for poses the map cannot settle; 0, the default, keeps the planner deterministic
        and fast); the chosen pose of each branch is then verified by IK with either arm.
        """
        from actnerf_lite.sim.workcell import ARM_NAMES

        def verify(T: np.ndarray) -> bool:
            return any(workcell.solve_ik(a, T).ok for a in ARM_NAMES)

        return cls(T_world_obj=workcell.believed_object_pose,
                   arm_cameras={a: workcell.camera_pose(a) for a in ARM_NAMES},
                   reachable=lambda P: np.asarray(workcell.reachable(P, max_ik=int(reach_budget_s)), bool),
                   arm_bases={a: workcell.layout.base_pose(a)[:3, 3] for a in ARM_NAMES},
                   flip_possible=flip_possible, verify=verify)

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


def shell_radius(dataset=None, minimum: float = MIN_SHELL_RADIUS) -> float:
    """r0 = max(mean camera-object distance of the dataset's views, ``minimum``)."""
    if dataset is None:
        return minimum
    if len(dataset) == 0:
        raise ValueError("the dataset is empty: the planner needs at least one captured view "
                         "(its camera distance sets the candidate shell)")
    return max(float(np.linalg.norm(dataset.poses[:, :3, 3], axis=1).mean()), minimum)


# ---------------------------------------------------------------------------------- settings
# ---------------------------------------------------------------------------------- results
@dataclass
class BranchResult:
    """One branch's search ("move": no flip; "flip": the object turned over first)."""

    name: str
    T_obj_cam: np.ndarray
    T_world_cam: np.ndarray
    arm: str
    U: float
    Gamma: float
    L: float
    counts: dict[str, int]
    candidates_obj: np.ndarray  # (S, 4, 4) scored candidates, object frame of this branch
    candidates_world: np.ndarray  # (S, 4, 4)
    values: np.ndarray  # (S,) normalised uncertainty
    losses: np.ndarray  # (S,)
    diverse: np.ndarray  # indices into the scored candidates
    start_losses: np.ndarray  # (k,) loss of each diverse candidate before refinement
    refined_losses: np.ndarray  # (k,) after
    traces: list[list[float]]  # best loss after each refinement iteration, per diverse candidate
    refined_world: np.ndarray  # (k, 4, 4)


@dataclass
class Action:
    """The chosen action and its breakdown (for display and logs).

    ``T_obj_cam`` is the chosen camera pose in the object's own frame (after the flip, for a
    flip: what the dataset will store), ``T_world_cam`` the pose the arm moves to;
    ``below_centre``: the camera is below the object's centre in the object's frame (it sees the
    part of the object top views never see).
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
    T_world_obj_after: np.ndarray | None = None  # nominal object pose after a flip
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
               "lam": self.lam, "r0": self.r0,
               "camera_obj_xyz": np.round(self.T_obj_cam[:3, 3], 4).tolist(),
               "camera_world_xyz": np.round(self.T_world_cam[:3, 3], 4).tolist()}
        for name, b in self.branches.items():
            out[f"{name}_L"] = b.L
            for key, value in b.counts.items():
                out[f"{name}_{key}"] = value
        return out


# ---------------------------------------------------------------------------------- pieces
def sample_candidates(state: RobotState, r0: float, n: int, rng: np.random.Generator,
                      shell: tuple[float, float] = (0.8, 1.2)) -> np.ndarray:
    """``n`` camera-to-world poses in the shell ``shell[0] r0 .. shell[1] r0`` around the object's
    centre (uniform directions and volume), each looking at the centre, (n, 4, 4)."""
    if n < 1:
        raise ValueError(f"n_candidates must be >= 1, got {n}")
    c = state.T_world_obj[:3, 3]
    eyes = sample_shell(n, shell[0] * r0, shell[1] * r0, rng, center=c)
    return look_at(eyes, c)


def object_points(ensemble, max_points: int = 400, min_alpha: float = 0.2) -> np.ndarray:
    """Object-frame points where the ensemble-mean density makes a voxel at least ``min_alpha``
    opaque (the model's idea of the object's extent), at most ``max_points`` of them (P, 3)."""
    f = ensemble.field
    sig = f.density_grid_all().mean(-1)  # (R, R, R) indexed z, y, x
    voxel = 2.0 * f.half_size / (f.resolution - 1)
    idx = torch.nonzero(1.0 - torch.exp(-sig * voxel) >= min_alpha).numpy()
    if len(idx) == 0:
        return np.zeros((1, 3))
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(int)]
    return (idx[:, ::-1] / (f.resolution - 1) * 2.0 - 1.0) * f.half_size


def in_frame(T_obj_cam: np.ndarray, points_obj: np.ndarray, intr: Intrinsics, margin: float) -> np.ndarray:
    """Whether every object point projects inside the image with ``margin`` (share of the width)
    to spare, for each camera-to-object pose (N, 4, 4)."""
    m = margin * intr.width
    out = np.zeros(len(T_obj_cam), bool)
    for i, T in enumerate(T_obj_cam):
        uv = project_points(points_obj, T, intr)
        out[i] = (np.isfinite(uv).all() and uv[:, 0].min() >= m and uv[:, 0].max() <= intr.width - m
                  and uv[:, 1].min() >= m and uv[:, 1].max() <= intr.height - m)
    return out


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

    ``G_obj`` maps the believed object frame to the branch's object frame (identity for Move,
    the inverse flip for Flip); ``extra_cost`` is added to Gamma (alpha_3 for Flip).
    """

    def __init__(self, ensemble, state: RobotState, intr: Intrinsics, norm: float, lam: float,
                 G_obj: np.ndarray, extra_cost: float, cfg: PlannerConfig,
                 alpha: tuple[float, float] = (ALPHA_1, ALPHA_2)) -> None:
        self.ensemble, self.state, self.intr, self.norm, self.lam = ensemble, state, intr, norm, lam
        self.G = G_obj
        self.to_obj = G_obj @ invert(state.T_world_obj)  # world -> branch object frame
        self.extra_cost, self.cfg, self.alpha = extra_cost, cfg, alpha
        self.evaluations = 0

    def obj_poses(self, T_world: np.ndarray) -> np.ndarray:
        return self.to_obj[None] @ np.asarray(T_world).reshape(-1, 4, 4)

    def world_poses(self, T_obj: np.ndarray) -> np.ndarray:
        return invert(self.to_obj)[None] @ np.asarray(T_obj).reshape(-1, 4, 4)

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
        U = unc.pose_uncertainty(self.ensemble, self.obj_poses(T_world), self.intr, self.cfg.kind,
                                 n_samples=self.cfg.score_samples).scores / self.norm
        G, _ = self.costs(T_world)
        return self.lam * G - U, U, G


# ---------------------------------------------------------------------------------- refinement
def _lookat_params(T_world: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(azimuth, elevation, distance, 0, 0) of a camera position around ``centre``."""
    d = T_world[:3, 3] - centre
    r = float(np.linalg.norm(d))
    return np.array([np.arctan2(d[1], d[0]), np.arcsin(np.clip(d[2] / r, -1, 1)), r, 0.0, 0.0])


def _lookat_pose(p: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Camera-to-world pose of 5-DoF look-at parameters (see :func:`refine_pattern`)."""
    az, el, r, du, dv = p
    dirn = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.cross(dirn, right)
    return look_at(centre + r * dirn, centre + du * right + dv * up)


def refine_pattern(objective: BranchObjective, T_world: np.ndarray, start_losses: np.ndarray,
                   reachable: Callable, points_obj: np.ndarray, r_bounds: tuple[float, float], iters: int,
                   steps: tuple[float, ...] = (np.radians(8.0), np.radians(8.0), 0.03, 0.01, 0.01),
                   ) -> tuple[np.ndarray, np.ndarray, list[list[float]]]:
    """Compass search from each start pose (B, 4, 4) on (azimuth, elevation, distance of the eye,
    gaze shift right, up), all starts in lockstep.

    Each iteration scores the 10 neighbours (+-step along each parameter) of every start in one
    batch; a start moves to its best neighbour that lowers its loss, stays reachable and in the
    shell ``r_bounds`` and keeps the object off the image border, else halves its steps.
    Returns the poses (B, 4, 4), their losses (B,) and per start the best loss after each
    iteration (the trace, beginning with ``start_losses``).
    """
    centre = objective.state.T_world_obj[:3, 3]
    T0 = np.asarray(T_world).reshape(-1, 4, 4)
    B = len(T0)
    p = np.stack([_lookat_params(T, centre) for T in T0])
    best_T, best_L = T0.copy(), np.asarray(start_losses, float).copy()
    traces = [[float(x)] for x in best_L]
    step = np.tile(np.asarray(steps, float), (B, 1))
    eye = np.eye(5)
    for _ in range(iters):
        cand = p[:, None, :] + np.concatenate([eye, -eye])[None] * step[:, None, :]  # (B, 10, 5)
        cand[..., 1] = np.clip(cand[..., 1], -np.radians(89.0), np.radians(89.0))
        cand[..., 2] = np.clip(cand[..., 2], *r_bounds)
        poses = np.stack([_lookat_pose(c, centre) for c in cand.reshape(-1, 5)])
        L = objective(poses)[0].reshape(B, 10)
        ok = (np.asarray(reachable(poses), bool).reshape(B, 10)
              & in_frame(objective.obj_poses(poses), points_obj, objective.intr,
                         objective.cfg.border_margin).reshape(B, 10))
        L_ok = np.where(ok, L, np.inf)
        j = L_ok.argmin(1)
        for b in range(B):
            if L_ok[b, j[b]] < best_L[b] - 1e-12:
                p[b], best_T[b], best_L[b] = cand[b, j[b]], poses[b * 10 + j[b]], L_ok[b, j[b]]
            else:
                step[b] *= 0.5
            traces[b].append(float(best_L[b]))
    return best_T, best_L, traces


def _skew(w: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(w[..., 0])
    return torch.stack([torch.stack([z, -w[..., 2], w[..., 1]], -1),
                        torch.stack([w[..., 2], z, -w[..., 0]], -1),
                        torch.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def _exp_se3(xi: torch.Tensor) -> torch.Tensor:
    """Pose increments (B, 4, 4) from (B, 6) = (translation, rotation vector); Rodrigues rotation."""
    t, w = xi[:, :3], xi[:, 3:]
    theta = torch.sqrt((w * w).sum(-1) + 1e-12)[:, None, None]
    K = _skew(w)
    R = torch.eye(3, dtype=xi.dtype) + torch.sin(theta) / theta * K + (1 - torch.cos(theta)) / theta**2 * (K @ K)
    top = torch.cat([R, t[:, :, None]], -1)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=xi.dtype).expand(len(xi), 1, 4)
    return torch.cat([top, bottom], 1)


def refine_gradient(objective: BranchObjective, T_world: np.ndarray, reachable: Callable,
                    points_obj: np.ndarray, r_bounds: tuple[float, float], steps: int = 60,
                    patience: int = 12, lr: float = 3e-3) -> tuple[np.ndarray, np.ndarray, list[list[float]]]:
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
    to_world = torch.as_tensor(invert(objective.to_obj), dtype=torch.float32)
    xi = torch.zeros(B, 6, requires_grad=True)
    opt = torch.optim.Adam([xi], lr=lr)
    a1, a2 = objective.alpha
    best = np.full(B, np.inf)
    best_xi = np.zeros((B, 6))
    stale = np.zeros(B, int)
    traces: list[list[float]] = [[] for _ in range(B)]
    for _ in range(steps):
        T_obj = T0_obj @ _exp_se3(xi)
        o, d = rays_from_pose_tensor(T_obj, intr)
        out = ens.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), cfg.score_samples)
        rgb = out.rgb.view(ens.members, B, -1, 3)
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
    T_best_obj = (T0_obj @ _exp_se3(torch.as_tensor(best_xi, dtype=torch.float32))).detach().numpy().astype(float)
    T_best_obj[:, :3, :3] = Rotation.from_matrix(T_best_obj[:, :3, :3]).as_matrix()  # re-orthonormalise
    T_best = objective.world_poses(T_best_obj)
    ok = np.asarray(reachable(T_best), bool).reshape(-1) & in_frame(T_best_obj, points_obj, intr, cfg.border_margin)
    T_out = np.where(ok[:, None, None], T_best, T0)
    return T_out, objective(T_out)[0], traces


# ---------------------------------------------------------------------------------- search
def plan_branch(objective: BranchObjective, name: str, T_world: np.ndarray, counts: dict[str, int],
                points_obj: np.ndarray, r0: float) -> BranchResult:
    """Score the filtered candidates (camera-to-world, (S, 4, 4)) of one branch, keep the diverse
    top-k, refine each and return the best."""
    cfg, state = objective.cfg, objective.state
    L, U, G = objective(T_world)
    order = np.argsort(L)
    dirs = objective.obj_poses(T_world)[:, :3, 3]
    diverse = diverse_top_k(dirs, order, cfg.k, cfg.min_sep_deg)
    starts = T_world[diverse]
    if cfg.refine == "gradient":
        if cfg.kind != "rgb":
            raise ValueError("gradient refinement differentiates the RGB variance only: use refine='pattern'")
        refined, refined_L, traces = refine_gradient(objective, starts, state.check_reachable, points_obj,
                                                     (cfg.shell[0] * r0, cfg.shell[1] * r0), cfg.grad_steps,
                                                     cfg.grad_patience, cfg.grad_lr)
    elif cfg.refine == "pattern":
        refined, refined_L, traces = refine_pattern(objective, starts, L[diverse], state.check_reachable,
                                                    points_obj, (cfg.shell[0] * r0, cfg.shell[1] * r0),
                                                    cfg.refine_iters)
    elif cfg.refine == "none":
        refined, refined_L, traces = starts, L[diverse], [[float(x)] for x in L[diverse]]
    else:
        raise ValueError(f"unknown refinement {cfg.refine!r}: use 'pattern', 'gradient' or 'none'")
    # a refinement that did not help keeps its start
    worse = refined_L > L[diverse]
    refined = np.where(worse[:, None, None], starts, refined)
    refined_L = np.where(worse, L[diverse], refined_L)
    b = _first_verified(state, refined, refined_L, name)
    T_best = refined[b]
    Lb, Ub, Gb = (float(x[0]) for x in objective(T_best))
    arm = state.arm_for(T_best)[0]
    counts = dict(counts, scored=len(T_world), diverse=len(diverse))
    return BranchResult(name, objective.obj_poses(T_best)[0], T_best, arm, Ub, Gb, Lb, counts,
                        objective.obj_poses(T_world), T_world, U, L, diverse, L[diverse].copy(),
                        refined_L.copy(), traces, refined)


def _first_verified(state: RobotState, poses: np.ndarray, losses: np.ndarray, branch: str) -> int:
    """Index of the lowest-loss pose that passes ``state.verify`` (all pass without one)."""
    order = np.argsort(losses)
    if state.verify is None:
        return int(order[0])
    for i in order:
        if state.verify(poses[i]):
            return int(i)
    raise ValueError(f"{branch} branch: none of the {len(poses)} refined candidates passed the exact "
                     "reachability check (the reachability map and IK disagree on all of them)")


def next_action(ensemble, robot_state: RobotState, intr: Intrinsics | None = None,
                allow_flip: bool = False, flip_possible: bool = True, lam: float = 1.0,
                n_candidates: int | None = None, k: int | None = None, seed: int = 0,
                dataset=None, r0: float | None = None, flip_cost: float = FLIP_COST,
                config: PlannerConfig | None = None, norm: float | None = None) -> Action:
    """The next-best action: minimise ``L = lam Gamma - U`` over Moves (and Flips, when
    ``allow_flip and flip_possible``).

    Args:
        ensemble: the fitted :class:`~actnerf_lite.ensemble.NerfEnsemble`.
        robot_state: believed object pose, arm cameras and reachability (:class:`RobotState`).
        intr: the camera; candidates are scored at ``config.score_res`` with its field of view
            (default 45 degrees).
        dataset: the training views; their mean camera distance sets r0 (else ``r0`` or 0.35 m).
        flip_cost: alpha_3. ``norm``: a precomputed normaliser (else the sphere mean at r0).
        n_candidates, k: override ``config``.
    Raises:
        ValueError: unfitted ensemble, empty dataset, or no reachable, in-frame candidate.
    """
    t0 = time.perf_counter()
    cfg = config or PlannerConfig()
    if n_candidates is not None:
        cfg = replace(cfg, n_candidates=n_candidates)
    if k is not None:
        cfg = replace(cfg, k=k)
    if cfg.k < 1:
        raise ValueError(f"k must be >= 1, got {cfg.k}")
    unc.check_kind(cfg.kind)
    if getattr(ensemble, "total_steps", 1) == 0:
        raise ValueError("the ensemble has not been fitted yet: call ensemble.fit(dataset, ...) first")
    if r0 is None:
        r0 = shell_radius(dataset)
    fovy = intr.fovy_deg if intr is not None else 45.0
    score_intr = Intrinsics(cfg.score_res, cfg.score_res, fovy)
    rng = np.random.default_rng(seed)
    if norm is None:
        norm = unc.normaliser(ensemble, score_intr, cfg.kind, cfg.norm_poses, seed, r0, cfg.score_samples)

    T_world = sample_candidates(robot_state, r0, cfg.n_candidates, rng, cfg.shell)
    counts = {"sampled": len(T_world)}
    ok = robot_state.check_reachable(T_world)
    counts["reachable"] = int(ok.sum())
    if not ok.any():
        raise ValueError(f"none of the {len(T_world)} candidate poses (shell {cfg.shell[0] * r0:.2f}-"
                         f"{cfg.shell[1] * r0:.2f} m around the object) is reachable by any arm")
    T_world = T_world[ok]
    points = object_points(ensemble)
    keep = in_frame(invert(robot_state.T_world_obj)[None] @ T_world, points, score_intr, cfg.border_margin)
    counts["in_frame"] = int(keep.sum())
    if not keep.any():
        raise ValueError(f"all {len(T_world)} reachable candidates put the object at the image border "
                         "(shell too small for the object?): pass a larger r0 or a smaller border_margin")
    T_world = T_world[keep]

    branches = {}
    move = BranchObjective(ensemble, robot_state, score_intr, norm, lam, np.eye(4), 0.0, cfg)
    branches["move"] = plan_branch(move, "move", T_world, counts, points, r0)
    notes = []
    if allow_flip and flip_possible:
        F = flip_transform(cfg.flip_axis)
        flip = BranchObjective(ensemble, robot_state, score_intr, norm, lam, invert(F), flip_cost, cfg)
        # the flipped object occupies other points of the (fixed) world; in-frame test in its frame
        keep_f = in_frame(flip.obj_poses(T_world), points, score_intr, cfg.border_margin)
        if keep_f.any():
            try:
                branches["flip"] = plan_branch(flip, "flip", T_world[keep_f],
                                               dict(counts, in_frame=int(keep_f.sum())), points, r0)
            except ValueError as err:
                notes.append(str(err))
        else:
            notes.append("flip branch: every candidate puts the flipped object at the border")
    elif allow_flip:
        notes.append("flip branch skipped: no grasp passes the threshold (flip_possible=False)")
    best = min(branches.values(), key=lambda b: b.L)
    T_after = robot_state.T_world_obj @ flip_transform(cfg.flip_axis) if best.name == "flip" else None
    return Action(kind=best.name, arm=best.arm, T_obj_cam=best.T_obj_cam, T_world_cam=best.T_world_cam,
                  U=best.U, Gamma=best.Gamma, L=best.L, below_centre=bool(best.T_obj_cam[2, 3] < 0.0),
                  counts=best.counts, seconds=time.perf_counter() - t0, lam=lam, normaliser=norm, r0=r0,
                  T_world_obj_after=T_after, branches=branches, notes=notes)
