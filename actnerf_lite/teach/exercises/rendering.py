"""Notebook 01's checks (volume rendering, paper eq. 1-2): the compositing weights and a
ray's colour, depth and opacity, against ``nerf.rendering.composite``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import CheckFailed, Exercise, answer_array, as_np, call, mismatch, passed


def _ray_inputs(seed: int):
    """Seeded rays (R=6, N=24 samples): jittered positions, one empty ray, one opaque ray."""
    import torch

    from actnerf_lite.nerf.rendering import sample_bins

    g = torch.Generator().manual_seed(seed)
    R, N = 6, 24
    t_near = 0.2 + 0.1 * torch.rand(R, generator=g, dtype=torch.float64)
    t_far = t_near + 0.1 + 0.2 * torch.rand(R, generator=g, dtype=torch.float64)
    t, delta = sample_bins(t_near, t_far, N, jitter=True, generator=g)
    sigma = 80.0 * torch.rand(R, N, generator=g, dtype=torch.float64) ** 3
    sigma[0] = 0.0  # an empty ray
    sigma[1] *= 20.0  # an opaque one
    colour = torch.rand(R, N, 3, generator=g, dtype=torch.float64)
    return sigma, colour, t, delta


def _ref_compositing_weights(sigma, delta):
    """The kit's weights alpha_i of eq. (2) (``rendering.composite``)."""
    import torch

    from actnerf_lite.nerf.rendering import composite

    sigma, delta = torch.as_tensor(sigma), torch.as_tensor(delta)
    colour = torch.zeros(*sigma.shape, 3, dtype=sigma.dtype)
    return composite(sigma[None], colour[None], torch.zeros_like(delta), delta).weights[0]


def check_compositing_weights(answer: Callable) -> None:
    """``answer(sigma (R, N), delta (R, N)) -> weights (R, N)``: the alpha_i of eq. (2)."""
    name = "compositing_weights"
    for seed in (0, 1, 2):
        sigma, _, _, delta = _ray_inputs(seed)
        expected = as_np(_ref_compositing_weights(sigma, delta))
        got = answer_array(call(answer, name, sigma.clone(), delta.clone()), name, "the weights", tuple(sigma.shape))
        s, d = as_np(sigma), as_np(delta)
        tau = s * d
        trans = np.exp(-(np.cumsum(tau, -1) - tau))
        mismatch(name, "a weight", got, expected, [
            (1 - np.exp(-tau), "the transmittance is missing: each weight is "
             "T_i (1 - exp(-sigma_i delta_i)) with T_i = exp(-sum_{j<i} sigma_j delta_j), the light "
             "that survives the samples in front of sample i"),
            (np.exp(-np.cumsum(tau, -1)) * (1 - np.exp(-tau)), "your transmittance includes "
             "sample i itself: T_i sums sigma_j delta_j over j < i only (an exclusive cumulative sum: "
             "cumsum minus the sample's own term), so the first sample has T_1 = 1"),
            (trans * tau, "the opacity of a bin is 1 - exp(-sigma_i delta_i), not "
             "sigma_i delta_i (they agree only for thin, faint bins; yours can exceed 1)"),
            (np.exp(-(np.cumsum(s, -1) - s)) * (1 - np.exp(-s)), "delta is missing: the "
             "optical thickness of a bin is sigma_i * delta_i (density times the bin's length)"),
            (trans, "you returned the transmittance T_i alone: multiply it by the bin's "
             "opacity 1 - exp(-sigma_i delta_i)"),
        ])
        if got.sum(-1).max() > 1 + 1e-6:
            raise CheckFailed(f"{name}: a ray's weights sum to {got.sum(-1).max():.3f} > 1")
    passed(name, "matches rendering.composite on 3 seeded sets of 6 rays, empty and opaque rays included")


def _ref_composite_ray(sigma, colour, t, delta):
    """The kit's (C, D, O) of eq. (1)-(2) (``rendering.composite``)."""
    import torch

    from actnerf_lite.nerf.rendering import composite

    out = composite(torch.as_tensor(sigma)[None], torch.as_tensor(colour)[None], torch.as_tensor(t),
                    torch.as_tensor(delta))
    return out.rgb[0], out.depth[0], out.opacity[0]


def check_composite_ray(answer: Callable) -> None:
    """``answer(sigma (R, N), colour (R, N, 3), t (R, N), delta (R, N)) -> (C (R, 3), D (R,), O (R,))``."""
    name = "composite_ray"
    for seed in (3, 4):
        sigma, colour, t, delta = _ray_inputs(seed)
        C, D, Op = (as_np(x) for x in _ref_composite_ray(sigma, colour, t, delta))
        out = call(answer, name, sigma.clone(), colour.clone(), t.clone(), delta.clone())
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise CheckFailed(f"{name}: return a tuple (colour C, depth D, opacity O), got {type(out).__name__}")
        R = sigma.shape[0]
        if as_np(out[0]).shape == (R,) and as_np(out[1]).shape == (R, 3):
            raise CheckFailed(f"{name}: return (colour, depth, opacity) in that order: your first item "
                              "has one number per ray and your second three")
        got_C = answer_array(out[0], name, "the colour C", (R, 3))
        got_O = answer_array(out[2], name, "the opacity O", (R,))
        try:
            got_D = as_np(out[1])
        except (TypeError, ValueError):
            got_D = np.zeros(0)
        if got_D.shape == (R,) and np.isnan(got_D[0]) and np.isfinite(got_D[1:]).all():
            raise CheckFailed(f"{name}: your depth is NaN on the empty ray (ray 0): you divided by the "
                              "opacity. Eq. (1) is D = sum_i alpha_i t_i, which is 0 where nothing is hit")
        got_D = answer_array(out[1], name, "the depth D", (R,))
        mismatch(name, "the opacity O", got_O, Op, [
            (1 - got_O, "your O is the transmittance that is left (1 - O): O = sum_i alpha_i"),
        ])
        with np.errstate(divide="ignore", invalid="ignore"):
            mismatch(name, "the depth D", got_D, D, [
                (np.where(Op > 0, D / Op, 0.0), "your depth is normalised by the opacity (D / O): "
                 "eq. (1) is D = sum_i alpha_i t_i, the kit does not divide (a faint ray has a small D)"),
                (as_np(t).mean(-1), "your depth is the mean sample position: weight each t_i by alpha_i"),
            ])
            mismatch(name, "the colour C", got_C, C, [
                (np.where(Op[:, None] > 0, C / Op[:, None], 0.0), "your colour is normalised by the "
                 "opacity (C / O): the kit adds no background, so C = sum_i alpha_i c_i and a "
                 "half-transparent ray is darker"),
                (as_np(colour).mean(1), "your colour is the plain mean of the samples' colours: "
                 "weight each c_i by its alpha_i"),
            ])
    passed(name, "C, D and O match rendering.composite on 2 seeded sets of 6 rays")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("compositing_weights", "01", "the compositing weights of eq. (2)",
             "T_i = exp(-sum_{j<i} sigma_j delta_j) (an exclusive cumsum), alpha_i = T_i (1 - exp(-sigma_i delta_i))",
             check_compositing_weights, _ref_compositing_weights),
    Exercise("composite_ray", "01", "colour, depth and opacity of a ray (eq. 1)",
             "C = sum_i alpha_i c_i, D = sum_i alpha_i t_i, O = sum_i alpha_i (nothing divided by O)",
             check_composite_ray, _ref_composite_ray),
)
