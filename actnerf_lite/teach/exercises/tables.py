"""Notebook 09's checks (the paper's tables, section V): a table's total cell over seeds and the
flip's gain paired by seed, against ``experiments.tables``.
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


def _ref_seed_total(values, objects):
    from actnerf_lite.experiments.tables import seed_total

    return seed_total(values, objects)


def _total_cases() -> list[tuple[dict[int, dict[str, float]], tuple[str, ...]]]:
    """Seeded per-seed, per-object final PSNRs: full sweeps, one with a seed missing an object, and
    a small one where a seed lacks the mug."""
    objects = ("basket", "cheezit", "mug", "rubiks", "spam")
    base = {"basket": 17.0, "cheezit": 22.0, "mug": 26.0, "rubiks": 30.0, "spam": 25.0}
    cases = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        values = {s: {o: base[o] + rng.normal(0, 1.0) for o in objects} for s in range(3)}
        if seed == 1:
            del values[2]["mug"]  # an unfinished run
        cases.append((values, objects))
    cases.append(({0: {"cheezit": 21.0, "mug": 27.0}, 1: {"cheezit": 23.0}, 2: {"cheezit": 22.0, "mug": 25.0}},
                  ("cheezit", "mug")))
    return cases


def _total_variants(values, objects) -> list[tuple[tuple[float, float], str]]:
    seeds = list(values)
    full = [s for s in seeds if all(o in values[s] for o in objects)]
    per_seed_all = [np.mean([values[s][o] for o in objects if o in values[s]]) for s in seeds]
    pooled = [values[s][o] for s in full for o in objects]
    pooled_all = [values[s][o] for s in seeds for o in objects if o in values[s]]
    per_seed = [np.mean([values[s][o] for o in objects]) for s in full]
    out = [((float(np.mean(pooled)), float(np.std(pooled, ddof=1))), "the sd is over SEEDS: average each seed's "
            "runs over the objects first, then take mean and sd of those per-seed totals (pooling every run mixes "
            "the objects' differences into the spread)"),
           ((float(np.mean(pooled_all)), float(np.std(pooled_all, ddof=1))), "average each seed over the objects "
            "first, then take mean and sd over seeds; and leave out seeds that miss an object")]
    if len(per_seed) > 1:
        out.append(((float(np.mean(per_seed)), float(np.std(per_seed))), "the kit's tables use the sample "
                    "sd (ddof=1), not the population sd (ddof=0, np.std's default)"))
    if len(full) < len(seeds):
        out.append(((float(np.mean(per_seed_all)), float(np.std(per_seed_all, ddof=1))), "a seed that misses an "
                    "object's run must be left out of the total: its mean is over other objects"))
    return out


def _triple(out) -> np.ndarray:
    return np.array([float(np.asarray(x, float).reshape(())) for x in out])


def _total_steps() -> list[Step]:
    """Small sweeps whose total is plain to see."""
    cases = [
        ("one object, three seeds at 20, 22 and 24 dB", "the mean and the SAMPLE sd (ddof = 1) over seeds: 22 +- 2 "
         "over 3", {0: {"mug": 20.0}, 1: {"mug": 22.0}, 2: {"mug": 24.0}}, ("mug",)),
        ("three objects, three seeds, every run there", "that each seed is first averaged (a mean) over the "
         "objects: per-seed totals 21, 23, 25", {0: {"mug": 18.0, "rubiks": 22.0, "spam": 23.0},
                                                 1: {"mug": 23.0, "rubiks": 21.0, "spam": 25.0},
                                                 2: {"mug": 24.0, "rubiks": 24.0, "spam": 27.0}},
         ("mug", "rubiks", "spam")),
        ("two objects, three seeds, seed 2 without its spam run", "that a seed that lacks an object's run is left "
         "out: 2 seeds", {0: {"mug": 18.0, "spam": 22.0}, 1: {"mug": 23.0, "spam": 21.0}, 2: {"mug": 30.0}},
         ("mug", "spam")),
    ]
    return [Step(case, tests, (values, objects), np.array(_ref_seed_total(values, objects), float),
                 "your (mean, sd, n_seeds)", pick=_triple) for case, tests, values, objects in cases]


def check_seed_total(answer: Callable) -> None:
    """``answer(values {seed: {object: PSNR}}, objects) -> (mean, sd, n_seeds)``: a table's total cell."""
    name = "seed_total"
    for values, objects in _total_cases():
        mean_ref, sd_ref, n_ref = _ref_seed_total(values, objects)
        out = call(answer, name, {s: dict(v) for s, v in values.items()}, tuple(objects))
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise CheckFailed(f"{name}: return (mean, sd, n_seeds), got {type(out).__name__}")
        mean, sd, n = (answer_scalar(x, name, what) for x, what in zip(out, ("the mean", "the sd", "n_seeds")))
        if close([mean, sd], [mean_ref, sd_ref], rtol=1e-9, atol=1e-9) and n == n_ref:
            continue
        for (m_w, sd_w), message in _total_variants(values, objects):
            if close([mean, sd], [m_w, sd_w], rtol=1e-9, atol=1e-9):
                raise CheckFailed(f"{name}: {message}")
        if close([mean, sd], [mean_ref, sd_ref], rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: mean and sd are right but n_seeds = {n:g}, expected {n_ref}: count the "
                              "seeds that have every object")
        cause = first_wrong_step(answer, _total_steps())
        raise CheckFailed(f"{name}: expected {mean_ref:.4f} ± {sd_ref:.4f} over {n_ref} seeds, got {mean:.4f} ± "
                          f"{sd:.4f} over {n:g}" + (f". {cause}" if cause else ""))
    k = check_steps(name, answer, _total_steps())
    passed(name, f"matches tables.seed_total on 4 seeded sweeps, an unfinished run included, and on {k} small ones")


