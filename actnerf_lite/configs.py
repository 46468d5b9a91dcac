"""The kit's settings, one dataclass per stage, each default stated once.

Every stage takes its settings as one of these objects (``dataclasses.replace`` makes a variant);
the command line reads its ``--help`` defaults from them. Sizes that the fast mode
(``ACTNERF_FAST=1``) shrinks are ``field(default_factory=lambda: fast_or(real, fast))``, read when
the object is made. This module imports neither torch nor MuJoCo, so the command line's help is
instant.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from actnerf_lite.config import fast_or


@dataclass
class FitConfig:
    """NeRF training settings and the default training budget (``python -m actnerf_lite bench``
    measures them on this machine; the ensemble's module docstring explains the occupancy
    scheme)."""

    #: default budget in steps of ``fit``, ``fit_object`` and the fits of ``reproduce table3``:
    #: reproducible, unlike seconds (``--seconds`` stays an option for benchmarks)
    steps: int = field(default_factory=lambda: fast_or(400, 60))
    batch_rays: int = 4096
    n_samples: int = 64  # samples per ray inside the cube
    lr: float = 0.1
    lr_decay_steps: int = 2000  # lr halves every this many steps (counted over all fits)
    mask_weight: float = 0.1  # opacity vs mask (segmented images)
    carve_votes: int = 2  # views that must see a cell as background before it is carved empty
    warmup_steps: int = 30  # steps after each space carving before the occupancy follows the density
    occupancy_every: int = 16  # refresh the occupancy grid every this many steps


@dataclass
class PlannerConfig:
    """Search settings (defaults: method.md; fast mode shrinks them)."""

    n_candidates: int = field(default_factory=lambda: fast_or(300, 64))
    k: int = field(default_factory=lambda: fast_or(10, 4))
    min_sep_deg: float = 40.0
    shell: tuple[float, float] = (0.8, 1.2)
    score_res: int = field(default_factory=lambda: fast_or(20, 12))  # px, square candidate renders
    score_samples: int = field(default_factory=lambda: fast_or(32, 24))  # samples per ray
    norm_poses: int = field(default_factory=lambda: fast_or(64, 24))
    border_margin: float = 0.04  # share of the image width kept free around the object
    refine: str = "pattern"  # "pattern", "gradient" or "none"
    refine_iters: int = field(default_factory=lambda: fast_or(6, 2))  # pattern-search iterations
    grad_steps: int = 60
    grad_patience: int = 12
    grad_lr: float = 3e-3
    kind: str = "rgb"
    flip_axis: str = "x"


@dataclass
class ActiveNeRFConfig:
    """The ActiveNeRF learner (Pan et al., ECCV 2022): one voxel-grid field with a variance head.

    The optimisation settings match :class:`FitConfig` so that ActiveNeRF and the ensemble differ
    only in the model and the loss; ``beta_min`` and ``density_weight`` are ActiveNeRF's own.
    """

    resolution: int = field(default_factory=lambda: fast_or(64, 32))  # voxels per side
    batch_rays: int = 4096
    n_samples: int = 64  # samples per ray inside the cube
    lr: float = 0.1
    lr_decay_steps: int = 2000  # lr halves every this many steps
    beta_min: float = 0.01  # floor of the per-sample variance beta^2 (ActiveNeRF's beta_min)
    beta_init: float = 0.0  # initial variance logit everywhere: beta^2 = softplus(0) + 0.01 = 0.70
    density_weight: float = 0.01  # weight of the mean-density term (ActiveNeRF's w)
    # "stable": each ray's loss weighted by its (detached) variance, the weights detached in it;
    # "activenerf": the loss as ActiveNeRF's code has it (see actnerf_lite.activenerf)
    loss: str = "stable"
    # opacity vs mask, as the ensemble trains on segmented views (0: ActiveNeRF's loss alone)
    mask_weight: float = 0.1
    warmup_steps: int = 30  # steps before the occupancy grid follows the learned density
    occupancy_every: int = 16  # refresh the occupancy grid every this many steps


@dataclass
class AcquisitionConfig:
    """How the model-based baselines (ActiveNeRF, FisherRF) score candidate views.

    The candidates are those of the planner (:class:`PlannerConfig`: the same count, shell and
    border margin), rendered small, as the planner scores them.
    """

    n_candidates: int = field(default_factory=lambda: fast_or(300, 64))
    shell: tuple[float, float] = (0.8, 1.2)
    border_margin: float = 0.04  # share of the image width kept free around the object
    image_size: int = field(default_factory=lambda: fast_or(20, 12))  # px per side of a candidate render
    n_samples: int = field(default_factory=lambda: fast_or(32, 24))  # samples per ray
    n_alternatives: int = 10  # fallback poses returned with the choice, best first
