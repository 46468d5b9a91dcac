"""Notebook 02's checks (ensemble uncertainty, paper eq. 3): the per-ray RGB variance over the
members and the fit command's far / near variance ratio.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    Step,
    answer_array,
    answer_scalar,
    as_np,
    call,
    check_steps,
    close,
    first_wrong_step,
    mismatch,
    passed,
    relation,
    size_factors,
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


def _variance_steps() -> list[Step]:
    """Simpler renders, each adding one part of eq. (3)."""
    import torch

    def members(*colours: list[float], pixels: int = 1):
        c = torch.tensor(colours, dtype=torch.float64)[:, None, :]  # (M, 1, 3)
        return c.repeat(1, pixels, 1)

    cases = [
        ("three members, one pixel, red 0.5, 0.6 and 0.9, green and blue equal", "the squared distance to the "
         "members' mean, averaged over the members (eq. 3)", members([0.5, 0.5, 0.5], [0.6, 0.5, 0.5],
                                                                     [0.9, 0.5, 0.5])),
        ("three members, one pixel, apart in all three channels", "that the squared norm ||mu - C_k||^2 sums the "
         "three channels", members([0.5, 0.5, 0.5], [0.7, 0.3, 0.6], [0.4, 0.4, 0.9])),
        ("five members that agree", "that the differences are taken from the members' mean colour mu(r) (all "
         "members equal: variance 0)", members(*[[0.2, 0.4, 0.6]] * 5)),
        ("five members, four pixels, shape (M, R, 3)", "the members' axis first and RGB last, whatever lies between",
         members([0.1, 0.2, 0.3], [0.3, 0.2, 0.1], [0.5, 0.5, 0.5], [0.9, 0.1, 0.4], [0.2, 0.8, 0.6], pixels=4)),
    ]
    return [Step(case, tests, (rgb,), _ref_rgb_variance(rgb), "your variance",
                 factors=size_factors(M=rgb.shape[0], channels=3)) for case, tests, rgb in cases]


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
        ], diagnose=lambda: first_wrong_step(answer, _variance_steps()), factors=size_factors(M=M, channels=3))
    n = check_steps(name, answer, _variance_steps())
    passed(name, f"matches EnsembleRender.rgb_variance on 2 seeded 5-member renders and on {n} small ones")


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


def _far_near_cause(answer: Callable, val: np.ndarray, train: np.ndarray, angle: np.ndarray, variance: np.ndarray,
                    got: float, expected: float) -> str:
    """Which views the answer counts as near and far, read off its ratio when one view's
    variance is raised (a far view raises the ratio, a near one lowers it, any other leaves it),
    compared with the kit's; else how the ratio itself differs."""
    from actnerf_lite.geometry import angle_between_deg

    name = "far_near_ratio"
    all_angles = angle_between_deg(val[:, None, :3, 3], train[None, :, :3, 3])
    kit = _groups(angle)
    others = {"yours measures each view against its FURTHEST training view: near and far are about the NEAREST one "
              "(the minimum over the training views)": _groups(all_angles.max(1)),
              "your angles look like radians compared with limits in degrees": _groups(np.radians(angle)),
              "your angles look like the cosines of the angles (a dot product without np.arccos)":
                  _groups(np.cos(np.radians(angle)))}
    if not np.isfinite(got):
        empty = [why for why, g in others.items() if not (g == "near").any() or not (g == "far").any()]
        return (f"Your ratio is {got}: a mean over an empty group (0 / 0) or a division by 0, so by your test no view "
                "is near, or none is far" + (f". Perhaps {'; or '.join(empty)}" if empty else ""))
    ones = np.ones(len(val))
    base = answer_scalar(call(answer, name, ones.copy(), val.copy(), train.copy()), name, "the ratio")
    if not close(base, 1.0, rtol=1e-6):
        return (f"With the same variance on every view your ratio is {base:.4g}, not 1: the ratio divides the MEAN "
                "variance of the far views by the MEAN of the near ones, so equal variances give 1")
    yours = []
    for k in range(len(val)):
        bumped = ones.copy()
        bumped[k] = 2.0
        r = answer_scalar(call(answer, name, bumped, val.copy(), train.copy()), name, "the ratio")
        yours.append("far" if r > 1 + 1e-9 else "near" if r < 1 - 1e-9 else "neither")
    yours = np.array(yours)
    if (yours == "neither").all():
        return ("Your ratio does not change when any one view's variance is raised (from 1 to 2, all others 1): it "
                "is not a ratio of MEANS (a median? a maximum?); eq. (3)'s variances are averaged per group")
    wrong = np.flatnonzero(yours != kit)
    if not len(wrong):
        rel = relation(got, expected)
        return ("Your near and far views are the kit's (read off your ratio when one view's variance is raised), so "
                "the difference is in how you average them" + (f": yours is {rel}" if rel else ": take the plain "
                                                                "mean of each group"))
    described = "; ".join(
        f"view {k} ({angle[k]:.1f} deg from its nearest training view, {all_angles[k].max():.1f} deg from its "
        f"furthest) is '{yours[k]}' in yours, '{kit[k]}' in the kit's" for k in wrong[:3])
    cause = next((f" {why[0].upper()}{why[1:]}." for why, g in others.items() if (g == yours).all()), "")
    return (f"Read off your ratio when one view's variance is raised, your groups are {(yours == 'near').sum()} "
            f"near, {(yours == 'far').sum()} far, {(yours == 'neither').sum()} neither; the kit's "
            f"{(kit == 'near').sum()}, {(kit == 'far').sum()}, {(kit == 'neither').sum()}. {len(wrong)} views "
            f"differ: {described}.{cause}")


def _groups(angle: np.ndarray) -> np.ndarray:
    """"near", "far" or "neither" for each view, by its angle to the training views (degrees)."""
    from actnerf_lite.nerf.training import FAR_DEG, NEAR_DEG

    return np.where(angle >= FAR_DEG, "far", np.where(angle <= NEAR_DEG, "near", "neither"))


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
                "ratio is the mean variance of the far views over that of the near ones. "
                + _far_near_cause(answer, val, train, angle, variance, got, expected))
    passed(name, f"matches the fit command's variance_far_over_near (near <= {NEAR_DEG:.0f} deg, "
           f"far >= {FAR_DEG:.0f} deg) on 2 seeded view sets")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("rgb_variance", "02", "the per-ray RGB variance of eq. (3)",
             "read eq. (3): over which axis is it averaged, and over which summed?",
             check_rgb_variance, _ref_rgb_variance),
    Exercise("far_near_ratio", "02", "the far / near variance ratio",
             "re-read the exercise's definition of near and far: an angle to EVERY training view, or to SOME "
             "training view?",
             check_far_near_ratio, _ref_far_near_ratio),
)
