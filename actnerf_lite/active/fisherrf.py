"""FisherRF (Jiang, Lei and Daniilidis, ECCV 2024): view selection by Fisher information.

FisherRF approximates the posterior of the model parameters ``theta`` by Laplace's method with
the diagonal of the Fisher information (for a Gaussian image likelihood, ``J^T J`` with ``J`` the
Jacobian of the rendered pixels with respect to ``theta``). A candidate view's expected
information gain is then

    gain(view) = sum_theta H_view[theta] / (H_train[theta] + lambda),

``H_train`` and ``H_view`` being ``diag(J^T J)`` over the training views' and the candidate's
rays, ``lambda`` FisherRF's regulariser (1e-6, its code's default ``reg_lambda``); the view with
the largest gain is taken. No image is needed: the Fisher information of a Gaussian likelihood
does not depend on the observed colours.

On the kit's voxel grid the diagonal is cheap and exact without a per-ray autograd loop: the
derivatives of eq. (1)-(2) with respect to each sample's density and colour logits have closed
forms (:func:`ray_fisher`), trilinear interpolation spreads each sample's derivative over its 8
voxel corners, and one sort per ray merges the corners a ray reaches through several samples
before squaring (a parameter's gradient for one ray is the sum over that ray's samples).
``J`` has one row per ray and colour channel; FisherRF's CUDA code squares the gradient of the
channels' sum instead, which differs from ``J^T J`` only in the density terms' cross-channel
products.

FisherRF models one network; on the kit's ensemble it uses one member (:attr:`FisherRFPolicy.member`,
default 0): a member is a trained model in its own right, whereas the members' mean field has
parameters nobody trained, and one member costs a fifth of the ensemble.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from actnerf_lite.active.acquisition import candidate_poses, offered_flip, ranked_action, scoring_intrinsics
from actnerf_lite.active.planning import RobotState
from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.configs import AcquisitionConfig, PlannerConfig
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.fields import VoxelEnsembleField, trilinear
from actnerf_lite.nerf.rendering import ray_box_intersect, sample_bins

#: FisherRF's regulariser ``lambda`` (its code's ``reg_lambda``).
REG_LAMBDA: float = 1e-6


def corner_weights(x: torch.Tensor, resolution: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The 8 table rows (P, 8) and weights (P, 8) with which
    :func:`~actnerf_lite.nerf.fields.trilinear` interpolates points ``x`` (P, 3) in ``[-1, 1]^3``."""
    R = resolution
    u = (x.clamp(-1.0, 1.0) + 1.0) * 0.5 * (R - 1)
    u0 = u.floor().clamp_(0, R - 2)
    f = u - u0
    i0 = u0.long()
    base = (i0[:, 2] * R + i0[:, 1]) * R + i0[:, 0]
    rows, weights = [], []
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                rows.append(base + (dz * R + dy) * R + dx)
                weights.append((f[:, 2] if dz else 1 - f[:, 2]) * (f[:, 1] if dy else 1 - f[:, 1])
                               * (f[:, 0] if dx else 1 - f[:, 0]))
    return torch.stack(rows, 1), torch.stack(weights, 1)


@dataclass
class RayFisher:
    """``J^T J``'s diagonal, one entry per (ray, voxel) pair that a ray's samples reach.

    ``density``: sum over the colour channels of (dC_ch / d density logit)^2; ``colour`` (S, 3):
    (dC_ch / d colour logit ch)^2 (a colour logit moves only its own channel).
    """

    ray: torch.Tensor  # (S,) index of the ray
    voxel: torch.Tensor  # (S,) table row
    density: torch.Tensor  # (S,)
    colour: torch.Tensor  # (S, 3)


def _member_columns(field: VoxelEnsembleField, member: int) -> list[int]:
    M = field.members
    if not 0 <= member < M:
        raise ValueError(f"member must be in 0..{M - 1}, got {member}")
    return [member, M + 3 * member, M + 3 * member + 1, M + 3 * member + 2]


