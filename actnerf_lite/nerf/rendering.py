"""Volume rendering, eq. (1)-(2) of the paper.

Rays are sampled only inside the axis-aligned cube ``[-h, h]^3`` that holds the object (the object
frame's origin is the cube's centre). The chord ``[t_near, t_far]`` is cut into ``N`` bins with
edges ``e_0..e_N``; sample ``i`` sits inside bin ``i`` (at its centre, or jittered while training),
and ``delta_i = e_{i+1} - e_i``. Then, exactly as eq. (2),

    alpha_i = exp(-sum_{j<i} sigma_j delta_j) * (1 - exp(-sigma_i delta_i))
    C = sum_i alpha_i c_i,   D = sum_i alpha_i t_i,   O = sum_i alpha_i.

Nothing is added for the background, so an empty ray renders black with zero opacity: the
segmented training images have a black background.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

#: A field maps points (P, 3) to density (M, P) and colour (M, P, 3) for M ensemble members.
Field = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def ray_box_intersect(
    origins: torch.Tensor, dirs: torch.Tensor, half_size: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Slab test against the cube ``[-h, h]^3``.

    Returns ``t_near``, ``t_far`` (clamped to >= 0) and ``hit`` (bool), each of shape (R,).
    """
    inv = 1.0 / torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
    t0 = (-half_size - origins) * inv
    t1 = (half_size - origins) * inv
    t_near = torch.minimum(t0, t1).amax(dim=-1).clamp_min(0.0)
    t_far = torch.maximum(t0, t1).amin(dim=-1)
    hit = t_far > t_near
    return t_near, torch.where(hit, t_far, t_near), hit


def sample_bins(
    t_near: torch.Tensor, t_far: torch.Tensor, n_samples: int, jitter: bool = False,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample positions ``t`` (R, N) and bin widths ``delta`` (R, N) along each chord."""
    u = torch.linspace(0.0, 1.0, n_samples + 1, device=t_near.device)
    edges = t_near[:, None] + (t_far - t_near)[:, None] * u[None]
    delta = edges[:, 1:] - edges[:, :-1]
    if jitter:
        frac = torch.rand(delta.shape, device=delta.device, generator=generator)
    else:
        frac = torch.full_like(delta, 0.5)
    t = edges[:, :-1] + frac * delta
    return t, delta


@dataclass
class RayOutputs:
    """Per-member rendering of R rays: leading dimension M (ensemble members)."""

    rgb: torch.Tensor  # (M, R, 3)
    depth: torch.Tensor  # (M, R) distance along the ray, eq. (1)
    opacity: torch.Tensor  # (M, R)
    weights: torch.Tensor  # (M, R, N) the alpha_i of eq. (2); empty when left out (with_weights=False)
    t: torch.Tensor  # (R, N) sample positions


def composite(sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, delta: torch.Tensor) -> RayOutputs:
    """Quadrature of eq. (1)-(2) on a dense grid of samples (every ray has N of them).

    Args:
        sigma: densities (M, R, N), >= 0.
        rgb: colours (M, R, N, 3).
        t, delta: sample positions and bin widths (R, N).
    """
    tau = sigma * delta  # optical thickness of each bin
    # exclusive cumulative sum: transmittance before bin i
    trans = torch.exp(-(torch.cumsum(tau, dim=-1) - tau))
    weights = trans * (1.0 - torch.exp(-tau))
    return RayOutputs(
        rgb=(weights[..., None] * rgb).sum(dim=-2),
        depth=(weights * t).sum(dim=-1),
        opacity=weights.sum(dim=-1),
        weights=weights,
        t=t,
    )


def composite_packed(sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, delta: torch.Tensor,
                     ray: torch.Tensor, n_rays: int) -> tuple[torch.Tensor, ...]:
    """Eq. (1)-(2) over only the samples that were evaluated: K samples, sorted by ray and, within
    a ray, by ``t``; skipped samples have zero density, so leaving them out changes nothing.

    Args:
        sigma: densities (K, M); rgb: colours (K, M, 3) (samples first, M members);
        t, delta: positions and bin widths (K,); ray: the ray of each sample (K,), non-decreasing;
        n_rays: R.

    Returns rgb (M, R, 3), depth (M, R), opacity (M, R) and the weights alpha_i (K, M). The
    per-ray exclusive sum of the optical thickness is one running sum over all K samples minus
    its value at each ray's first sample, in float64 so that the difference keeps float32
    precision however long the running sum grows.
    """
    tau = sigma * delta[:, None]
    tau64 = tau.double()
    run = torch.cumsum(tau64, dim=0) - tau64  # exclusive running sum (K, M)
    counts = torch.bincount(ray, minlength=n_rays)
    first = (torch.cumsum(counts, 0) - counts)[ray]  # index of each sample's ray's first sample
    trans = torch.exp(run[first] - run).to(sigma.dtype)
    weights = trans * -torch.expm1(-tau)  # (K, M)
    M = sigma.shape[1]
    per_ray = torch.cat([weights[..., None] * rgb, (weights * t[:, None])[..., None], weights[..., None]], -1)
    acc = sigma.new_zeros(n_rays, M, 5).index_add(0, ray, per_ray).permute(1, 0, 2)  # (M, R, 5)
    return acc[..., :3], acc[..., 3], acc[..., 4], weights


def render_rays(
    field: Field,
    origins: torch.Tensor,
    dirs: torch.Tensor,
    half_size: float,
    n_samples: int,
    jitter: bool = False,
    generator: torch.Generator | None = None,
    with_weights: bool = True,
) -> RayOutputs:
    """Render rays (R, 3) through a field restricted to the cube ``[-h, h]^3``.

    Rays that miss the cube get zero weights (black, zero opacity, zero depth). When the field
    has an occupancy grid (``field.occupied(points) -> bool``, inside the cube only), only the
    samples in occupied cells are evaluated (by ``field.query``, samples first) and composited:
    empty-space skipping. ``with_weights=False`` leaves out the dense weights of every sample,
    (M, R, N), when only the images are needed (training and rendering do).
    """
    t_near, t_far, _ = ray_box_intersect(origins, dirs, half_size)
    t, delta = sample_bins(t_near, t_far, n_samples, jitter, generator)
    R, N = t.shape
    pts = (origins[:, None, :] + dirs[:, None, :] * t[..., None]).reshape(-1, 3)
    occupied = getattr(field, "occupied", None)
    if occupied is None:
        keep = torch.arange(R * N, device=pts.device)
        sigma, rgb = field(pts)
        sigma, rgb = sigma.T, rgb.transpose(0, 1)
    else:
        keep = occupied(pts).nonzero()[:, 0]  # row-major: sorted by ray, then by t
        sigma, rgb = field.query(pts[keep])
    rgb_out, depth, opacity, w = composite_packed(sigma, rgb, t.reshape(-1)[keep], delta.reshape(-1)[keep],
                                                  keep // N, R)
    weights = w.new_zeros(R * N, w.shape[1]).index_copy(0, keep, w).T.reshape(-1, R, N) if with_weights \
        else w.new_zeros(0)
    return RayOutputs(rgb=rgb_out, depth=depth, opacity=opacity, weights=weights, t=t)
