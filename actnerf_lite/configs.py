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
    lr: float = 0.2
    lr_decay_steps: int = 300  # lr halves every this many steps (counted over all fits) ...
    lr_min: float = 0.05  # ... down to this floor, so that views added late are still learned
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
