"""Notebook 08's checks (the full loop, paper IV and V-C): a view-selection rule that beats random
in a seeded coverage game, and the loop's cost budget.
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
)

#: The view game of :func:`check_choose_view`: seeds, initial views, picks, candidates per pick,
#: and how much (degrees of mean gap) a rule must beat random by.
VIEW_GAME_SEEDS, VIEW_GAME_INITIAL, VIEW_GAME_PICKS, VIEW_GAME_CANDIDATES = 16, 5, 5, 500
VIEW_GAME_MARGIN_DEG = 2.0


def _ref_choose_view(seen_dirs, candidate_dirs, rng):
    """The kit's furthest-view rule (``policies.FurthestPolicy``): the candidate with the largest
    mean angle to the views already seen."""
    from actnerf_lite.active.policies import furthest_order

    return int(furthest_order(candidate_dirs, seen_dirs)[0])


def _random_view(seen_dirs, candidate_dirs, rng) -> int:
    """``policies.RandomPolicy``'s rule: the first of the randomly sampled candidates."""
    return 0


def _view_game(rule: Callable, name: str, seed: int) -> tuple[float, list[tuple[np.ndarray, np.ndarray, int]]]:
    """One seeded game: the loop's initial upper-hemisphere views, then VIEW_GAME_PICKS picks, each
    among fresh shell samples drawn as the baselines draw them (the same for every rule). Returns the
    mean angle (deg) from the directions of a sphere to their nearest seen view, and each pick's
    (seen, candidates, index)."""
    from actnerf_lite.active.loop import initial_poses
    from actnerf_lite.configs import PlannerConfig
    from actnerf_lite.geometry import angle_between_deg, fibonacci_sphere, sample_shell

    def unit(v: np.ndarray) -> np.ndarray:
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    rng, rule_rng = np.random.default_rng(seed), np.random.default_rng(10_000 + seed)
    seen = unit(initial_poses(np.zeros(3), 1.0, VIEW_GAME_INITIAL, rng)[:VIEW_GAME_INITIAL, :3, 3])
    picks = []
    for _ in range(VIEW_GAME_PICKS):
        cand = unit(sample_shell(VIEW_GAME_CANDIDATES, *PlannerConfig.shell, rng))
        out = call(rule, name, seen.copy(), cand.copy(), rule_rng)
        if isinstance(out, (bool, np.bool_)) or not isinstance(out, (int, np.integer)) and \
                not (isinstance(out, np.ndarray) and out.shape == () and np.issubdtype(out.dtype, np.integer)):
            raise CheckFailed(f"{name}: return the index (an int) of the chosen row of candidate_dirs, "
                              f"got {type(out).__name__} {out!r}"[:300])
        i = int(out)
        if not 0 <= i < len(cand):
            raise CheckFailed(f"{name}: index {i} is outside candidate_dirs (0..{len(cand) - 1})")
        picks.append((seen, cand, i))
        seen = np.vstack([seen, cand[i]])
    val = fibonacci_sphere(400)
    return float(angle_between_deg(val[:, None], seen[None]).min(1).mean()), picks


def check_choose_view(answer: Callable) -> None:
    """``answer(seen_dirs (N, 3), candidate_dirs (M, 3), rng) -> int``: a view-selection rule that
    leaves smaller gaps than random in a seeded coverage game (mean angle from the sphere's
    directions to their nearest seen view)."""
    from actnerf_lite.geometry import angle_between_deg

    name = "choose_view"
    yours, picks = zip(*(_view_game(answer, name, s) for s in range(VIEW_GAME_SEEDS)))
    rand = [_view_game(_random_view, name, s)[0] for s in range(VIEW_GAME_SEEDS)]
    kit, kit_picks = zip(*(_view_game(_ref_choose_view, name, s) for s in range(VIEW_GAME_SEEDS)))
    gain = float(np.mean(rand) - np.mean(yours))
    # every comparison below is made on the numbers as printed (one decimal), so that it is true of them
    g_yours, g_rand, g_kit = (round(float(np.mean(x)), 1) for x in (yours, rand, kit))
    summary = (f"mean gap over {VIEW_GAME_SEEDS} seeded games: yours {g_yours:.1f} deg, random {g_rand:.1f} deg, "
               f"the kit's furthest rule {g_kit:.1f} deg")
    if gain >= VIEW_GAME_MARGIN_DEG:
        passed(name, f"yours leaves {g_rand - g_yours:.1f} deg less than random and {_versus_kit(g_yours, g_kit)}; "
               f"{summary}")
        return
    flat = [p for game in picks for p in game]
    for reduce, what in ((np.mean, "smallest mean angle to the seen views"),
                         (np.min, "smallest angle to its nearest seen view")):
        nearest = [int(np.argmin(reduce(angle_between_deg(c[:, None], s[None]), axis=1))) for s, c, _ in flat]
        if np.mean([i == j for (_, _, i), j in zip(flat, nearest)]) >= 0.8:
            raise CheckFailed(f"{name}: you picked the NEAREST view (the {what}): a view next to the ones you "
                              "have teaches little. Pick the candidate FURTHEST from the views already seen "
                              f"({summary})")
    picks_note = _picks_note(flat, [p for game in kit_picks for p in game])
    if gain <= 0:
        raise CheckFailed(f"{name}: your rule is no better than random (its gain: {gain:+.1f} deg; {summary}). "
                          "The candidates come in random order, so index 0 or a random index IS the random rule: "
                          f"look at the angles between the candidates and the views already seen. {picks_note}")
    raise CheckFailed(f"{name}: your rule beats random by only {gain:.1f} deg (it must by {VIEW_GAME_MARGIN_DEG:.0f} "
                      f"deg, a random rule's luck is about 1 deg here; {summary}). {picks_note}")


