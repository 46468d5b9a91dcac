"""The diagnosis of mistakes no check anticipates: how a wrong result relates to the kit's
(``_common.relation``), the simpler inputs on which a check runs an answer to say which step first
differs (``_common.first_wrong_step``), and pass messages that are true of the numbers they print."""
from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from actnerf_lite.teach.exercises import EXERCISES, CheckFailed
from actnerf_lite.teach.exercises._common import Step, first_wrong_step, fmt, relation, size_factors
from actnerf_lite.teach.exercises.loop import _versus_kit


# ------------------------------------------------------------------------------------- relation
@pytest.mark.parametrize("got,expected,factors,says", [
    (-np.arange(1.0, 5.0), np.arange(1.0, 5.0), None, "a sign is flipped"),
    (5 * np.arange(1.0, 5.0), np.arange(1.0, 5.0), size_factors(M=5), "a factor of M = 5"),
    (np.arange(1.0, 5.0) / 5, np.arange(1.0, 5.0), size_factors(M=5), "a factor of 1/M = 1/5"),
    (np.arange(1.0, 5.0) * 1.25, np.arange(1.0, 5.0), size_factors(M=5), "divided by M - 1 where M belongs"),
    (np.degrees(np.arange(1.0, 5.0)), np.arange(1.0, 5.0), None, "degrees where radians belong"),
    (np.arange(9.0).reshape(3, 3).T, np.arange(9.0).reshape(3, 3), None, "transpose"),
    (np.array([0.0, 1, 2, 3, 4]), np.array([1.0, 2, 3, 4, 5]), None, "minus 1 everywhere"),
    (np.array([9.0, 1, 2, 3]), np.array([1.0, 2, 3, 7]), None, "your [i + 1] is the kit's [i]"),
    (np.array([2.0, 3, 7, 9]), np.array([1.0, 2, 3, 7]), None, "your [i] is the kit's [i + 1]"),
    (np.array([0.0, 0.0]), np.array([1.0, 2.0]), None, "0 where the kit's is not"),
    (np.float64(0.2), np.float64(5.0), None, "upside down"),
    (np.sqrt(np.array([4.0, 9.0])), np.array([4.0, 9.0]), None, "square root"),
])
def test_relation_names_the_pattern(got, expected, factors, says):
    assert says in relation(got, expected, factors)


def test_relation_stays_silent_without_a_pattern():
    assert relation(np.array([1.0, 5.0, 2.0]), np.array([1.0, 2.0, 3.0])) is None
    assert relation(np.float64(3.7), np.float64(2.0)) is None  # any two numbers differ by some factor
    assert relation(np.ones(3), np.ones(3)) is None  # equal
    assert relation(np.ones(3), np.ones(4)) is None  # shapes differ


def test_fmt_is_short_and_exact_enough():
    assert fmt(np.float64(0.0288889)) == "0.0288889"
    assert fmt(np.array([[1.0, -1e-30], [0.5, 2.0]])) == "[[1, 0], [0.5, 2]]"
    assert fmt(np.zeros((4, 4))) == "an array of shape (4, 4)"


def test_first_wrong_step_names_the_first_step_that_differs():
    steps = [Step("a", "step a", (1.0,), 2.0), Step("b", "step b", (3.0,), 6.0, factors={"twice": 2.0}),
             Step("c", "step c", (0.0,), 0.0)]
    assert first_wrong_step(lambda x: 2 * x, steps) is None
    cause = first_wrong_step(lambda x: 2.0 if x == 1.0 else 4 * x, steps)
    assert cause.startswith("The first simpler input on which yours differs: b.") and "step b" in cause
    assert "2 times the kit's, twice" in cause
    cause = first_wrong_step(lambda x: 1 / x, steps[2:])
    assert "(c) your function raises ZeroDivisionError" in cause and "step c" in cause


# ------------------------------------------------- unanticipated mistakes get a cause
def _weights(tau_axis: int = -1, delta_first: bool = False, scale: float = 1.0):
    def weights(sigma, delta):
        tau = sigma * (delta[..., :1] if delta_first else delta)
        return scale * torch.exp(-(torch.cumsum(tau, tau_axis) - tau)) * (1 - torch.exp(-tau))
    return weights


def variance_from_first_member(rgb):
    return ((rgb - rgb[0]) ** 2).sum(-1).mean(0)


def variance_from_median(rgb):
    return ((rgb - rgb.median(0).values) ** 2).sum(-1).mean(0)


