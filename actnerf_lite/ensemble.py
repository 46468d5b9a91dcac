"""The NeRF ensemble: M members trained on the same images from distinct random initialisations.

The prediction is the members' mean; their disagreement (eq. 3-5) is the uncertainty that drives
next-best-view selection. Training is time- or step-budgeted and warm-startable: calling
:meth:`NerfEnsemble.fit` again continues from the current grids and optimiser state, which is
what the active-learning loop does after each new capture.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm.auto import tqdm

from actnerf_lite.cameras import Intrinsics, project_points, rays_from_poses
from actnerf_lite.config import device as default_device
from actnerf_lite.config import fast_or
from actnerf_lite.configs import FitConfig
from actnerf_lite.dataset import ViewDataset
from actnerf_lite.fields import VoxelEnsembleField
from actnerf_lite.rendering import RayOutputs, render_rays


@dataclass
class FitReport:
    """What one call of :meth:`NerfEnsemble.fit` did."""

    steps: int
    seconds: float
    final_loss: float
    losses: list[float]


@dataclass
class EnsembleRender:
    """Per-member renders of B images: rgb (M, B, H, W, 3), depth and opacity (M, B, H, W)."""

    rgb: torch.Tensor
    depth: torch.Tensor
    opacity: torch.Tensor
    weights: torch.Tensor | None = None  # (M, B, H, W, N) when requested

    @property
    def mean_rgb(self) -> torch.Tensor:
        """The ensemble's prediction: mean colour over members, (B, H, W, 3)."""
        return self.rgb.mean(0)

    @property
    def rgb_variance(self) -> torch.Tensor:
        """Eq. (3): (1/M) sum_k ||mu - C_k||^2 per ray, (B, H, W)."""
        return ((self.rgb - self.mean_rgb[None]) ** 2).sum(-1).mean(0)

    @property
    def depth_variance(self) -> torch.Tensor:
        """Variance of the rendered depth over members per ray, (B, H, W)."""
        return self.depth.var(0, unbiased=False)


def carve_occupancy(points: torch.Tensor, dataset: ViewDataset, dilate_px: int = 2) -> torch.Tensor:
    """Space carving: a point is empty if some segmented view sees it outside the object's mask.

    Only an acceleration structure for the first steps (samples in carved cells are skipped); the
    densities themselves are learned. Points outside every view, or seen only by unsegmented
    views, stay occupied.
    """
    from scipy.ndimage import binary_dilation

    pts = points.cpu().numpy().astype(float)
    keep = np.ones(len(pts), dtype=bool)
    for v in dataset.views:
        if not v.segmented:
            continue
        uv = project_points(pts, v.T_obj_cam, v.intr)
        ok = np.isfinite(uv).all(1)
        u = np.floor(np.nan_to_num(uv[:, 0], nan=-1)).astype(int)
        w = np.floor(np.nan_to_num(uv[:, 1], nan=-1)).astype(int)
        ok &= (u >= 0) & (u < v.intr.width) & (w >= 0) & (w < v.intr.height)
        mask = binary_dilation(v.mask, iterations=dilate_px) if dilate_px else v.mask
        outside = np.zeros(len(pts), dtype=bool)
        outside[ok] = ~mask[w[ok], u[ok]]
        keep &= ~outside
    return torch.as_tensor(keep)


