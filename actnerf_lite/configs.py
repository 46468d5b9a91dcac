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
    """Optimisation settings (defaults measured on 2 CPU cores, see ``python -m actnerf_lite bench``)."""

    batch_rays: int = 4096
    n_samples: int = 64  # samples per ray inside the cube
    lr: float = 0.1
    mask_weight: float = 0.1  # opacity vs mask (segmented images)
    # total variation, added straight to the grid gradient; 0 by default: at these settings any
    # weight large enough to matter lowered the held-out PSNR per step
    tv_density: float = 0.0
    tv_colour: float = 0.0
    lr_decay_steps: int = 2000  # lr halves every this many steps
    warmup_steps: int = 30  # steps before the occupancy grid follows the learned density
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
class LoopConfig:
    """One active-learning run (paper IV, protocol of V-A): the object, the policy, the budgets.

    Start: ``initial_views`` captures from seeded reachable upper-hemisphere poses, then
    ``iterations`` iterations of: grasp check, decision, ``views_per_iteration`` captures (the
    first at the chosen pose, the others at it perturbed by ``perturb_pos_m`` / ``perturb_rot_deg``,
    as the authors' protocol does), warm-started training. Budgets are counts (steps,
    iterations), so a seed gives the same run on a busy or a quiet machine; ``budget`` stops
    before the action whose cost Gamma (eq. 8, alpha_3 per flip) would exceed it.
    """

    object: str = "cheezit"
    policy: str = "ours"  # ours | random | furthest
    flip: bool = True  # allow Flip() actions (at most max_flips of them)
    iterations: int = field(default_factory=lambda: fast_or(20, 3))
    seed: int = 0
    budget: float | None = None  # cumulative Gamma; paper V-C: 2 without flip, 3 with
    masks: str = "classical"  # "classical" segmenter or "sim" (the simulator's ids)
    measure: str = "rgb"  # the uncertainty measure of ours (Table II)
    initial_views: int = 5
    views_per_iteration: int = 2
    perturb_pos_m: float = 0.007
    perturb_rot_deg: float = 3.0
    image_size: int = field(default_factory=lambda: fast_or(64, 32))
    members: int = 5
    initial_steps: int = field(default_factory=lambda: fast_or(300, 40))
    steps_per_iteration: int = field(default_factory=lambda: fast_or(40, 10))
    eval_every: int = field(default_factory=lambda: fast_or(4, 0))  # 0: only the start and the end
    n_validation: int = field(default_factory=lambda: fast_or(64, 16))
    max_flips: int = 1
    min_shell_radius: float = 0.25  # metres; the paper's 0.35 m framed 800 px images
    recovery_views: int = 4
    pose_noise: bool = False  # robustness studies: images from a pose 7 mm / 3 deg off the stored one
