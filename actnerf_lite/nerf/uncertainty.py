"""How uncertain the ensemble is about what a camera pose would see (paper eq. 3-5 and Table II).

Every measure is a per-pixel map (a heat map) and a per-pose score, the sum of the map over the
pose's rays (eq. 5):

* ``"rgb"`` (ours, eq. 3-4): ``(1/M) sum_k ||mu(r) - C_k(r)||^2`` over the RGB channels;
* ``"depth"``: variance of the rendered depth over members (used by grasping);
* ``"entropy"`` (Lee et al.): entropy of the ray's termination distribution, the weights
  ``alpha_i`` of eq. (2) of the ensemble-mean ray, with the probability ``1 - O`` of passing
  through everything as one more outcome (so an empty ray is certain, entropy 0);
* ``"epistemic"`` (Suenderhauf et al.): ``1 - mean_k O_k``, the probability that a ray does not
  terminate, averaged over members;
* ``"total"`` (Suenderhauf et al.): ``"rgb"`` + ``"epistemic"``.

For ``"entropy"``, ``"epistemic"`` and ``"total"`` the pixels outside the object mask are set to 0
(the paper's modification: otherwise every empty pixel has the maximal epistemic value 1). The
mask is the caller's (e.g. a segmented capture) or, for candidate poses that have no image yet,
the model's own: mean opacity above 0.5.

Scores differ by orders of magnitude between models, so the planner divides them by the mean
score over poses spread on a sphere around the object (:func:`normaliser`); lambda in
``L = lambda Gamma - U`` then means the same for every model.

The functions accept any ensemble-like object with ``render(poses, intr, n_samples=...,
with_weights=...) -> EnsembleRender`` (see :class:`actnerf_lite.nerf.ensemble.NerfEnsemble`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import MEASURES
from actnerf_lite.geometry import check_finite_pose, fibonacci_sphere, look_at, uniform_sphere
from actnerf_lite.nerf.ensemble import EnsembleRender

_NEEDS_WEIGHTS = ("entropy",)


@dataclass
class UncertaintyResult:
    """Heat maps ``maps`` (N, H, W) and per-pose scores ``scores`` (N,) (the maps' sums), numpy."""

    maps: np.ndarray
    scores: np.ndarray
    measure: str = "rgb"

    def normalised(self, norm: float) -> "UncertaintyResult":
        """The same result divided by a normaliser (see :func:`normaliser`)."""
        if not (np.isfinite(norm) and norm > 0):
            raise ValueError(f"the normaliser must be a positive number, got {norm}")
        return UncertaintyResult(self.maps / norm, self.scores / norm, self.measure)


def check_measure(measure: str) -> str:
    """Validate an uncertainty measure."""
    if measure not in MEASURES:
        raise ValueError(f"unknown uncertainty measure {measure!r}: choose one of {', '.join(MEASURES)}")
    return measure


def pixel_uncertainty(render: EnsembleRender, measure: str = "rgb",
                      mask: torch.Tensor | np.ndarray | None = None) -> torch.Tensor:
    """Per-pixel uncertainty (B, H, W) of an ensemble render (see the module docstring).

    ``mask`` (B, H, W) or (H, W), bool: the object's pixels, used by the masked measures; None means
    the model's own mask (mean opacity > 0.5).
    """
    check_measure(measure)
    if measure == "rgb":
        return render.rgb_variance
    if measure == "depth":
        return render.depth_variance
    if measure == "entropy":
        if render.weights is None:
            raise ValueError("entropy needs the ray weights: render with with_weights=True")
        w = render.weights.mean(0).clamp_min(0.0)  # ensemble-mean termination weights (B, H, W, N)
        miss = (1.0 - w.sum(-1, keepdim=True)).clamp_min(0.0)
        p = torch.cat([w, miss], -1)
        p = p / p.sum(-1, keepdim=True).clamp_min(1e-12)
        u = -(p * torch.log(p.clamp_min(1e-12))).sum(-1)
    else:
        u = 1.0 - render.opacity.mean(0).clamp(0.0, 1.0)
        if measure == "total":
            u = u + render.rgb_variance
    if mask is None:
        m = render.opacity.mean(0) > 0.5
    else:
        m = torch.as_tensor(np.asarray(mask, dtype=bool), device=u.device)
        if m.ndim == 2:
            m = m.expand_as(u)
        if m.shape != u.shape:
            raise ValueError(f"mask shape {tuple(m.shape)} does not match the images {tuple(u.shape)}")
    return u * m


def pose_uncertainty(ensemble, poses_obj: np.ndarray, intr: Intrinsics, measure: str = "rgb",
                     mask: np.ndarray | None = None, chunk: int = 64,
                     n_samples: int | None = None) -> UncertaintyResult:
    """Uncertainty heat maps and scores (eq. 5: the sum over a pose's rays) for camera-to-object
    poses (N, 4, 4) or (4, 4), rendered at ``intr`` with ``n_samples`` samples per ray.

    Candidate scoring is fast at low resolution (16-24 px) and with 24-32 samples; ``chunk`` poses
    are rendered at a time. ``mask`` (N, H, W) selects the object's pixels for the masked measures.
    """
    check_measure(measure)
    poses = check_finite_pose(poses_obj, "poses_obj").reshape(-1, 4, 4)
    if len(poses) == 0:
        raise ValueError("pose_uncertainty: no poses given")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool).reshape(len(poses), intr.height, intr.width)
    maps = []
    for i in range(0, len(poses), chunk):
        render = ensemble.render(poses[i:i + chunk], intr, n_samples=n_samples,
                                 with_weights=measure in _NEEDS_WEIGHTS)
        m = None if mask is None else mask[i:i + chunk]
        maps.append(pixel_uncertainty(render, measure, m).detach().cpu().numpy().astype(np.float64))
    maps_np = np.concatenate(maps)
    return UncertaintyResult(maps_np, maps_np.sum(axis=(1, 2)), measure)


