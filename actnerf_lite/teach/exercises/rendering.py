"""Notebook 01's checks (volume rendering, paper eq. 1-2): the compositing weights and a
ray's colour, depth and opacity, against ``nerf.rendering.composite``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    Step,
    answer_array,
    as_np,
    call,
    check_steps,
    first_wrong_step,
    mismatch,
    passed,
    size_factors,
)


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


def _rays(sigma: list[list[float]], delta: float | list[list[float]] = 0.05):
    """Rays of given densities (R, N) and bin lengths, float64 tensors."""
    import torch

    sigma = torch.tensor(sigma, dtype=torch.float64)
    delta = torch.full_like(sigma, delta) if isinstance(delta, float) else torch.tensor(delta, dtype=torch.float64)
    return sigma, delta


def _weight_steps() -> list[Step]:
    """Simpler rays, each adding one step of eq. (2) to the one before."""
    cases = [
        ("one ray of one bin (sigma delta = 1)", "a bin's opacity 1 - exp(-sigma_i delta_i) with nothing in "
         "front of it (T_1 = 1)", [[20.0]], 0.05),
        ("one ray of two bins, the first empty (sigma = 0)", "that an empty bin lets all the light through "
         "(T_2 = exp(-0) = 1) and weighs 0", [[0.0, 20.0]], 0.05),
        ("one ray of two dense bins", "the transmittance T_2 = exp(-sigma_1 delta_1): the light the first bin "
         "lets through", [[20.0, 20.0]], 0.05),
        ("one ray of three bins", "the transmittance of a longer ray, T_i = exp(-sum_{j<i} sigma_j delta_j)",
         [[10.0, 20.0, 30.0]], 0.05),
        ("one ray of three bins of different lengths delta_i", "that each bin uses its own delta_i",
         [[10.0, 20.0, 30.0]], [[0.02, 0.05, 0.03]]),
        ("two rays of three bins, one empty and one dense", "that the rays are independent: the sums run along "
         "the samples (the last axis), not across the rays", [[0.0, 0.0, 0.0], [20.0, 20.0, 20.0]], 0.05),
    ]
    steps = []
    for case, tests, sigma, delta in cases:
        args = _rays(sigma, delta)
        steps.append(Step(case, tests, args, _ref_compositing_weights(*args), "your weights",
                          factors=size_factors(N=args[0].shape[1])))
    return steps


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
        ], diagnose=lambda: first_wrong_step(answer, _weight_steps()), factors=size_factors(N=s.shape[1]),
            labels={0: "ray 0 (the empty ray)", 1: "ray 1 (the opaque ray)"})
        if got.sum(-1).max() > 1 + 1e-6:
            raise CheckFailed(f"{name}: a ray's weights sum to {got.sum(-1).max():.3f} > 1")
    n = check_steps(name, answer, _weight_steps())  # the seeded rays' bins are all of one length: not these
    passed(name, f"matches rendering.composite on 3 seeded sets of 6 rays, empty and opaque rays included, and on "
           f"{n} small rays, bins of different lengths included")


def _ref_composite_ray(sigma, colour, t, delta):
    """The kit's (C, D, O) of eq. (1)-(2) (``rendering.composite``)."""
    import torch

    from actnerf_lite.nerf.rendering import composite

    out = composite(torch.as_tensor(sigma)[None], torch.as_tensor(colour)[None], torch.as_tensor(t),
                    torch.as_tensor(delta))
    return out.rgb[0], out.depth[0], out.opacity[0]


def _ray_steps() -> list[Step]:
    """Simpler rays, and the output (O, then D, then C) each one tests."""
    import torch

    def ray(sigma: list[float]):
        sg, dl = _rays([sigma])
        t = 0.3 + 0.05 * torch.arange(len(sigma), dtype=torch.float64)[None]
        colour = torch.tensor([[[0.9, 0.1, 0.1], [0.1, 0.9, 0.1], [0.1, 0.1, 0.9]][:len(sigma)]], dtype=torch.float64)
        return sg, colour, t, dl

    outputs = ((2, "your opacity O", "O = sum_i alpha_i"), (1, "your depth D", "D = sum_i alpha_i t_i (eq. 1)"),
               (0, "your colour C", "C = sum_i alpha_i c_i (eq. 1)"))
    steps = []
    for case, sigma in (("a ray that stops in its first sample (sigma_1 delta_1 = 50; t_1 = 0.3 m, c_1 red)",
                         [1000.0, 0.0, 0.0]),
                        ("an empty ray (sigma = 0 everywhere)", [0.0, 0.0, 0.0]),
                        ("a half-transparent ray of three bins", [5.0, 10.0, 3.0])):
        args = ray(sigma)
        ref = _ref_composite_ray(*args)
        for k, quantity, tests in outputs:
            steps.append(Step(case, tests, args, ref[k], quantity, pick=lambda out, k=k: out[k],
                              factors=size_factors(N=3)))
    return steps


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
        diagnose = lambda: first_wrong_step(answer, _ray_steps())  # noqa: E731
        labels = {0: "ray 0 (the empty ray)", 1: "ray 1 (the opaque ray)"}
        mismatch(name, "the opacity O", got_O, Op, [
            (1 - Op, "your O is the transmittance that is left (1 - O): O = sum_i alpha_i"),
        ], diagnose=diagnose, labels=labels)
        with np.errstate(divide="ignore", invalid="ignore"):
            mismatch(name, "the depth D", got_D, D, [
                (np.where(Op > 0, D / Op, 0.0), "your depth is normalised by the opacity (D / O): "
                 "eq. (1) is D = sum_i alpha_i t_i, the kit does not divide (a faint ray has a small D)"),
                (as_np(t).mean(-1), "your depth is the mean sample position: weight each t_i by alpha_i"),
            ], diagnose=diagnose, labels=labels)
            mismatch(name, "the colour C", got_C, C, [
                (np.where(Op[:, None] > 0, C / Op[:, None], 0.0), "your colour is normalised by the "
                 "opacity (C / O): the kit adds no background, so C = sum_i alpha_i c_i and a "
                 "half-transparent ray is darker"),
                (as_np(colour).mean(1), "your colour is the plain mean of the samples' colours: "
                 "weight each c_i by its alpha_i"),
            ], diagnose=diagnose, labels=labels)
    n = len({s.case for s in _ray_steps()})
    check_steps(name, answer, _ray_steps())
    passed(name, f"C, D and O match rendering.composite on 2 seeded sets of 6 rays and on {n} single rays")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("compositing_weights", "01", "the compositing weights of eq. (2)",
             "read eq. (2) and 'One ray, built by hand' above: how much light reaches bin i, and how much of it "
             "does bin i stop?",
             check_compositing_weights, _ref_compositing_weights),
    Exercise("composite_ray", "01", "colour, depth and opacity of a ray (eq. 1)",
             "read eq. (1) and 'Checking the quadrature against the closed form' above; what should a ray that "
             "hits nothing return?",
             check_composite_ray, _ref_composite_ray),
)