def _versus_kit(yours: float, kit: float) -> str:
    """How a mean gap compares with the kit's rule's (both rounded as printed; lower is better)."""
    if yours == kit:
        return "matches the kit's furthest rule"
    if yours < kit:
        return f"{kit - yours:.1f} deg less than the kit's furthest rule: yours beats it"
    return f"{yours - kit:.1f} deg more than the kit's furthest rule"


def _picks_note(yours: list[tuple[np.ndarray, np.ndarray, int]], kit: list[tuple[np.ndarray, np.ndarray, int]]) -> str:
    """The answer's picks beside the kit's: the same index, an index that could only be of the seen
    views, and how far each rule's picks are from their nearest seen view."""
    from actnerf_lite.geometry import angle_between_deg

    def gap(picks: list[tuple[np.ndarray, np.ndarray, int]]) -> float:
        return float(np.mean([angle_between_deg(c[i][None], s).min() for s, c, i in picks]))

    index = [i for _, _, i in yours]
    if len(set(index)) == 1:
        return (f"Your rule returns index {index[0]} every time: it does not look at the candidates (their order "
                "is random, so any fixed index is the random rule)")
    if all(i < len(s) for s, _, i in yours):
        return ("Every index you return is below the number of views seen so far (5 to 9): is it an index into "
                "seen_dirs, from a reduction over the wrong axis? Return a row of candidate_dirs")
    same = np.mean([i == j for (_, _, i), (_, _, j) in zip(yours, kit)])
    return (f"Your picks are on average {gap(yours):.1f} deg from their nearest seen view, the kit's rule's "
            f"{gap(kit):.1f} deg, the first candidate's {gap([(s, c, 0) for s, c, _ in yours]):.1f} deg; "
            f"{100 * same:.0f} % of your picks are the kit's rule's")


def _ref_steps_within_budget(move_costs, flips, alpha_3, budget):
    """The loop's budget rule (``planning.within_budget``) over a plan of actions."""
    from actnerf_lite.active.planning import within_budget

    spent = 0.0
    for n, (move, flip) in enumerate(zip(move_costs, flips)):
        gamma = float(move) + (float(alpha_3) if flip else 0.0)
        if not within_budget(spent, gamma, budget):
            return n, spent
        spent += gamma
    return len(move_costs), spent


def _budget_variants(move_costs, flips, alpha_3, budget) -> list[tuple[tuple[int, float], str]]:
    """The likely mistakes' results, each with its message."""
    def run(cost, fits, skip=False):
        spent, n = 0.0, 0
        for move, flip in zip(move_costs, flips):
            gamma = cost(float(move), bool(flip))
            if not fits(spent, gamma):
                if skip:
                    continue
                return n, spent
            spent, n = spent + gamma, n + 1
        return n, spent

    kit = lambda m, f: m + (alpha_3 if f else 0.0)  # noqa: E731
    fits = lambda s, g: s + g <= budget + 1e-12  # noqa: E731
    return [
        (run(kit, lambda s, g: s <= budget + 1e-12), "you took the action that crosses the budget: the loop "
         "stops BEFORE the action whose Gamma would take the cumulative cost past the budget (check spent + "
         "planned <= budget first, then act)"),
        (run(lambda m, f: m, fits), "a Flip costs alpha_3 on top of its move: its Gamma is the move's "
         "cost (eq. 8) + alpha_3"),
        (run(lambda m, f: alpha_3 if f else m, fits), "a Flip costs alpha_3 PLUS its move: after the flip "
         "the camera still moves to the chosen view, and the loop pays both"),
        (run(kit, lambda s, g: s + g < budget), "an action that lands exactly on the budget is taken: "
         "spent + planned <= budget (not <)"),
        (run(kit, fits, skip=True), "the loop stops at the first action that does not fit: it does not skip "
         "it and take cheaper later ones"),
    ]