class NerfEnsemble:
    """M voxel-grid NeRFs of one object, modelled in the cube ``[-half_size, half_size]^3``.

    Args:
        half_size: half the side of the modelled cube in the object frame (metres).
        members: ensemble size M (paper: 5).
        resolution: voxels per side (fast mode default: 32).
        seed: seed of the members' initialisation and of the ray sampling.
        config: optimisation settings.
    """

    def __init__(self, half_size: float, members: int = 5, resolution: int | None = None,
                 seed: int = 0, config: FitConfig | None = None,
                 device: torch.device | str | None = None) -> None:
        self.device = torch.device(device) if device is not None else default_device()
        self.resolution = resolution if resolution is not None else fast_or(64, 32)
        self.field = VoxelEnsembleField(members, self.resolution, half_size, seed).to(self.device)
        self.config = config or FitConfig()
        self.seed = seed
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.optimizer = torch.optim.Adam(self.field.parameters(), lr=self.config.lr, eps=1e-12)
        self.total_steps = 0
        self.total_seconds = 0.0

    @property
    def members(self) -> int:
        return self.field.members

    @property
    def half_size(self) -> float:
        return self.field.half_size

    # ------------------------------------------------------------------ training
    def fit(self, dataset: ViewDataset, steps: int | None = None, seconds: float | None = None,
            progress: bool = True, callback=None) -> FitReport:
        """Train all members on the dataset's rays (warm-started from the current state).

        Stops after ``steps`` steps or ``seconds`` wall seconds, whichever comes first (at least one
        of them must be given). ``callback(step, ensemble)``, if given, runs every 50 steps.
        """
        if steps is None and seconds is None:
            raise ValueError("give fit() a budget: steps=..., seconds=... or both")
        pool = dataset.ray_pool(self.half_size, self.device)
        if len(pool) == 0:
            raise ValueError("no training ray passes through the object's cube: check the poses")
        cfg = self.config
        n = len(pool)
        if self.total_steps == 0:
            self.field.occupancy.copy_(carve_occupancy(self.field.cell_centres(), dataset).to(self.device))
        losses: list[float] = []
        t0 = time.perf_counter()
        bar = tqdm(total=steps, desc="fit", disable=not progress, leave=False)
        step = 0
        while True:
            if steps is not None and step >= steps:
                break
            if seconds is not None and time.perf_counter() - t0 >= seconds:
                break
            idx = torch.randint(0, n, (min(cfg.batch_rays, n),), device=self.device, generator=self.generator)
            out = render_rays(self.field, pool.origins[idx], pool.dirs[idx], self.half_size,
                              cfg.n_samples, jitter=True, generator=self.generator)
            target = pool.rgb[idx]
            # each member's mean squared error, summed over members (members train independently)
            loss = ((out.rgb - target[None]) ** 2).sum(-1).mean(-1).sum()
            if cfg.mask_weight > 0:
                loss = loss + cfg.mask_weight * ((out.opacity - pool.mask[idx][None]) ** 2).mean(-1).sum()
            self.optimizer.zero_grad(set_to_none=False)
            loss.backward()
            self.field.add_tv_grad(cfg.tv_density, cfg.tv_colour)
            lr = cfg.lr * 0.5 ** (self.total_steps / cfg.lr_decay_steps)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            self.optimizer.step()
            step += 1
            self.total_steps += 1
            if self.total_steps >= cfg.warmup_steps and self.total_steps % cfg.occupancy_every == 0:
                self.field.update_occupancy()
            losses.append(loss.item() / self.members)
            bar.update(1)
            if step % 25 == 0:
                bar.set_postfix(loss=f"{losses[-1]:.4f}")
            if callback is not None and step % 50 == 0:
                callback(step, self)
        bar.close()
        elapsed = time.perf_counter() - t0
        self.total_seconds += elapsed
        return FitReport(step, elapsed, losses[-1] if losses else float("nan"), losses)

    # ------------------------------------------------------------------ rendering
    @torch.no_grad()
    def render(self, poses: np.ndarray, intr: Intrinsics, n_samples: int | None = None,
               chunk: int = 32768, with_weights: bool = False) -> EnsembleRender:
        """Render every member from camera-to-object poses (B, 4, 4) or (4, 4)."""
        poses = np.asarray(poses, dtype=float)
        if poses.ndim == 2:
            poses = poses[None]
        o, d = rays_from_poses(poses, intr, self.device)
        B, H, W, _ = o.shape
        out = self.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), n_samples, chunk, with_weights)
        M = self.members
        return EnsembleRender(
            rgb=out.rgb.view(M, B, H, W, 3),
            depth=out.depth.view(M, B, H, W),
            opacity=out.opacity.view(M, B, H, W),
            weights=out.weights.view(M, B, H, W, -1) if with_weights else None,
        )

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, n_samples: int | None = None,
                    chunk: int = 32768, with_weights: bool = False) -> RayOutputs:
        """Render flat rays (R, 3) in chunks; differentiable when called under autograd."""
        ns = n_samples or self.config.n_samples
        parts = [render_rays(self.field, origins[i:i + chunk], dirs[i:i + chunk], self.half_size, ns)
                 for i in range(0, origins.shape[0], chunk)]
        return RayOutputs(
            rgb=torch.cat([p.rgb for p in parts], 1),
            depth=torch.cat([p.depth for p in parts], 1),
            opacity=torch.cat([p.opacity for p in parts], 1),
            weights=torch.cat([p.weights for p in parts], 1) if with_weights else torch.empty(0),
            t=torch.cat([p.t for p in parts], 0) if with_weights else torch.empty(0),
        )

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        """Everything needed to resume: grids, optimiser state, settings."""
        return {
            "table": self.field.table.detach().cpu(),
            "optimizer": self.optimizer.state_dict(),
            "half_size": self.half_size,
            "members": self.members,
            "resolution": self.resolution,
            "seed": self.seed,
            "config": self.config.__dict__,
            "total_steps": self.total_steps,
        }

    def save(self, path) -> None:
        """Save to a file (``torch.save``)."""
        torch.save(self.state_dict(), path)

    @classmethod
    def load(cls, path, device=None) -> "NerfEnsemble":
        """Load an ensemble saved with :meth:`save`."""
        s = torch.load(path, map_location="cpu", weights_only=False)
        ens = cls(s["half_size"], s["members"], s["resolution"], s["seed"], FitConfig(**s["config"]), device)
        with torch.no_grad():
            ens.field.table.copy_(s["table"])
        ens.optimizer.load_state_dict(s["optimizer"])
        ens.total_steps = s["total_steps"]
        return ens
