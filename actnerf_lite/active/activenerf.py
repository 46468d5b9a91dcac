"""ActiveNeRF (Pan et al., ECCV 2022) as a learner and as a view-selection policy.

The learner (:class:`ActiveNeRF`) is one voxel-grid field (the kit's
:class:`~actnerf_lite.nerf.fields.VoxelEnsembleField` with one member) plus a variance head: a second
voxel table of logits ``b`` read by the same trilinear interpolation, giving each sample a
variance

    beta_i^2 = softplus(b_i) + beta_min        (beta_min = 0.01, ActiveNeRF's floor)

and each ray the rendered variance ``V = sum_i w_i^2 beta_i^2`` (``w_i`` = the alpha_i of
eq. 2). ActiveNeRF's loss, as its reference code averages it over a batch of rays, is

    mean_rays[ mean_rgb (C - C^)^2 / (2 V) + 0.5 log V + w mean_samples sigma ]

(the colour error averaged over the 3 channels, so that ``V`` is a per-channel variance and the
loss a Gaussian negative log-likelihood whose minimum over ``V`` is the ray's mean squared
error), ``w = 0.01``, ``sigma`` the density with the modelled cube scaled to ``[-1, 1]^3`` (as
NeRF's synthetic scenes are). ``ActiveNeRFConfig(loss="activenerf")`` trains exactly that.

On a free voxel grid that loss degrades the model: a lower exposed PSNR than the same field
trained on the squared error (``benchmarks/ablations/bench_activenerf_loss.py`` measures it;
``benchmarks/ablations/results/README.md`` has the figures), for two reasons. The gradient of
``0.5 log V`` through the weights rewards spreading the density along each ray (a lower
``sum w_i^2`` at the same opacity, so the model turns into fog: small sample weights throughout), and
the ``1 / V`` factor starves the colour of the rays the head calls uncertain (the pitfall of
Seitzer et al., ICLR 2022). An MLP's smoothness, which ActiveNeRF relies on, resists both; a
voxel grid does not. The default ``loss="stable"`` therefore departs in two ways: ``V`` is
computed with the weights detached (the head estimates the variance of the geometry it is given)
and each ray's loss is weighted by its detached ``6 V`` (Seitzer et al.'s beta-NLL with their
beta = 1; the factor makes the colour's gradient the ensemble's squared error summed over the
channels). The fixed point is unchanged (``V`` = the squared error); the same test gives about
the squared error's PSNR. Like the ensemble, the learner trains on the segmented views with a
black background and, by default, the kit's opacity-vs-mask term
(:attr:`ActiveNeRFConfig.mask_weight`; 0 leaves ActiveNeRF's loss alone).

The acquisition (:class:`ActiveNeRFPolicy`, ActiveNeRF's posterior variance reduction): adding a
candidate view's ray ``r`` turns each sample's prior variance ``beta_i^2`` into the posterior
``(1 / beta_i^2 + w_i^2 / V(r))^-1``; the view's score is the reduction summed over its rays and
samples, ``sum beta_i^4 w_i^2 / (V + w_i^2 beta_i^2)``, and the view with the largest reduction
is taken. One departure: ``V`` is floored by ``beta_min`` (the variance of one opaque sample at
the floor). ActiveNeRF's density is a ReLU, exactly 0 in empty space, so empty rays add nothing;
the kit's softplus density is never 0, and since the reduction does not depend on the scale of
the weights, a ray through faint empty-space density would count as much as one that hits the
object: on the Cheez-It box above an empty ray counts more than an object ray without the floor,
far less with it (the same benchmark).

The ActNeRF paper's protocol (section V-B) gives ActiveNeRF no grasp-based flip (its partial
model has no precise surface to grasp): an external manipulator flips the object at a fixed
iteration and the post-flip pose is known exactly. The policy therefore never flips itself; it
carries the iteration (:attr:`ActiveNeRFPolicy.flip_at_iteration`) for the loop to act on.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from actnerf_lite.active.acquisition import candidate_poses, ranked_action, scoring_intrinsics
from actnerf_lite.active.planning import RobotState
from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.config import device as default_device
from actnerf_lite.configs import AcquisitionConfig, ActiveNeRFConfig
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.ensemble import EnsembleRender, FitReport, carve_occupancy
from actnerf_lite.nerf.fields import VoxelEnsembleField, trilinear
from actnerf_lite.nerf.rendering import RayOutputs, render_rays
from actnerf_lite.progress import progress as progress_bar

#: Added to the rendered variance in the loss and the acquisition (as ActiveNeRF's code does):
#: an empty ray has V = 0.
VARIANCE_EPS: float = 1e-9
#: The training losses (module docstring).
LOSSES: tuple[str, ...] = ("stable", "activenerf")


class VarianceVoxelField(VoxelEnsembleField):
    """One voxel-grid radiance field plus a variance head: a (R^3, 1) table of logits ``b``,
    ``beta^2 = softplus(b) + beta_min`` at any point (trilinear, like density and colour)."""

    def __init__(self, resolution: int, half_size: float, seed: int = 0, beta_min: float = 0.01,
                 beta_init: float = 0.0) -> None:
        super().__init__(1, resolution, half_size, seed)
        if not beta_min > 0:
            raise ValueError(f"beta_min must be positive (it floors the variance), got {beta_min}")
        self.beta_min = float(beta_min)
        self.beta_table = torch.nn.Parameter(torch.full((resolution**3, 1), float(beta_init)))

    def density_beta2(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density (1/m) and variance ``beta^2`` at object-frame points (P, 3), each (P,), read by
        one interpolation of the density and variance logits (the points must lie in the cube)."""
        both = torch.cat([self.table[:, :1], self.beta_table], 1)
        out = trilinear(both, pts / self.half_size, self.resolution)
        return F.softplus(out[:, 0]) * self.sigma_scale, F.softplus(out[:, 1]) + self.beta_min

    def beta2_grid(self) -> torch.Tensor:
        """``beta^2`` at the voxels, indexed [z, y, x]."""
        R = self.resolution
        return (F.softplus(self.beta_table.detach()) + self.beta_min).view(R, R, R)