def _budget_cases() -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Seeded plans (move costs, flips, alpha_3, budget): the paper's budgets of 3 with a flip and
    2 without, one that ends exactly on the budget, one that skipping would extend, one too small
    for the first action."""
    cases = []
    for seed, budget in ((0, 3.0), (1, 3.0), (2, 2.0)):
        rng = np.random.default_rng(seed)
        moves = rng.uniform(0.05, 0.35, 20)
        flips = np.zeros(20, bool)
        if budget == 3.0:
            flips[rng.integers(2, 8)] = True
        cases.append((moves, flips, 1.0, budget))
    cases.append((np.array([0.25, 0.5, 0.25, 1.0, 0.5]), np.array([False, False, True, False, False]), 1.0, 2.0))
    cases.append((np.array([0.5, 0.5, 0.9, 0.125, 0.125]), np.zeros(5, bool), 1.0, 1.25))
    cases.append((np.array([0.5, 0.1]), np.array([True, False]), 1.0, 1.0))
    return cases


def _budget_steps() -> list[Step]:
    """Short plans: within the budget, with a flip, one that stops, one whose first action does not fit."""
    def plan(moves: list[float], flips: list[bool], budget: float):
        return np.array(moves), np.array(flips), 1.0, budget

    cases = [
        ("three moves of 0.1, no flip, budget 10", "the cost of a plan well within the budget: the sum of its moves",
         plan([0.1, 0.1, 0.1], [False] * 3, 10.0)),
        ("moves 0.1, 0.2 (a flip), 0.1 with alpha_3 = 1, budget 10", "a flip's Gamma: alpha_3 plus its move",
         plan([0.1, 0.2, 0.1], [False, True, False], 10.0)),
        ("four moves of 0.5, budget 1.2", "the stop: 0.5 + 0.5 = 1.0 fits, a third would reach 1.5 > 1.2, so 2 "
         "actions and 1.0", plan([0.5] * 4, [False] * 4, 1.2)),
        ("a first move of 2, budget 1", "that even the first action is checked: none is taken, nothing is spent",
         plan([2.0, 0.1], [False, False], 1.0)),
    ]
    return [Step(case, tests, args, np.array(_ref_steps_within_budget(*args), float), "your (n_done, cumulative)",
                 pick=lambda out: np.array([float(out[0]), float(out[1])])) for case, tests, args in cases]


def check_steps_within_budget(answer: Callable) -> None:
    """``answer(move_costs (K,), flips (K,) bool, alpha_3, budget) -> (n_done, cumulative)``: how many
    planned actions a budgeted run takes, and the Gamma it spends (paper V-C, eq. 8)."""
    name = "steps_within_budget"
    for moves, flips, alpha_3, budget in _budget_cases():
        n_ref, spent_ref = _ref_steps_within_budget(moves, flips, alpha_3, budget)
        out = call(answer, name, moves.copy(), flips.copy(), alpha_3, budget)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise CheckFailed(f"{name}: return (n_done, cumulative), got {type(out).__name__}")
        n, spent = answer_scalar(out[0], name, "n_done"), answer_scalar(out[1], name, "the cumulative cost")
        if n != round(n):
            raise CheckFailed(f"{name}: n_done = {n:g} is not a whole number of actions: return (n_done, cumulative) "
                              "in that order")
        if n == n_ref and close(spent, spent_ref, rtol=1e-9, atol=1e-12):
            continue
        plan = f"{len(moves)} actions, flips at {np.flatnonzero(flips).tolist()}, alpha_3 = {alpha_3}, budget {budget}"
        for (n_w, spent_w), message in _budget_variants(moves, flips, alpha_3, budget):
            if n == n_w and close(spent, spent_w, rtol=1e-9, atol=1e-12):
                raise CheckFailed(f"{name}: {message} ({plan}: expected {n_ref} actions and {spent_ref:.4f}, "
                                  f"got {n:g} and {spent:.4f})")
        if n == n_ref:
            cause = first_wrong_step(answer, _budget_steps())
            raise CheckFailed(f"{name}: the right number of actions ({n_ref}) but cumulative {spent:.4f}, expected "
                              f"{spent_ref:.4f}: add the Gamma of each action taken, none of the others ({plan})"
                              + (f". {cause}" if cause else ""))
        off = f": n_done is off by {n - n_ref:+g}" if abs(n - n_ref) == 1 else ""
        cause = first_wrong_step(answer, _budget_steps())
        raise CheckFailed(f"{name}: expected {n_ref} actions and a cumulative Gamma of {spent_ref:.4f}, got {n:g} "
                          f"and {spent:.4f} ({plan}){off}" + (f". {cause}" if cause else ""))
    k = check_steps(name, answer, _budget_steps())
    passed(name, f"the loop's budget rule (planning.within_budget) on 6 seeded plans, an exact landing and a "
           f"flip included, and on {k} short ones")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("choose_view", "08", "a view-selection rule that beats random",
             "which candidate teaches the model most: one near the views already seen, or one far from them?",
             check_choose_view, _ref_choose_view),
    Exercise("steps_within_budget", "08", "the cost budget (eq. 8, paper V-C)",
             "re-read the exercise and paper V-C: what does a flip cost, and is the budget checked before or after "
             "an action?",
             check_steps_within_budget, _ref_steps_within_budget),
)