def _angles(val, train):
    a = val[:, :3, 3] / np.linalg.norm(val[:, :3, 3], axis=1, keepdims=True)
    b = train[:, :3, 3] / np.linalg.norm(train[:, :3, 3], axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(a @ b.T, -1, 1)))


def ratio_of_medians(variance, val, train):
    a = _angles(val, train).min(1)
    return np.median(variance[a >= 40]) / np.median(variance[a <= 15])


def ratio_mean_direction(variance, val, train):
    m = train[:, :3, 3].mean(0)
    a = val[:, :3, 3] / np.linalg.norm(val[:, :3, 3], axis=1, keepdims=True)
    a = np.degrees(np.arccos(np.clip(a @ (m / np.linalg.norm(m)), -1, 1)))
    return variance[a >= 40].mean() / variance[a <= 15].mean()


def iou_union_twice(a, b):
    s = a.sum() + b.sum()
    return 1.0 if s == 0 else np.logical_and(a, b).sum() / s


def _ransac(points, tol, most=True):
    rng, best = np.random.default_rng(0), None
    for _ in range(200):
        p = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n /= np.linalg.norm(n)
        inliers = np.abs((points - p[0]) @ n) < tol
        if best is None or (inliers.sum() > best.sum() if most else 10 < inliers.sum() < best.sum()):
            best = inliers
    q = points[best]
    n = np.linalg.svd(q - q.mean(0))[2][-1]
    n = n if n[2] > 0 else -n
    return n, -n @ q.mean(0)


def plane_tolerance_5cm(points):
    return _ransac(points, 0.05)


def plane_fewest_inliers(points):
    return _ransac(points, 0.004, most=False)


def _q(T):
    return Rotation.from_matrix(T[:3, :3]).as_quat()


def cost_mixed_conventions(A, B):
    q2 = _q(B)
    return 0.0625 * (1 - (_q(A) @ np.r_[q2[3], q2[:3]]) ** 2) + 0.4375 * np.linalg.norm(A[:3, 3] - B[:3, 3])


def cost_l1_distance(A, B):
    return 0.0625 * (1 - (_q(A) @ _q(B)) ** 2) + 0.4375 * np.abs(A[:3, 3] - B[:3, 3]).sum()


def diverse_unnormalised(d, losses, k, sep):
    kept = []
    for i in np.argsort(losses):
        if all(np.degrees(np.arccos(np.clip(d[i] @ d[j], -1, 1))) >= sep for j in kept):
            kept.append(i)
        if len(kept) == k:
            break
    return np.array(kept)


def lambda_inverted(U, G):
    i = np.argmax(U)
    c = G < G[i]
    return ((G[i] - G[c]) / (U[i] - U[c])).min() if c.any() else np.inf


def _quality(hit_rule):
    def grasp_quality(depth, opacity, theta):
        hit = hit_rule(opacity)
        if not hit.any():
            return np.inf, 0.0
        u = np.sqrt(depth.var(0)[hit].mean())
        return u, (1 - theta) / max(u, 1e-4)
    return grasp_quality


def quality_opacity_weighted(depth, opacity, theta):
    hit = opacity.mean(0) > 0.5
    if not hit.any():
        return np.inf, 0.0
    w = opacity[:, hit]
    mean = (w * depth[:, hit]).sum(0) / w.sum(0)
    u = np.sqrt(((depth[:, hit] - mean) ** 2).mean(0).mean())
    return u, (1 - theta) / max(u, 1e-4)


def quality_millimetres(depth, opacity, theta):
    u, _ = EXERCISES["grasp_quality"].reference(depth, opacity, theta)
    return u, (1 - theta) / max(u * 1000, 1e-4)


def _prune(angle_limit=0.7, signed_height=False):
    def prune_reason(theta, opacity, width, height_offset, height):
        off = height_offset if signed_height else abs(height_offset)
        if off > 0.1 * height:
            return "height"
        if opacity < 0.4:
            return "opacity"
        if theta > angle_limit:
            return "angle"
        return "width" if not 0.01 < width < 0.075 else "kept"
    return prune_reason


def _pose(rotate, scale_t=0.01, about_origin=False, sign=1.0):
    def pose_from_x(x, Tn):
        R = Rotation.from_rotvec(sign * rotate(x) * np.radians(5)).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R @ Tn[:3, :3]
        T[:3, 3] = (R @ Tn[:3, 3] if about_origin else Tn[:3, 3]) + x[:3] * scale_t
        return T
    return pose_from_x


def loss_root_mean(renders, targets):
    return sum(np.sqrt(((r - t) ** 2).mean()) for r, t in zip(renders, targets))


