"""Notebook 05's checks (grasp scoring, paper IV-C and eq. 9): U_d and G_s of a grasp's finger
patches and the pruning rules, against ``perception.grasping``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import CheckFailed, Exercise, answer_scalar, call, close, passed


class _PatchModel:
    """A stand-in for an ensemble that 'renders' given member depths and opacities for the two
    finger patches of one grasp (what ``grasping.measure_patches`` reads)."""

    half_size, device = 0.1, "cpu"

    def __init__(self, depth: np.ndarray, opacity: np.ndarray) -> None:
        self.depth, self.opacity = depth, opacity

    def render_rays(self, origins, dirs, with_weights=False):
        import torch

        from actnerf_lite.nerf.rendering import RayOutputs

        M, R = self.depth.shape
        depth = torch.as_tensor(self.depth, dtype=torch.float64)
        opacity = torch.as_tensor(self.opacity, dtype=torch.float64)
        return RayOutputs(rgb=torch.zeros(M, R, 3, dtype=torch.float64), depth=depth, opacity=opacity,
                          weights=opacity[..., None], t=depth.mean(0)[:, None])


def _patch_inputs(seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    M, R = 5, 98  # two 7 x 7 finger patches
    depth = 0.2 + rng.normal(0.0, 0.004, (1, R)) + rng.normal(0.0, 0.003, (M, R)) * rng.random((1, R))
    opacity = np.clip(rng.normal(0.8, 0.25, (1, R)) + rng.normal(0.0, 0.1, (M, R)), 0.0, 1.0)
    opacity[:, :10] = rng.uniform(0.0, 0.3, (M, 10))  # rays beside the object
    if seed == 2:
        depth[:] = depth[0]  # every member agrees: U_d is 0 and the floor keeps G_s finite
    if seed == 3:
        opacity[:] = 0.1  # nothing is hit: no evidence of a surface
    return depth, opacity, float(rng.uniform(0.05, 0.5))


def _ref_grasp_quality(depth, opacity, theta):
    """U_d as ``grasping.measure_patches`` measures it, G_s from ``grasping.grasp_score``."""
    from actnerf_lite.perception.grasping import GraspCandidate, grasp_score, measure_patches

    cand = GraspCandidate(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), float("nan"),
                          np.zeros((2, 3)))
    measure_patches(_PatchModel(np.asarray(depth, float), np.asarray(opacity, float)), [cand])
    return cand.u_d, float(grasp_score(theta, cand.u_d))


def check_grasp_quality(answer: Callable) -> None:
    """``answer(depth (M, R), opacity (M, R), theta) -> (U_d, G_s)`` of eq. (9)."""
    from actnerf_lite.perception.grasping import _U_D_FLOOR_M

    name = "grasp_quality"
    for seed in (0, 1, 2, 3):
        depth, opacity, theta = _patch_inputs(seed)
        u_ref, g_ref = _ref_grasp_quality(depth, opacity, theta)
        out = call(answer, name, depth.copy(), opacity.copy(), theta)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise CheckFailed(f"{name}: return (U_d, G_s), got {type(out).__name__}")
        u = answer_scalar(out[0], name, "U_d")
        g = answer_scalar(out[1], name, "G_s")
        hit = opacity.mean(0) > 0.5
        var = depth.var(0)
        if np.isinf(u_ref):
            if not (np.isinf(u) and g == 0.0):
                raise CheckFailed(f"{name}: no ray of this patch hits the model (mean opacity <= 0.5 everywhere): "
                                  f"there is no evidence of a surface, so U_d = inf and G_s = 0 (got {u}, {g})")
            continue
        if not close(u, u_ref, rtol=1e-6, atol=1e-12):
            for wrong, msg in (
                    (np.sqrt(var.mean()), "you averaged the depth variance over ALL rays: rays that miss the model "
                     "in every member agree trivially; U_d uses only the rays whose mean opacity is above 0.5"),
                    (np.sqrt(var[(opacity > 0.5).all(0)].mean()), "the hit test uses the members' MEAN opacity "
                     "per ray (> 0.5), not every member's"),
                    (np.sqrt(depth.var(0, ddof=1)[hit].mean()), "you used the unbiased variance (divide by M - 1): "
                     "the kit divides by M"),
                    (np.sqrt(var[hit]).mean(), "U_d is the square root of the mean variance, not the mean of the "
                     "per-ray standard deviations"),
                    (var[hit].mean(), "U_d is a depth spread in metres: take the square root of the mean variance")):
                if close(u, wrong, rtol=1e-6, atol=1e-12):
                    raise CheckFailed(f"{name}: {msg}")
            raise CheckFailed(f"{name}: expected U_d = {u_ref * 1000:.4f} mm, got {u * 1000:.4f} mm")
        if not close(g, g_ref, rtol=1e-6):
            if u_ref < _U_D_FLOOR_M:
                raise CheckFailed(f"{name}: here every member agrees (U_d = {u_ref:.2g} m): floor U_d at "
                                  f"{_U_D_FLOOR_M * 1000:.1f} mm in G_s so that the score stays finite")
            if close(g, u_ref / (1 - theta), rtol=1e-6):
                raise CheckFailed(f"{name}: G_s is upside down: (1 - theta) / U_d")
            if close(g, (1 - np.radians(theta)) / u_ref, rtol=1e-6) or close(g, (1 - np.degrees(theta)) / u_ref,
                                                                             rtol=1e-6):
                raise CheckFailed(f"{name}: theta is already in radians")
            raise CheckFailed(f"{name}: expected G_s = (1 - theta) / U_d = {g_ref:.2f}, got {g:.2f}")
    passed(name, "U_d matches grasping.measure_patches and G_s grasping.grasp_score on 4 seeded patches")


PRUNE_RULES = ("height", "opacity", "angle", "width", "kept")


def _prune_cases(seed: int) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    height = float(rng.uniform(0.06, 0.22))
    cases = []
    for _ in range(60):
        cases.append(dict(height_offset=float(rng.choice([-1, 1]) * rng.choice([0.3, 0.8, 1.3]) * 0.1 * height),
                          opacity=float(rng.choice([0.2, 0.35, 0.45, 0.9])),
                          theta=float(rng.choice([0.1, 0.5, 0.65, 0.75, 1.2])),
                          width=float(rng.choice([0.005, 0.03, 0.06, 0.072, 0.078, 0.09])),
                          height=height))
    return cases


def _ref_prune_reason(theta, opacity, width, height_offset, height):
    """The first pruning rule ``grasping.prune`` applies, or "kept"."""
    from actnerf_lite.perception.grasping import GraspCandidate, prune

    cand = GraspCandidate(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), width,
                          np.zeros((2, 3)), theta=theta, opacity=opacity, height_offset=height_offset)
    _, pruned = prune([cand], height)
    return pruned[0][1].split(":")[0] if pruned else "kept"


def check_prune_reason(answer: Callable) -> None:
    """``answer(theta, opacity, width, height_offset, height) -> str``: "height", "opacity",
    "angle", "width" (the first rule that fails) or "kept"."""
    from actnerf_lite.perception.grasping import HEIGHT_TOL_FRAC, MAX_THETA_RAD, MAX_WIDTH_M, MIN_OPACITY, MIN_WIDTH_M

    name = "prune_reason"
    for seed in (0, 1):
        for c in _prune_cases(seed):
            expected = _ref_prune_reason(c["theta"], c["opacity"], c["width"], c["height_offset"], c["height"])
            got = call(answer, name, c["theta"], c["opacity"], c["width"], c["height_offset"], c["height"])
            if got == expected:
                continue
            what = (f"theta {c['theta']:.2f} rad, O {c['opacity']:.2f}, width {c['width'] * 100:.1f} cm, "
                    f"{c['height_offset'] * 100:+.1f} cm from the reference height of an object "
                    f"{c['height'] * 100:.1f} cm tall")
            if got not in PRUNE_RULES:
                raise CheckFailed(f"{name}: return one of {PRUNE_RULES}, got {got!r}")
            fails = {"height": abs(c["height_offset"]) > HEIGHT_TOL_FRAC * c["height"],
                     "opacity": c["opacity"] < MIN_OPACITY, "angle": c["theta"] > MAX_THETA_RAD,
                     "width": not MIN_WIDTH_M < c["width"] < MAX_WIDTH_M}
            if got != "kept" and fails.get(got) and expected != "kept":
                raise CheckFailed(f"{name}: for {what} both '{expected}' and '{got}' fail; report the FIRST failing "
                                  "rule in the order height, opacity, angle, width")
            if expected == "width" and c["width"] >= MAX_WIDTH_M:
                raise CheckFailed(f"{name}: for {what}: the jaws open 8 cm, but the flip planner refuses grasps "
                                  f"within 5 mm of that, so the width must be < {MAX_WIDTH_M * 100:.1f} cm")
            if expected == "width":
                raise CheckFailed(f"{name}: for {what}: contacts closer than {MIN_WIDTH_M * 100:.0f} cm mean the "
                                  "two patches did not find two faces (no object between the jaws): prune as 'width'")
            if expected == "height" or got == "height":
                raise CheckFailed(f"{name}: for {what}: expected '{expected}', got '{got}'; the height rule allows "
                                  f"{HEIGHT_TOL_FRAC} x the object's height either side of the reference height")
            raise CheckFailed(f"{name}: for {what}: expected '{expected}', got '{got}' (limits: O >= {MIN_OPACITY}, "
                              f"theta <= {MAX_THETA_RAD} rad)")
    passed(name, "the same rule as grasping.prune on 120 seeded candidates")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("grasp_quality", "05", "U_d and G_s of eq. (9)",
             "hit rays: mean opacity over members > 0.5; U_d = sqrt(mean of the members' depth variance there)",
             check_grasp_quality, _ref_grasp_quality),
    Exercise("prune_reason", "05", "the pruning rules",
             "test height, opacity, angle, width in that order; return the first that fails, else 'kept'",
             check_prune_reason, _ref_prune_reason),
)
