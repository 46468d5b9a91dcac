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
    weights: torch.Tensor  # (M, R, N) the alpha_i of eq. (2)
    t: torch.Tensor  # (R, N) sample positions


def composite(sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, delta: torch.Tensor) -> RayOutputs:
    """Quadrature of eq. (1)-(2).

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


def render_rays(
    field: Field,
    origins: torch.Tensor,
    dirs: torch.Tensor,
    half_size: float,
    n_samples: int,
    jitter: bool = False,
    generator: torch.Generator | None = None,
) -> RayOutputs:
    """Render rays (R, 3) through a field restricted to the cube ``[-h, h]^3``.

    Rays that miss the cube get zero weights (black, zero opacity, zero depth).
    """
    t_near, t_far, _ = ray_box_intersect(origins, dirs, half_size)
    t, delta = sample_bins(t_near, t_far, n_samples, jitter, generator)
    pts = origins[:, None, :] + dirs[:, None, :] * t[..., None]
    R, N = t.shape
    occupied = getattr(field, "occupied", None)
    if occupied is None:
        sigma, rgb = field(pts.reshape(-1, 3))
        M = sigma.shape[0]
        return composite(sigma.reshape(M, R, N), rgb.reshape(M, R, N, 3), t, delta)
    # empty-space skipping: evaluate the field only where the occupancy grid says "maybe", and
    # composite only the rays that meet at least one such sample (the others stay empty)
    occ = occupied(pts.reshape(-1, 3)).view(R, N)
    live = occ.any(dim=1).nonzero()[:, 0]
    keep = occ[live].reshape(-1).nonzero()[:, 0]
    s_kept, c_kept = field(pts[live].reshape(-1, 3)[keep])
    M, Rl = s_kept.shape[0], len(live)
    sigma = s_kept.new_zeros(M, Rl * N).index_copy(1, keep, s_kept).view(M, Rl, N)
    rgb = c_kept.new_zeros(M, Rl * N, 3).index_copy(1, keep, c_kept).view(M, Rl, N, 3)
    part = composite(sigma, rgb, t[live], delta[live])
    if Rl == R:
        return part
    return RayOutputs(
        rgb=part.rgb.new_zeros(M, R, 3).index_copy(1, live, part.rgb),
        depth=part.depth.new_zeros(M, R).index_copy(1, live, part.depth),
        opacity=part.opacity.new_zeros(M, R).index_copy(1, live, part.opacity),
        weights=part.weights.new_zeros(M, R, N).index_copy(1, live, part.weights),
        t=t,
    )