@dataclass
class VarianceRayOutputs(RayOutputs):
    """:class:`~actnerf_lite.nerf.rendering.RayOutputs` (one member) plus ActiveNeRF's variance."""

    variance: torch.Tensor = field(default_factory=lambda: torch.empty(0))  # (1, R) sum_i w_i^2 beta_i^2
    beta2: torch.Tensor = field(default_factory=lambda: torch.empty(0))  # (1, R, N) when with_weights


@dataclass
class VarianceRender(EnsembleRender):
    """:class:`~actnerf_lite.nerf.ensemble.EnsembleRender` of one member plus the rendered variance."""

    variance: torch.Tensor | None = None  # (B, H, W)


class ActiveNeRF:
    """ActiveNeRF's model of one object in the cube ``[-half_size, half_size]^3`` (module docstring).

    The same interface as :class:`~actnerf_lite.nerf.ensemble.NerfEnsemble` (``fit``, ``render``,
    ``render_rays``, ``field.density_grid``, ``state_dict``, ...) with ``members`` = 1, so the
    loop, the metrics and grasping take either.
    """

    def __init__(self, half_size: float, config: ActiveNeRFConfig | None = None, seed: int = 0,
                 device: torch.device | str | None = None) -> None:
        self.config = config if config is not None else ActiveNeRFConfig()
        if self.config.loss not in LOSSES:
            raise ValueError(f"unknown ActiveNeRF loss {self.config.loss!r}: choose one of {', '.join(LOSSES)}")
        self.device = torch.device(device) if device is not None else default_device()
        self.seed = int(seed)
        cfg = self.config
        self.field = VarianceVoxelField(cfg.resolution, half_size, seed, cfg.beta_min, cfg.beta_init).to(self.device)
        self.optimizer = torch.optim.Adam(self.field.parameters(), lr=cfg.lr, eps=1e-12)
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed)
        self.total_steps = 0
        self.total_seconds = 0.0
        self.carved_views = 0  # number of dataset views the occupancy grid was last carved from
        self.carve_step = 0  # total_steps at that carving

    @property
    def members(self) -> int:
        return 1

    @property
    def half_size(self) -> float:
        return self.field.half_size

    @property
    def resolution(self) -> int:
        return self.field.resolution

    # ------------------------------------------------------------------ rendering
    def _render(self, origins: torch.Tensor, dirs: torch.Tensor, n_samples: int, jitter: bool = False,
                generator: torch.Generator | None = None) -> tuple[RayOutputs, torch.Tensor, torch.Tensor]:
        """The kit's renderer, then the variance head at the same samples: (outputs, beta^2 (R, N),
        mean density per ray (R,) in units of 1/half_size)."""
        out = render_rays(self.field, origins, dirs, self.half_size, n_samples, jitter, generator)
        R, N = out.t.shape
        pts = (origins[:, None, :] + dirs[:, None, :] * out.t[..., None]).reshape(-1, 3)
        live = self.field.occupied(pts).nonzero()[:, 0]  # the samples the field evaluates
        sigma, beta2 = self.field.density_beta2(pts[live])
        beta2 = beta2.new_zeros(R * N).index_copy(0, live, beta2).view(R, N)
        sigma_mean = sigma.new_zeros(R * N).index_copy(0, live, sigma).view(R, N).mean(-1) * self.half_size
        return out, beta2, sigma_mean

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, n_samples: int | None = None,
                    chunk: int = 32768, with_weights: bool = False) -> VarianceRayOutputs:
        """Render flat rays (R, 3) in chunks: the one member's outputs (leading dimension 1) and
        the rendered variance; the weights, positions and per-sample ``beta^2`` with
        ``with_weights``. Differentiable under autograd."""
        ns = n_samples or self.config.n_samples
        parts = []
        for i in range(0, origins.shape[0], chunk):
            out, beta2, _ = self._render(origins[i:i + chunk], dirs[i:i + chunk], ns)
            parts.append((out, beta2, (out.weights**2 * beta2[None]).sum(-1)))
        empty = torch.empty(0)
        return VarianceRayOutputs(
            rgb=torch.cat([p[0].rgb for p in parts], 1),
            depth=torch.cat([p[0].depth for p in parts], 1),
            opacity=torch.cat([p[0].opacity for p in parts], 1),
            weights=torch.cat([p[0].weights for p in parts], 1) if with_weights else empty,
            t=torch.cat([p[0].t for p in parts], 0) if with_weights else empty,
            variance=torch.cat([p[2] for p in parts], 1),
            beta2=torch.cat([p[1] for p in parts], 0)[None] if with_weights else empty,
        )

    @torch.no_grad()
    def render(self, poses: np.ndarray, intr: Intrinsics, n_samples: int | None = None,
               chunk: int = 32768, with_weights: bool = False) -> VarianceRender:
        """Render from camera-to-object poses (B, 4, 4) or (4, 4): rgb (1, B, H, W, 3), depth and
        opacity (1, B, H, W), the variance (B, H, W)."""
        poses = np.asarray(poses, dtype=float)
        if poses.ndim == 2:
            poses = poses[None]
        o, d = rays_from_poses(poses, intr, self.device)
        B, H, W, _ = o.shape
        out = self.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), n_samples, chunk, with_weights)
        return VarianceRender(rgb=out.rgb.view(1, B, H, W, 3), depth=out.depth.view(1, B, H, W),
                              opacity=out.opacity.view(1, B, H, W),
                              weights=out.weights.view(1, B, H, W, -1) if with_weights else None,
                              variance=out.variance.view(B, H, W))

    # ------------------------------------------------------------------ training
    def loss(self, origins: torch.Tensor, dirs: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
             jitter: bool = False, generator: torch.Generator | None = None) -> torch.Tensor:
        """The training loss on a batch of rays (module docstring: ``config.loss``), plus the
        opacity-vs-mask term."""
        cfg = self.config
        out, beta2, sigma_mean = self._render(origins, dirs, cfg.n_samples, jitter, generator)
        faithful = cfg.loss == "activenerf"
        w = out.weights[0] if faithful else out.weights[0].detach()
        V = (w**2 * beta2).sum(-1) + VARIANCE_EPS
        err2 = ((out.rgb[0] - target) ** 2).mean(-1)
        per_ray = err2 / (2.0 * V) + 0.5 * torch.log(V) + cfg.density_weight * sigma_mean
        if not faithful:
            per_ray = 6.0 * V.detach() * per_ray
        loss = per_ray.mean()
        if cfg.mask_weight > 0:
            loss = loss + cfg.mask_weight * ((out.opacity[0] - mask) ** 2).mean()
        return loss

    def _carve(self, dataset: ViewDataset) -> None:
        """(Re)carve the occupancy grid from every view when views were added since the last carving,
        so that new views (e.g. of the underside after a flip) can fill space a density refresh had
        emptied; the density refreshes pause for ``warmup_steps`` after it."""
        if len(dataset) == self.carved_views:
            return
        self.field.occupancy.copy_(carve_occupancy(self.field.cell_centres(), dataset).to(self.device))
        self.carved_views, self.carve_step = len(dataset), self.total_steps

    def fit(self, dataset: ViewDataset, steps: int | None = None, seconds: float | None = None,
            progress: bool = True) -> FitReport:
        """Train on the dataset's rays, warm-started from the current state; stops after ``steps``
        steps (the reproducible budget) or ``seconds`` wall seconds, whichever comes first."""
        if steps is None and seconds is None:
            raise ValueError("give fit() a budget: steps=..., seconds=... or both")
        pool = dataset.ray_pool(self.half_size, self.device)
        if len(pool) == 0:
            raise ValueError("no training ray passes through the object's cube: check the poses")
        cfg = self.config
        self._carve(dataset)
        n = len(pool)
        losses: list[float] = []
        t0 = time.perf_counter()
        bar = progress_bar(steps, "fit ActiveNeRF", progress)
        step = 0
        while (steps is None or step < steps) and (seconds is None or time.perf_counter() - t0 < seconds):
            idx = torch.randint(0, n, (min(cfg.batch_rays, n),), device=self.device, generator=self.generator)
            loss = self.loss(pool.origins[idx], pool.dirs[idx], pool.rgb[idx], pool.mask[idx], True, self.generator)
            self.optimizer.zero_grad(set_to_none=False)
            loss.backward()
            lr = cfg.lr * 0.5 ** (self.total_steps / cfg.lr_decay_steps)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            self.optimizer.step()
            step += 1
            self.total_steps += 1
            if (self.total_steps - self.carve_step >= cfg.warmup_steps
                    and self.total_steps % cfg.occupancy_every == 0):
                self.field.update_occupancy()
            losses.append(loss.item())
            bar.update(1)
        bar.close()
        elapsed = time.perf_counter() - t0
        self.total_seconds += elapsed
        return FitReport(step, elapsed, losses[-1] if losses else float("nan"), losses)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        """Everything needed to resume bit for bit (tensors and plain values only)."""
        return {
            "kind": "activenerf",
            "table": self.field.table.detach().cpu().clone(),
            "beta_table": self.field.beta_table.detach().cpu().clone(),
            "occupancy": self.field.occupancy.cpu().clone(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "half_size": self.half_size,
            "seed": self.seed,
            "config": asdict(self.config),
            "total_steps": self.total_steps,
            "total_seconds": self.total_seconds,
            "carved_views": self.carved_views,
            "carve_step": self.carve_step,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict` of a learner with the same resolution and cube."""
        if state.get("kind") != "activenerf":
            raise ValueError("not an ActiveNeRF state (no kind='activenerf'): load it with the class that saved it")
        if state["table"].shape != self.field.table.shape or state["half_size"] != self.half_size:
            raise ValueError(f"the saved model has {state['config']['resolution']}^3 voxels over half size "
                             f"{state['half_size']} m, this one {self.resolution}^3 over {self.half_size} m: "
                             "build it with ActiveNeRF.from_state_dict(state)")
        with torch.no_grad():
            self.field.table.copy_(state["table"])
            self.field.beta_table.copy_(state["beta_table"])
            self.field.occupancy.copy_(state["occupancy"])
        if "optimizer" in state:  # a finished model may be saved without it (it is not trained further)
            self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.total_steps = int(state["total_steps"])
        self.total_seconds = float(state["total_seconds"])
        self.carved_views, self.carve_step = int(state["carved_views"]), int(state["carve_step"])

    @classmethod
    def from_state_dict(cls, state: dict, device: torch.device | str | None = None) -> "ActiveNeRF":
        """A learner rebuilt from a :meth:`state_dict`."""
        model = cls(state["half_size"], ActiveNeRFConfig(**state["config"]), state["seed"], device)
        model.load_state_dict(state)
        return model

    def save(self, path) -> None:
        """Save to a file (tensors and plain values, loadable with ``weights_only=True``)."""
        torch.save(self.state_dict(), path)

    @classmethod
    def load(cls, path, device: torch.device | str | None = None) -> "ActiveNeRF":
        """Load a learner saved with :meth:`save`."""
        return cls.from_state_dict(torch.load(path, map_location="cpu", weights_only=True), device)


# ---------------------------------------------------------------------------------- acquisition
@torch.no_grad()
def expected_variance_reduction(model: ActiveNeRF, poses_obj: np.ndarray, intr: Intrinsics,
                                n_samples: int | None = None, chunk: int = 32) -> np.ndarray:
    """ActiveNeRF's acquisition score of camera-to-object poses (N, 4, 4): the prior minus the
    posterior variance, ``sum beta_i^2 - (1 / beta_i^2 + w_i^2 / V)^-1``, summed over each
    view's rays and samples, ``V`` floored by ``beta_min`` (module docstring), (N,)."""
    if not isinstance(getattr(model, "field", None), VarianceVoxelField):
        raise ValueError("ActiveNeRF's acquisition needs a model with a variance head: train an "
                         "actnerf_lite.active.activenerf.ActiveNeRF learner, not an ensemble")
    poses = np.asarray(poses_obj, float).reshape(-1, 4, 4)
    scores = []
    for i in range(0, len(poses), chunk):
        o, d = rays_from_poses(poses[i:i + chunk], intr, model.device)
        B = o.shape[0]
        out = model.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), n_samples, with_weights=True)
        w2b2 = out.weights[0] ** 2 * out.beta2[0]
        V = out.variance[0][:, None] + model.field.beta_min  # floored (module docstring)
        per_ray = (out.beta2[0] * w2b2 / (V + w2b2)).sum(-1)
        scores.append(per_ray.view(B, -1).sum(1).double().cpu().numpy())
    return np.concatenate(scores)


@dataclass
class ActiveNeRFPolicy:
    """ActiveNeRF's view selection: of the reachable, in-frame shell candidates, the one with the
    largest expected variance reduction (needs the :class:`ActiveNeRF` learner).

    ``flip_at_iteration``: the iteration (counted from 0) before whose view selection the loop
    flips the object by an external manipulator and sets the believed pose to the true post-flip
    pose, in runs with flips (ActNeRF paper V-B: "a predetermined flip ... at a specific
    iteration, assuming accurate post-flip object pose knowledge"). The paper does not say which
    iteration; the default 10 is the middle of its 20 iterations, so that both sides of the object
    get the same number of views. ``choose`` itself never flips (ActiveNeRF cannot grasp) and
    ignores a flip the state offers.
    """

    config: AcquisitionConfig | None = None
    flip_at_iteration: int = 10
    name: str = "activenerf"
    learner: str = "activenerf"  # the loop trains an ActiveNeRF learner (actnerf_lite.active.learners)

    @classmethod
    def for_loop(cls, cfg) -> "ActiveNeRFPolicy":
        """The policy of a loop run (a LoopConfig): its external flip in the middle of the run's
        iterations (of at most the paper's 20)."""
        return cls(flip_at_iteration=max(1, min(cfg.iterations, 20) // 2))

    def flip_due(self, iteration: int) -> bool:
        """Whether the loop flips the object (externally, true pose) before ``iteration``'s view."""
        return int(iteration) == self.flip_at_iteration

    def choose(self, ensemble: ActiveNeRF, dataset: ViewDataset, robot_state: RobotState, intr: Intrinsics,
               rng: np.random.Generator):
        """The next Move (an :class:`~actnerf_lite.active.planning.Action`, ``U`` = the variance reduction)."""
        t0 = time.perf_counter()
        cfg = self.config or AcquisitionConfig()
        score_intr = scoring_intrinsics(intr, cfg)
        T_world, T_obj, counts = candidate_poses(ensemble, dataset, robot_state, score_intr, rng, cfg)
        scores = expected_variance_reduction(ensemble, T_obj, score_intr, cfg.score_samples)
        return ranked_action(robot_state, T_world, T_obj, scores, counts, t0, cfg.n_alternatives,
                             note="U: ActiveNeRF's expected variance reduction (sum over the view's samples)")