def sphere_poses(n: int, radius: float, seed: int | None = 0) -> np.ndarray:
    """``n`` camera-to-object poses looking at the origin from a sphere of ``radius``: uniformly
    random directions for an integer ``seed``, a Fibonacci lattice for ``seed=None``."""
    if n < 1:
        raise ValueError(f"need at least one pose on the sphere, got n={n}")
    if not radius > 0:
        raise ValueError(f"the sphere radius must be positive, got {radius}")
    dirs = fibonacci_sphere(n) if seed is None else uniform_sphere(n, np.random.default_rng(seed))
    return look_at(dirs * radius)


def default_radius(ensemble) -> float:
    """A camera distance that frames the modelled cube: 3 x its half side (about the kit's
    ``ObjectModel.view_radius``), at least 0.15 m."""
    return max(0.15, 3.0 * float(ensemble.half_size))


def normaliser(ensemble, intr: Intrinsics, measure: str = "rgb", n: int = 64, seed: int | None = 0,
               radius: float | None = None, n_samples: int | None = None) -> float:
    """Mean uncertainty score over ``n`` poses on a sphere of ``radius`` around the object (default
    :func:`default_radius`), with the same intrinsics and samples as the scores it normalises."""
    radius = default_radius(ensemble) if radius is None else radius
    scores = pose_uncertainty(ensemble, sphere_poses(n, radius, seed), intr, measure, n_samples=n_samples).scores
    norm = float(scores.mean())
    if not (np.isfinite(norm) and norm > 0):
        raise ValueError(f"the model's mean {measure} uncertainty over the sphere is {norm}: "
                         "nothing to normalise by (is the ensemble empty or all members identical?)")
    return norm


def normalised_uncertainty(ensemble, poses_obj: np.ndarray, intr: Intrinsics, measure: str = "rgb",
                           norm: float | None = None, n: int = 64, seed: int | None = 0,
                           radius: float | None = None, n_samples: int | None = None,
                           mask: np.ndarray | None = None) -> UncertaintyResult:
    """:func:`pose_uncertainty` divided by :func:`normaliser` (computed unless ``norm`` is given),
    so that 1 means "as uncertain as an average view of this model"."""
    if norm is None:
        norm = normaliser(ensemble, intr, measure, n, seed, radius, n_samples)
    return pose_uncertainty(ensemble, poses_obj, intr, measure, mask=mask, n_samples=n_samples).normalised(norm)
