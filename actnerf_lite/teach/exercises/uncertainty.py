"""Notebook 02's checks (ensemble uncertainty, paper eq. 3): the per-ray RGB variance over the
members and the fit command's far / near variance ratio.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    answer_array,
    answer_scalar,
    as_np,
    call,
    close,
    mismatch,
    passed,
)


def _member_colours(seed: int):
    import torch

    g = torch.Generator().manual_seed(seed)
    return torch.rand(5, 3, 7, 3, generator=g, dtype=torch.float64)  # (M, B, R, 3)


def _ref_rgb_variance(rgb):
    """The kit's eq. (3) (``EnsembleRender.rgb_variance``)."""
    import torch

    from actnerf_lite.nerf.ensemble import EnsembleRender

    rgb = torch.as_tensor(rgb)
    return EnsembleRender(rgb, rgb[..., 0], rgb[..., 0]).rgb_variance


def check_rgb_variance(answer: Callable) -> None:
    """``answer(rgb (M, ..., 3)) -> variance (...)``: eq. (3) over the leading member axis."""
    name = "rgb_variance"
    for seed in (0, 1):
        rgb = _member_colours(seed)
        expected = as_np(_ref_rgb_variance(rgb))
        x = as_np(rgb)
        M = x.shape[0]
        out = call(answer, name, rgb.clone())
        if as_np(out).shape == x.shape[1:]:
            raise CheckFailed(f"{name}: your result keeps the colour axis {x.shape[1:]}: sum the squared "
                              "differences over the three channels, one number per ray")
        got = answer_array(out, name, "the variance", expected.shape)
        sq = ((x - x.mean(0)) ** 2).sum(-1)
        mismatch(name, "a ray's variance", got, expected, [
            (sq.sum(0), f"your variance is M = {M} times the kit's: eq. (3) averages over the "
             "members (1/M), it does not sum"),
            (sq.sum(0) / (M - 1), "you divided by M - 1 (the unbiased estimate): eq. (3) divides by M"),
            (sq.mean(0) / 3, "you averaged over the colour channels: eq. (3) sums them "
             "(the squared norm ||mu - C_k||^2)"),
            (np.sqrt(sq.mean(0)), "you returned a standard deviation: eq. (3) is the variance, no square root"),
            ((x ** 2).sum(-1).mean(0), "the differences must be taken from the members' mean "
             "colour mu(r), not from zero"),
        ])
    passed(name, "matches EnsembleRender.rgb_variance on 2 seeded 5-member renders")


def _far_near_inputs(seed: int):
    from actnerf_lite.geometry import fibonacci_sphere, hemisphere_fibonacci, look_at
    from actnerf_lite.nerf.training import nearest_view_angle_deg

    rng = np.random.default_rng(seed)
    val = look_at(fibonacci_sphere(48, 0.4))
    train = look_at(hemisphere_fibonacci(10, 0.4, 35.0, 85.0))
    angle = nearest_view_angle_deg(val, train)
    variance = 1e-4 * (1.0 + angle / 12.0) * rng.lognormal(0.0, 0.3, size=len(val))
    return variance, val, train, angle


def _ref_far_near_ratio(variance, val_poses, train_poses):
    """The ``fit`` command's far / near variance ratio."""
    from actnerf_lite.nerf.training import FAR_DEG, NEAR_DEG, nearest_view_angle_deg

    angle = nearest_view_angle_deg(val_poses, train_poses)
    v = np.asarray(variance, float)
    return float(v[angle >= FAR_DEG].mean() / v[angle <= NEAR_DEG].mean())


def check_far_near_ratio(answer: Callable) -> None:
    """``answer(variance (V,), val_poses (V, 4, 4), train_poses (T, 4, 4)) -> float``."""
    from actnerf_lite.nerf.training import FAR_DEG, NEAR_DEG

    name = "far_near_ratio"
    for seed in (0, 1):
        variance, val, train, angle = _far_near_inputs(seed)
        expected = _ref_far_near_ratio(variance, val, train)
        got = answer_scalar(call(answer, name, variance.copy(), val.copy(), train.copy()), name, "the ratio")
        near, far = angle <= NEAR_DEG, angle >= FAR_DEG
        if close(got, 1.0 / expected):
            raise CheckFailed(f"{name}: you returned near / far: the ratio is far / near (> 1 when the "
                              "model is less sure away from its training views)")
        if not close(got, expected, rtol=1e-6):
            raise CheckFailed(
                f"{name}: expected {expected:.4f}, got {got:.4f}. On this input {near.sum()} validation views "
                f"are within {NEAR_DEG:.0f} deg of their NEAREST training view and {far.sum()} are at least "
                f"{FAR_DEG:.0f} deg from every one (angles seen from the object's centre, in degrees); the "
                "ratio is the mean variance of the far views over that of the near ones")
    passed(name, f"matches the fit command's variance_far_over_near (near <= {NEAR_DEG:.0f} deg, "
           f"far >= {FAR_DEG:.0f} deg) on 2 seeded view sets")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("rgb_variance", "02", "the per-ray RGB variance of eq. (3)",
             "mean over members (axis 0) of the squared distance to the members' mean, summed over RGB",
             check_rgb_variance, _ref_rgb_variance),
    Exercise("far_near_ratio", "02", "the far / near variance ratio",
             "angle from each validation view to its nearest training view; near <= 15 deg, far >= 40 deg",
             check_far_near_ratio, _ref_far_near_ratio),
)