def loss_drops_last(renders, targets):
    return sum(((r - t) ** 2).mean() for r, t in zip(renders[:-1], targets[:-1]))


def look_y_flipped(eye, target):
    f = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(f, x), -f, eye
    return T


def _jerk(profile):
    def min_jerk(q0, q1, s):
        s = np.clip(s, 0, 1)[:, None]
        return q0 + (q1 - q0) * profile(s)
    return min_jerk


def view_wrong_axis(seen, candidates, rng):
    return int(np.argmax(np.arccos(np.clip(candidates @ seen.T, -1, 1)).mean(0)))


def view_lowest(seen, candidates, rng):
    return int(np.argmin(candidates[:, 2]))


def budget_index_not_count(move_costs, flips, alpha_3, budget):
    spent = 0.0
    for n, (move, flip) in enumerate(zip(move_costs, flips)):
        gamma = move + alpha_3 * flip
        if spent + gamma > budget:
            return max(n - 1, 0), spent
        spent += gamma
    return len(move_costs), spent


def total_median_over_objects(values, objects):
    per = [np.median([v[o] for o in objects]) for v in values.values() if all(o in v for o in objects)]
    return np.mean(per), np.std(per, ddof=1), len(per)


def total_standard_error(values, objects):
    per = [np.mean([v[o] for o in objects]) for v in values.values() if all(o in v for o in objects)]
    return np.mean(per), np.std(per, ddof=1) / np.sqrt(len(per)), len(per)


def gain_counts_every_seed(with_flip, without_flip):
    seeds = sorted(set(with_flip) & set(without_flip))
    d = [with_flip[s] - without_flip[s] for s in seeds]
    return np.mean(d), np.std(d, ddof=1), len(set(with_flip) | set(without_flip))


#: Mistakes no check lists among its likely ones, and the cause its message must give.
UNANTICIPATED = [
    ("compositing_weights", _weights(tau_axis=0), "transmittance T_2"),
    ("compositing_weights", _weights(scale=0.5), "a factor of 1/2"),
    ("rgb_variance", variance_from_first_member, "the squared distance to the members' mean"),
    ("rgb_variance", variance_from_median, "the squared distance to the members' mean"),
    ("far_near_ratio", ratio_of_medians, "not a ratio of MEANS"),
    ("far_near_ratio", ratio_mean_direction, "your groups are 1 near, 43 far"),
    ("table_plane", plane_tolerance_5cm, "the inlier tolerance"),
    ("table_plane", plane_fewest_inliers, "the MOST points"),
    ("mask_iou", iou_union_twice, "counts the overlap twice"),
    ("move_cost", cost_mixed_conventions, "one quaternion convention"),
    ("move_cost", cost_l1_distance, "the Euclidean distance"),
    ("diverse_top_k", diverse_unnormalised, "angles are between DIRECTIONS"),
    ("switch_lambda", lambda_inverted, "a ratio upside down"),
    ("grasp_quality", _quality(lambda o: (o > 0.5).any(0)), "the hit test"),
    ("grasp_quality", _quality(lambda o: np.median(o, 0) > 0.5), "the hit test"),
    ("grasp_quality", quality_opacity_weighted, "the plain variance over the members"),
    ("grasp_quality", quality_millimetres, "metres where millimetres belong"),
    ("prune_reason", _prune(angle_limit=40.0), "the angle rule alone"),
    ("prune_reason", _prune(signed_height=True), "the height rule alone"),
    ("pose_from_x", _pose(lambda x: x[3:], sign=-1.0), "5 deg about [0, 0, -1]"),
    ("pose_from_x", _pose(lambda x: x[3:], about_origin=True), "the position stays t_nom"),
    ("pose_from_x", _pose(lambda x: x[3:], scale_t=0.001), "x[:3] in units of 1 cm"),
    ("pose_from_x", _pose(lambda x: x[:3]), "x[:3] in units of 1 cm"),
    ("multi_image_loss", loss_root_mean, "the square root of the kit's"),
    ("multi_image_loss", loss_drops_last, "something is left out"),
    ("look_at", look_y_flipped, "left-handed"),
    ("min_jerk", _jerk(lambda s: 0.5 - 0.5 * np.cos(np.pi * s)), "p''(0) = p''(1) = 0"),
    ("min_jerk", _jerk(lambda s: 10 * s ** 3 - 15 * s ** 4 + 5 * s ** 5), "starts at 0 and ends at 1"),
    ("min_jerk", _jerk(lambda s: 35 * s ** 4 - 84 * s ** 5 + 70 * s ** 6 - 20 * s ** 7), "it is not 10s^3"),
    ("choose_view", view_wrong_axis, "an index into seen_dirs"),
    ("choose_view", view_lowest, "% of your picks are the kit's rule's"),
    ("steps_within_budget", budget_index_not_count, "n_done is off by -1"),
    ("seed_total", total_median_over_objects, "first averaged (a mean) over the objects"),
    ("seed_total", total_standard_error, "the SAMPLE sd"),
    ("paired_gain", gain_counts_every_seed, "only the seeds both sides have are paired"),
]


