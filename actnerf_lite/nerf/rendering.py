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

from actnerf_lite.nerf import kernels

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
    return _bins(t_near, t_far, _bin_fractions(t_near.shape[0], n_samples, jitter, generator, t_near.device))


def _bin_fractions(n_rays: int, n_samples: int, jitter: bool, generator: torch.Generator | None,
                   device: torch.device) -> torch.Tensor:
    """Where each sample sits in its bin, (R, N): uniform draws while training, else the centre."""
    if jitter:
        return torch.rand((n_rays, n_samples), device=device, generator=generator)
    return torch.full((n_rays, n_samples), 0.5, device=device)


def _bins(t_near: torch.Tensor, t_far: torch.Tensor, frac: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions and widths of the samples at fractions ``frac`` (R, N) of every bin of each chord."""
    u = torch.linspace(0.0, 1.0, frac.shape[1] + 1, device=t_near.device)
    edges = t_near[:, None] + (t_far - t_near)[:, None] * u[None]
    delta = edges[:, 1:] - edges[:, :-1]
    return edges[:, :-1] + frac * delta, delta


def _kept_bins(t_near: torch.Tensor, t_far: torch.Tensor, frac: torch.Tensor, keep: torch.Tensor,
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What :func:`_bins` gives at the flat sample indices ``keep`` (K,) of the (R, N) grid, by the
    same elementwise operations (so the same numbers), but computed for those K only: the ray of
    each, its position and its bin width."""
    N = frac.shape[1]
    ray, i = keep // N, keep % N
    u = torch.linspace(0.0, 1.0, N + 1, device=t_near.device)
    # index_select, not t_near[ray]: its backward adds each ray's K samples in a fixed order, where
    # advanced indexing's (index_put_ with accumulate) adds them from several threads in any order
    near, span = torch.index_select(t_near, 0, ray), torch.index_select(t_far - t_near, 0, ray)
    lo = near + span * u[i]
    delta = (near + span * u[i + 1]) - lo
    return ray, lo + frac.reshape(-1)[keep] * delta, delta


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
    """Eq. (1)-(2) over only the samples that were evaluated (see :func:`composite_packed_tensors`),
    by the compiled loop of :mod:`actnerf_lite.nerf.kernels` on a CPU when it is available, else
    by tensor operations; the two agree to float32 rounding."""
    if kernels.available() and sigma.device.type == "cpu" and sigma.dtype == torch.float32:
        counts = torch.bincount(ray, minlength=n_rays)
        starts = torch.zeros(n_rays + 1, dtype=torch.int64)
        torch.cumsum(counts, 0, out=starts[1:])
        return _CompositeLoop.apply(sigma, rgb, t, delta, starts, ray)
    return composite_packed_tensors(sigma, rgb, t, delta, ray, n_rays)


class _CompositeLoop(torch.autograd.Function):
    """:func:`composite_packed` by the compiled loops (forward and backward)."""

    @staticmethod
    def forward(ctx, sigma, rgb, t, delta, starts, ray):
        sigma, rgb, t, delta = (x.detach().contiguous() for x in (sigma, rgb, t, delta))
        n_rays, M = starts.shape[0] - 1, sigma.shape[1]
        out_rgb = sigma.new_empty(M, n_rays, 3)
        depth = sigma.new_empty(M, n_rays)
        opacity = sigma.new_empty(M, n_rays)
        weights = sigma.new_empty(sigma.shape)
        alpha = -torch.expm1(-sigma * delta[:, None])  # vectorised here, not one sample at a time in the loop
        kernels.composite_forward(alpha.numpy(), rgb.numpy(), t.numpy(), starts.numpy(),
                                  out_rgb.numpy(), depth.numpy(), opacity.numpy(), weights.numpy())
        ctx.save_for_backward(alpha, sigma, rgb, t, delta, starts, ray, out_rgb, depth, opacity, weights)
        ctx.set_materialize_grads(False)  # an output nothing depends on gets None, not zeros
        return out_rgb, depth, opacity, weights

    @staticmethod
    def backward(ctx, g_rgb, g_depth, g_opacity, g_weights):
        alpha, sigma, rgb, t, delta, starts, ray, out_rgb, depth, opacity, weights = ctx.saved_tensors
        g_rgb = torch.zeros_like(out_rgb) if g_rgb is None else g_rgb.contiguous()
        g_depth = torch.zeros_like(depth) if g_depth is None else g_depth.contiguous()
        g_opacity = torch.zeros_like(opacity) if g_opacity is None else g_opacity.contiguous()
        has_gw = g_weights is not None
        g_weights = g_weights.contiguous() if has_gw else sigma.new_zeros(1, 1)
        g_sigma = torch.empty_like(sigma)
        g_col = torch.empty_like(rgb)
        g_delta = torch.zeros_like(delta)
        kernels.composite_backward(alpha.numpy(), sigma.numpy(), rgb.numpy(), t.numpy(), delta.numpy(), starts.numpy(),
                                   out_rgb.numpy(), depth.numpy(), opacity.numpy(), g_rgb.numpy(), g_depth.numpy(),
                                   g_opacity.numpy(), g_weights.numpy(), has_gw, g_sigma.numpy(), g_col.numpy(),
                                   g_delta.numpy())
        # t moves the depth only: d D / d t_i = w_i
        g_t = (weights * g_depth.T[ray]).sum(1) if ctx.needs_input_grad[2] else None
        return g_sigma, g_col, g_t, g_delta, None, None


def composite_packed_tensors(sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, delta: torch.Tensor,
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
    occupied = getattr(field, "occupied", None)
    if occupied is None:
        t, delta = sample_bins(t_near, t_far, n_samples, jitter, generator)
        R, N = t.shape
        keep = torch.arange(R * N, device=t.device)  # every sample
        pts = (origins[:, None, :] + dirs[:, None, :] * t[..., None]).reshape(-1, 3)
        sigma, rgb = field(pts)
        sigma, rgb = sigma.T, rgb.transpose(0, 1)
        t_k, delta_k = t.reshape(-1), delta.reshape(-1)
    else:
        # Which samples to evaluate is found on the dense (R, N) grid without autograd; when the
        # rays move under autograd (pose refinement), the kept samples' positions are computed
        # again, differentiably and by the same operations (so the same numbers), for those K only
        frac = _bin_fractions(origins.shape[0], n_samples, jitter, generator, origins.device)
        with torch.no_grad():
            t, delta = _bins(t_near.detach(), t_far.detach(), frac)
            R, N = t.shape
            dense = (origins.detach()[:, None, :] + dirs.detach()[:, None, :] * t[..., None]).reshape(-1, 3)
            keep = occupied(dense).nonzero()[:, 0]  # row-major: sorted by ray, then by t
        if torch.is_grad_enabled() and (origins.requires_grad or dirs.requires_grad):
            ray, t_k, delta_k = _kept_bins(t_near, t_far, frac, keep)
            pts = torch.index_select(origins, 0, ray) + torch.index_select(dirs, 0, ray) * t_k[:, None]
        else:
            t_k, delta_k, pts = t.reshape(-1)[keep], delta.reshape(-1)[keep], dense[keep]
        sigma, rgb = field.query(pts)
    rgb_out, depth, opacity, w = composite_packed(sigma, rgb, t_k, delta_k, keep // N, R)
    weights = w.new_zeros(R * N, w.shape[1]).index_copy(0, keep, w).T.reshape(-1, R, N) if with_weights \
        else w.new_zeros(0)
    return RayOutputs(rgb=rgb_out, depth=depth, opacity=opacity, weights=weights, t=t)