@torch.no_grad()
def ray_fisher(field: VoxelEnsembleField, member: int, origins: torch.Tensor, dirs: torch.Tensor,
               n_samples: int) -> RayFisher:
    """The per-ray diagonal of ``J^T J`` of one member's rendered colour (rays (R, 3), samples at
    the bin centres as :func:`~actnerf_lite.nerf.rendering.render_rays` places them without jitter).

    Per sample ``i`` (eq. 1-2, ``tau_i = sigma_i delta_i``, ``T_i`` the transmittance before it):
    ``dC/dtau_i = T_i e^{-tau_i} c_i - sum_{j>i} w_j c_j``, ``dtau_i/ds_i = delta_i k sigmoid(s_i)``
    for the density logit ``s_i`` (``sigma = k softplus(s)``) and ``dC/da_i = w_i c_i (1 - c_i)``
    for the colour logits ``a_i``; samples in empty occupancy cells are skipped, as in rendering.
    """
    h, Res, k = field.half_size, field.resolution, field.sigma_scale
    t_near, t_far, _ = ray_box_intersect(origins, dirs, h)
    t, delta = sample_bins(t_near, t_far, n_samples)
    pts = origins[:, None, :] + dirs[:, None, :] * t[..., None]
    R, N = t.shape
    occ = field.occupied(pts.reshape(-1, 3)).view(R, N)
    live = occ.any(1).nonzero()[:, 0]
    occ, pts, delta = occ[live], pts[live], delta[live]
    Rl = len(live)
    on = occ.reshape(-1).nonzero()[:, 0]  # the samples the field evaluates
    x = pts.reshape(-1, 3)[on] / h
    vals = trilinear(field.table[:, _member_columns(field, member)], x, Res)
    s = vals.new_zeros(Rl * N).index_copy(0, on, vals[:, 0]).view(Rl, N)
    c = vals.new_zeros(Rl * N, 3).index_copy(0, on, torch.sigmoid(vals[:, 1:])).view(Rl, N, 3)
    on_f = occ.to(s.dtype)
    tau = F.softplus(s) * k * on_f * delta
    trans = torch.exp(-(torch.cumsum(tau, -1) - tau))
    w = trans * (1.0 - torch.exp(-tau))
    wc = w[..., None] * c
    behind = wc.flip(1).cumsum(1).flip(1) - wc  # sum_{j>i} w_j c_j
    dC_ds = ((trans * torch.exp(-tau))[..., None] * c - behind) * (delta * k * torch.sigmoid(s))[..., None]
    dC_da = wc * (1.0 - c)
    grads = torch.cat([dC_ds, dC_da], -1).view(Rl * N, 6)[on]  # (P, 6) per evaluated sample
    # spread over the 8 corners, then sum the entries of equal (ray, row) pairs before squaring
    rows, b = corner_weights(x, Res)
    ray = live[on // N]
    keys = (ray[:, None] * Res**3 + rows).reshape(-1)
    pairs, inverse = torch.unique(keys, return_inverse=True)
    g = grads.new_zeros(len(pairs), 6).index_add_(0, inverse, (b[..., None] * grads[:, None, :]).reshape(-1, 6))
    g2 = g**2
    return RayFisher(pairs // Res**3, pairs % Res**3, g2[:, :3].sum(1), g2[:, 3:])


def _pose_rays(poses_obj: np.ndarray, intr: Intrinsics, device) -> tuple[torch.Tensor, torch.Tensor]:
    o, d = rays_from_poses(np.asarray(poses_obj, float).reshape(-1, 4, 4), intr, device)
    return o.reshape(-1, 3), d.reshape(-1, 3)


def fisher_diagonal(field: VoxelEnsembleField, member: int, poses_obj: np.ndarray, intr: Intrinsics,
                    n_samples: int, chunk: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """``diag(J^T J)`` over every ray of camera-to-object poses (N, 4, 4) seen at ``intr``: the
    density logits' (R^3,) and the colour logits' (R^3, 3) entries, float64."""
    device = field.table.device
    H_d = torch.zeros(field.resolution**3, dtype=torch.float64, device=device)
    H_c = torch.zeros(field.resolution**3, 3, dtype=torch.float64, device=device)
    poses = np.asarray(poses_obj, float).reshape(-1, 4, 4)
    for i in range(0, len(poses), chunk):
        f = ray_fisher(field, member, *_pose_rays(poses[i:i + chunk], intr, device), n_samples)
        H_d.index_add_(0, f.voxel, f.density.double())
        H_c.index_add_(0, f.voxel, f.colour.double())
    return H_d, H_c


def information_gain(field: VoxelEnsembleField, member: int, poses_obj: np.ndarray, intr: Intrinsics,
                     H_train: tuple[torch.Tensor, torch.Tensor], reg_lambda: float = REG_LAMBDA,
                     n_samples: int = 32, chunk: int = 16) -> np.ndarray:
    """FisherRF's gain ``sum_theta H_view / (H_train + lambda)`` of each camera-to-object pose
    (N, 4, 4), ``H_train`` from :func:`fisher_diagonal`, (N,)."""
    if not reg_lambda > 0:
        raise ValueError(f"reg_lambda must be positive (it regularises H_train), got {reg_lambda}")
    inv_d = 1.0 / (H_train[0] + reg_lambda)
    inv_c = 1.0 / (H_train[1] + reg_lambda)
    poses = np.asarray(poses_obj, float).reshape(-1, 4, 4)
    n_rays = intr.width * intr.height
    out = []
    for i in range(0, len(poses), chunk):
        P = poses[i:i + chunk]
        f = ray_fisher(field, member, *_pose_rays(P, intr, field.table.device), n_samples)
        per_entry = f.density.double() * inv_d[f.voxel] + (f.colour.double() * inv_c[f.voxel]).sum(1)
        gain = torch.zeros(len(P), dtype=torch.float64, device=per_entry.device)
        out.append(gain.index_add_(0, f.ray // n_rays, per_entry).cpu().numpy())
    return np.concatenate(out)


@dataclass
class FisherRFPolicy:
    """FisherRF's view selection on the kit's ensemble (one member, see the module docstring): of
    the reachable, in-frame shell candidates, the one with the largest expected information gain.

    The training views' Fisher information is computed at the candidates' resolution (each
    training pose re-rendered at ``config.score_image_size``), so that a candidate's information is
    compared with the training set's per view, as the same camera would collect it.
    Flips like the random and furthest baselines: whenever the loop offers one (the state's
    ``flip_pose``), the view is chosen for the object after the flip.
    """

    config: AcquisitionConfig | None = None
    member: int = 0
    reg_lambda: float = REG_LAMBDA
    flip_axis: str = "x"  # only for states that say flip_possible without a flip_pose
    flip_cost: float = PlannerConfig.flip_cost  # alpha_3, for a flip's Gamma
    name: str = "fisherrf"

    @classmethod
    def for_loop(cls, cfg) -> "FisherRFPolicy":
        """The policy of a loop run (a LoopConfig): a flip charged the run's alpha_3."""
        return cls(flip_cost=cfg.planner.flip_cost)

    def choose(self, ensemble, dataset: ViewDataset, robot_state: RobotState, intr: Intrinsics,
               rng: np.random.Generator):
        """The next action (an :class:`~actnerf_lite.active.planning.Action`, ``U`` = the information gain)."""
        t0 = time.perf_counter()
        cfg = self.config or AcquisitionConfig()
        if dataset is None or len(dataset) == 0:
            raise ValueError("the dataset is empty: FisherRF needs the training views' Fisher information")
        field = ensemble.field
        score_intr = scoring_intrinsics(intr, cfg)
        T_after = offered_flip(robot_state, self.flip_axis)
        T_world, T_obj, counts = candidate_poses(ensemble, dataset, robot_state, score_intr, rng, cfg, T_after)
        H_train = fisher_diagonal(field, self.member, dataset.poses, score_intr, cfg.score_samples)
        gain = information_gain(field, self.member, T_obj, score_intr, H_train, self.reg_lambda, cfg.score_samples)
        return ranked_action(robot_state, T_world, T_obj, gain, counts, t0, cfg.n_alternatives, T_after,
                             flip_cost=self.flip_cost,
                             note=f"U: FisherRF's expected information gain (member {self.member})")