@pytest.mark.parametrize("name,answer,cause", UNANTICIPATED,
                         ids=[f"{n}-{i}" for i, (n, _, _) in enumerate(UNANTICIPATED)])
def test_an_unanticipated_mistake_gets_a_cause(name, answer, cause):
    with pytest.raises(CheckFailed) as info:
        EXERCISES[name].check(answer)
    message = str(info.value)
    assert message.startswith(f"{name}: ")
    assert cause in message, message


@pytest.mark.parametrize("name,answer,cause", [
    ("compositing_weights", _weights(delta_first=True), "bins of different lengths"),
    ("diverse_top_k", lambda d, L, k, sep: np.r_[EXERCISES["diverse_top_k"].reference(d, L, k, sep),
                                                 np.argsort(L)][:k], "fewer than k are kept"),
    ("grasp_quality", _quality(lambda o: o.mean(0) >= 0.5), "MEAN opacity above 0.5"),
    ("paired_gain", lambda a, b: EXERCISES["paired_gain"].reference(
        {s: max(a[s], b[s]) for s in set(a) & set(b)}, {s: min(a[s], b[s]) for s in set(a) & set(b)}),
     "a seed may lose"),
])
def test_the_simpler_inputs_catch_what_the_seeded_ones_miss(name, answer, cause):
    """Each answer is right on the seeded inputs (all bins of a ray are one length, no ray's mean opacity is
    exactly 0.5, every seed gains, ...): the check fails it on the simpler input that shows the difference."""
    with pytest.raises(CheckFailed, match=r"right on the seeded inputs, but not on every simpler one") as info:
        EXERCISES[name].check(answer)
    assert cause in str(info.value)


def test_a_known_mistake_keeps_its_own_message():
    """The simpler inputs come after the likely mistakes: a listed one still gets its message alone."""
    def variance_sum(rgb):
        return ((rgb - rgb.mean(0)) ** 2).sum(-1).sum(0)

    with pytest.raises(CheckFailed) as info:
        EXERCISES["rgb_variance"].check(variance_sum)
    assert "times the kit's" in str(info.value) and "simpler input" not in str(info.value)


# ------------------------------------------------------------------ pass messages are true
_NUMBERS = re.compile(r"yours ([\d.]+) deg, random ([\d.]+) deg, the kit's furthest rule ([\d.]+) deg")


def _pass_message(answer, capsys) -> tuple[str, float, float, float]:
    EXERCISES["choose_view"].check(answer)
    out = capsys.readouterr().out
    yours, rand, kit = (float(x) for x in _NUMBERS.search(out).groups())
    return out, yours, rand, kit


def test_choose_view_passes_with_a_message_true_of_its_numbers(capsys):
    out, yours, rand, kit = _pass_message(EXERCISES["choose_view"].reference, capsys)
    assert yours == kit  # the kit's own rule: the same mean gap
    assert "matches the kit's furthest rule" in out and "beats it" not in out
    assert f"leaves {rand - yours:.1f} deg less than random" in out

    def max_min(seen, candidates, rng):  # the candidate whose nearest seen view is furthest away
        return int(np.argmax(np.arccos(np.clip(candidates @ seen.T, -1, 1)).min(1)))

    out, yours, rand, kit = _pass_message(max_min, capsys)
    assert yours < kit and f"{kit - yours:.1f} deg less than the kit's furthest rule: yours beats it" in out
    assert f"leaves {rand - yours:.1f} deg less than random" in out


@pytest.mark.parametrize("yours,kit,says", [(29.3, 29.3, "matches the kit's furthest rule"),
                                            (28.1, 29.3, "1.2 deg less than the kit's furthest rule: yours beats it"),
                                            (30.0, 29.3, "0.7 deg more than the kit's furthest rule")])
def test_versus_kit_compares_the_printed_numbers(yours, kit, says):
    assert _versus_kit(yours, kit) == says
