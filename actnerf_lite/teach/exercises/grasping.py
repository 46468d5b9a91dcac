"""Notebook 05's checks (grasp scoring, paper IV-C and eq. 9): U_d and G_s of a grasp's finger
patches and the pruning rules, against ``perception.grasping``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    Step,
    answer_scalar,
    call,
    check_steps,
    close,
    first_wrong_step,
    passed,
    size_factors,
    wrong_step,
)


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


def _quality_steps() -> list[Step]:
    """Two-member patches (the 98 rays of two 7 x 7 finger patches) whose U_d is plain to see, then G_s."""
    R = 98
    two_mm = np.stack([np.full(R, 0.2), np.full(R, 0.202)])  # every ray: the members 2 mm apart, U_d = 1 mm
    hit = np.ones((2, R))
    miss, miss_op = two_mm.copy(), hit.copy()
    miss[1, :10], miss_op[:, :10] = 0.3, 0.0  # 10 rays that no member hits, 10 cm apart
    third = np.arange(R) % 3
    mixed = np.stack([np.full(R, 0.2), np.choose(third, [0.2, 0.21, 0.2]), np.choose(third, [0.206, 0.2, 0.203])])
    mixed_op = np.stack([np.choose(third, [1.0, 0.6, 0.5]), np.choose(third, [0.3, 0.6, 0.5]),
                         np.choose(third, [0.3, 0.0, 0.5])])
    u_mixed = _ref_grasp_quality(mixed, mixed_op, 0.3)[0]
    cases = [
        ("two members 2 mm apart on every ray, every ray hit (opacity 1)", "U_d = the square root of the mean, over "
         "the hit rays, of the members' depth variance: 1 mm here", (two_mm, hit, 0.3), 0),
        ("the same, but 10 rays that no member hits (opacity 0) have depths 10 cm apart", "that only hit rays count",
         (miss, miss_op, 0.3), 0),
        ("three members, every ray hit, with member opacities 1, 0.6 and 0.8 and depths 0, 2 and 6 mm beyond 20 cm",
         "that U_d uses the plain variance over the members, whatever their opacities (the opacity only decides "
         "which rays hit)", (np.stack([np.full(R, 0.2), np.full(R, 0.202), np.full(R, 0.206)]),
                             np.stack([np.full(R, 1.0), np.full(R, 0.6), np.full(R, 0.8)]), 0.3), 0),
        ("three members; a third of the rays each with member opacities [1, 0.3, 0.3] (mean 0.53), [0.6, 0.6, 0] "
         "(mean 0.4) and [0.5, 0.5, 0.5] (mean 0.5)", f"the hit test: the members' MEAN opacity above 0.5 (only the "
         f"first third hits, U_d = {u_mixed * 1000:.3g} mm)", (mixed, mixed_op, 0.3), 0),
        ("U_d = 1 mm and theta = 0.3 rad", "G_s = (1 - theta) / U_d with theta in radians and U_d in metres (700)",
         (two_mm, hit, 0.3), 1),
    ]
    factors = {"a factor of 1000: millimetres where metres belong": 1000.0,
               "a factor of 1/1000: metres where millimetres belong": 1e-3}
    show = (lambda u: f"{float(u) * 1000:.4g} mm", lambda g: f"{float(g):.4g} /m")
    return [Step(case, tests, args, _ref_grasp_quality(*args)[k], ("your U_d", "your G_s")[k],
                 pick=lambda out, k=k: out[k], factors={**factors, **size_factors(M=len(args[0]))}, describe=show[k])
            for case, tests, args, k in cases]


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
            cause = first_wrong_step(answer, _quality_steps())
            raise CheckFailed(f"{name}: expected U_d = {u_ref * 1000:.4f} mm, got {u * 1000:.4f} mm"
                              + (f". {cause}" if cause else ""))
        if not close(g, g_ref, rtol=1e-6):
            if u_ref < _U_D_FLOOR_M:
                raise CheckFailed(f"{name}: here every member agrees (U_d = {u_ref:.2g} m): floor U_d at "
                                  f"{_U_D_FLOOR_M * 1000:.1f} mm in G_s so that the score stays finite")
            if close(g, u_ref / (1 - theta), rtol=1e-6):
                raise CheckFailed(f"{name}: G_s is upside down: (1 - theta) / U_d")
            if close(g, (1 - np.radians(theta)) / u_ref, rtol=1e-6) or close(g, (1 - np.degrees(theta)) / u_ref,
                                                                             rtol=1e-6):
                raise CheckFailed(f"{name}: theta is already in radians")
            cause = first_wrong_step(answer, _quality_steps())
            raise CheckFailed(f"{name}: expected G_s = (1 - theta) / U_d = {g_ref:.2f}, got {g:.2f}"
                              + (f". {cause}" if cause else ""))
    n = check_steps(name, answer, _quality_steps())
    passed(name, f"U_d matches grasping.measure_patches and G_s grasping.grasp_score on 4 seeded patches and on {n} "
           "simpler ones")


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


def _prune_steps() -> list[Step]:
    """A grasp that passes every rule, then one that fails each rule alone, well past its limit,
    then one just inside each limit."""
    from actnerf_lite.perception.grasping import HEIGHT_TOL_FRAC, MAX_THETA_RAD, MAX_WIDTH_M, MIN_OPACITY, MIN_WIDTH_M

    good = dict(theta=0.2, opacity=0.9, width=0.04, height_offset=0.0, height=0.2)
    changes = [("every rule passes", "that a good grasp is 'kept'", {}),
               ("only the height fails (3 cm off an object 20 cm tall)", f"the height rule alone (|offset| at most "
                f"{HEIGHT_TOL_FRAC} x the object's height, either side)", dict(height_offset=-0.03)),
               ("only the opacity fails (O = 0.2)", f"the opacity rule alone (O at least {MIN_OPACITY})",
                dict(opacity=0.2)),
               ("only the angle fails (theta = 1.2 rad)", f"the angle rule alone (theta at most {MAX_THETA_RAD} rad; "
                "theta is in radians)", dict(theta=1.2)),
               ("only the width fails (9 cm)", f"the width rule alone (below {MAX_WIDTH_M * 100:.1f} cm: the jaws "
                "open 8 cm, less a 5 mm margin)", dict(width=0.09)),
               ("only the width fails (5 mm)", f"the width rule alone (above {MIN_WIDTH_M * 100:.0f} cm: closer "
                "contacts mean no object between the jaws)", dict(width=0.005)),
               ("every value just inside its limit (offset 1.8 cm of 2 cm, O 0.42, theta 0.68 rad, width 7.4 cm)",
                "the direction of each comparison (every limit allows these)",
                dict(height_offset=0.018, opacity=MIN_OPACITY + 0.02, theta=MAX_THETA_RAD - 0.02,
                     width=MAX_WIDTH_M - 0.001))]
    steps = []
    for case, tests, change in changes:
        c = {**good, **change}
        args = (c["theta"], c["opacity"], c["width"], c["height_offset"], c["height"])
        steps.append(Step(case, tests, args, _ref_prune_reason(*args), "your rule", pick=str))
    return steps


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
            steps = _prune_steps()
            found = wrong_step(answer, steps)
            if found and found[0] in steps[:6]:  # a rule wrong on its own: its cause comes before any order
                raise CheckFailed(f"{name}: for {what}: expected '{expected}', got '{got}'. {found[1]}")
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
                              f"theta <= {MAX_THETA_RAD} rad)" + (f". {found[1]}" if found else ""))
    n = check_steps(name, answer, _prune_steps())
    passed(name, f"the same rule as grasping.prune on 120 seeded candidates and on {n} simpler ones")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("grasp_quality", "05", "U_d and G_s of eq. (9)",
             "read eq. (9) and the exercise: which rays count as hits, and is U_d a variance or a spread?",
             check_grasp_quality, _ref_grasp_quality),
    Exercise("prune_reason", "05", "the pruning rules",
             "see the table of rules at the top of this notebook: in which order are they tried, and which side of "
             "each limit keeps a grasp?",
             check_prune_reason, _ref_prune_reason),
)