def _ref_paired_gain(with_flip, without_flip):
    from actnerf_lite.experiments.tables import paired_gain

    return paired_gain(with_flip, without_flip)


def _gain_steps() -> list[Step]:
    """Small paired sweeps whose gain is plain to see."""
    cases = [
        ("three seeds, each 2 dB better with the flip", "the per-seed difference with_flip - without_flip: 2 +- 0 "
         "over 3", {0: 22.0, 1: 25.0, 2: 20.0}, {0: 20.0, 1: 23.0, 2: 18.0}),
        ("three seeds gaining -1, 2 and 5 dB", "signed differences (a seed may lose) and their sample sd "
         "(ddof = 1): 2 +- 3 over 3", {0: 19.0, 1: 25.0, 2: 23.0}, {0: 20.0, 1: 23.0, 2: 18.0}),
        ("seeds 0, 1, 2 with the flip, 1, 2, 3 without", "that only the seeds both sides have are paired (1 and 2)",
         {0: 30.0, 1: 25.0, 2: 21.0}, {1: 23.0, 2: 18.0, 3: 10.0}),
    ]
    return [Step(case, tests, (a, b), np.array(_ref_paired_gain(a, b), float), "your (mean, sd, n_pairs)",
                 pick=_triple) for case, tests, a, b in cases]


def check_paired_gain(answer: Callable) -> None:
    """``answer(with_flip {seed: PSNR}, without_flip {seed: PSNR}) -> (mean, sd, n_pairs)``: the flip's
    gain paired by seed."""
    name = "paired_gain"
    rng = np.random.default_rng(9)
    cases = []
    for k in range(3):
        start = rng.normal(20.0, 1.5, 4)  # the seed's start decides much of its final PSNR
        without = {s: float(start[s] + rng.normal(0, 0.2)) for s in range(4)}
        with_flip = {s: float(start[s] + 3.0 + rng.normal(0, 0.3)) for s in range(4)}
        if k == 1:
            del without[3]  # a run that has not finished
        if k == 2:
            with_flip[7] = 30.0  # a seed only one side has
        cases.append((with_flip, without))
    for with_flip, without in cases:
        m_ref, sd_ref, n_ref = _ref_paired_gain(with_flip, without)
        out = call(answer, name, dict(with_flip), dict(without))
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise CheckFailed(f"{name}: return (mean, sd, n_pairs), got {type(out).__name__}")
        m, sd, n = (answer_scalar(x, name, what) for x, what in zip(out, ("the mean", "the sd", "n_pairs")))
        if close([m, sd, n], [m_ref, sd_ref, n_ref], rtol=1e-9, atol=1e-9):
            continue
        a, b = list(with_flip.values()), list(without.values())
        if close(m, -m_ref, rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: the gain is with_flip - without_flip (positive when the flip helps)")
        if close(m, np.mean(a) - np.mean(b), rtol=1e-9, atol=1e-9) and not close(m, m_ref, rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: pair the runs by seed: take the differences of the seeds BOTH have, not "
                              "the difference of the two means over whatever runs each side has")
        if close(m, m_ref, rtol=1e-9, atol=1e-9) and not close(sd, sd_ref, rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: the sd is that of the per-seed DIFFERENCES (np.std, ddof 1: the seeds' "
                              "shared start cancels in them), not the two sides' spreads combined")
        cause = first_wrong_step(answer, _gain_steps())
        raise CheckFailed(f"{name}: expected {m_ref:+.4f} ± {sd_ref:.4f} over {n_ref} pairs, got {m:+.4f} ± "
                          f"{sd:.4f} over {n:g}" + (f". {cause}" if cause else ""))
    k = check_steps(name, answer, _gain_steps())
    passed(name, f"matches tables.paired_gain on 3 seeded sweeps, unmatched seeds included, and on {k} small ones")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("seed_total", "09", "a table's total cell over seeds",
             "re-read the exercise and 'Table I' above: what is the sd taken over, and which seeds count?",
             check_seed_total, _ref_seed_total),
    Exercise("paired_gain", "09", "the flip's gain paired by seed",
             "re-read the exercise and 'Fig. 6' above: why pair by seed, and which seeds can be paired?",
             check_paired_gain, _ref_paired_gain),
)
