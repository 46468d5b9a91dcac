"""Notebook 04's checks (the next-best action, paper eq. 8): the move cost, the diverse top-k and
the lambda at which the planner's choice changes, against ``active.planning``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    answer_scalar,
    as_np,
    call,
    close,
    mismatch,
    passed,
    random_pose,
)


def _ref_move_cost(T_from, T_to):
    from actnerf_lite.active.planning import move_cost

    return move_cost(T_from, T_to)


def check_move_cost(answer: Callable) -> None:
    """``answer(T_from (4, 4), T_to (4, 4)) -> float``: Gamma_move of eq. (8)."""
    from actnerf_lite.active.planning import ALPHA_1, ALPHA_2
    from actnerf_lite.geometry import quat_wxyz_from_matrix

    name = "move_cost"
    rng = np.random.default_rng(0)
    for _ in range(8):
        A, B = random_pose(rng), random_pose(rng)
        expected = _ref_move_cost(A, B)
        got = answer_scalar(call(answer, name, A.copy(), B.copy()), name, "the cost")
        dot = float(quat_wxyz_from_matrix(A[:3, :3]) @ quat_wxyz_from_matrix(B[:3, :3]))
        dist = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
        rot = float(np.linalg.norm(np.degrees(np.arccos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)))))
        mismatch(name, "the cost", np.float64(got), np.float64(expected), [
            (ALPHA_1 * (1 - abs(dot)) + ALPHA_2 * dist, "the rotation term must be 1 - <q1, q2>^2 "
             "(squared), not 1 - |<q1, q2>|: 0 for the same rotation, 1 for rotations 180 deg apart"),
            (ALPHA_1 * (1 - dot) + ALPHA_2 * dist, "the rotation term must be 1 - <q1, q2>^2: q and -q "
             "are the same rotation, and only the square is blind to the sign"),
            (ALPHA_2 * (1 - dot ** 2) + ALPHA_1 * dist, "alpha_1 and alpha_2 are swapped: alpha_1 = "
             f"{ALPHA_1} weighs the rotation, alpha_2 = {ALPHA_2} the distance (metres)"),
            (ALPHA_1 * (1 - dot ** 2) + ALPHA_2 * dist ** 2, "the translation term is the distance "
             "||r1 - r2||, not its square"),
            (ALPHA_1 * np.radians(rot) + ALPHA_2 * dist, "the rotation term is the quaternion distance "
             "1 - <q1, q2>^2, not the rotation angle"),
            (ALPHA_1 * (1 - dot ** 2), "the translation term alpha_2 ||r1 - r2|| is missing"),
            (ALPHA_2 * dist, "the rotation term alpha_1 (1 - <q1, q2>^2) is missing"),
        ], rtol=1e-6)
    passed(name, "matches planning.move_cost on 8 seeded pose pairs")


def _diverse_inputs(seed: int):
    from actnerf_lite.geometry import uniform_sphere

    rng = np.random.default_rng(seed)
    d = uniform_sphere(60, rng) * rng.uniform(0.3, 0.5, (60, 1))
    return d, rng.normal(size=60)


def _ref_diverse_top_k(directions, losses, k, min_sep_deg):
    from actnerf_lite.active.planning import diverse_top_k

    return diverse_top_k(np.asarray(directions), np.argsort(losses), k, min_sep_deg)


def check_diverse_top_k(answer: Callable) -> None:
    """``answer(directions (N, 3), losses (N,), k, min_sep_deg) -> indices``, lowest loss first."""
    from actnerf_lite.geometry import angle_between_deg

    name = "diverse_top_k"
    for seed, k, sep in ((0, 5, 40.0), (1, 8, 40.0), (2, 4, 25.0)):
        d, L = _diverse_inputs(seed)
        expected = np.asarray(_ref_diverse_top_k(d, L, k, sep))
        out = call(answer, name, d.copy(), L.copy(), k, sep)
        got = as_np(out).reshape(-1)
        if np.asarray(out).dtype == bool or (len(got) == len(L) and set(np.unique(got)) <= {0.0, 1.0}):
            raise CheckFailed(f"{name}: return the kept candidates' indices (best first), not a mask")
        got = got.astype(int)
        if len(got) > k:
            raise CheckFailed(f"{name}: you kept {len(got)} candidates: stop at k = {k}")
        if close(np.sort(got), np.sort(expected)) and not close(got, expected):
            raise CheckFailed(f"{name}: the right candidates in the wrong order: list them best (lowest loss) first")
        if close(got, expected):
            continue
        if close(got, np.asarray(_ref_diverse_top_k(d, -L, k, sep))):
            raise CheckFailed(f"{name}: you walked the candidates from the HIGHEST loss: L = lambda Gamma - U "
                              "is minimised, so start from the lowest")
        if close(got, np.asarray(_ref_diverse_top_k(d, L, k, np.degrees(sep)))) or \
                close(got, np.asarray(_ref_diverse_top_k(d, L, k, np.radians(sep)))):
            raise CheckFailed(f"{name}: degrees and radians are mixed up: the separation is {sep} degrees")
        ang = angle_between_deg(d[got][:, None], d[got][None])
        np.fill_diagonal(ang, 180.0)
        if len(got) > 1 and ang.min() < sep:
            i, j = np.unravel_index(int(np.argmin(ang)), ang.shape)
            raise CheckFailed(f"{name}: candidates {got[i]} and {got[j]} are only {ang.min():.1f} deg apart "
                              f"(seen from the object): each kept one must be >= {sep} deg from EVERY kept one")
        raise CheckFailed(f"{name}: expected {expected.tolist()}, got {got.tolist()} (k = {k}, {sep} deg): walk "
                          "the candidates by increasing loss and keep one when it is far enough from all kept")
    passed(name, "matches planning.diverse_top_k on 3 seeded sets of 60 candidates")


def _lambda_inputs(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    U = rng.uniform(0.5, 3.0, 12)
    G = rng.uniform(0.02, 0.4, 12)
    if seed == 2:  # the most uncertain candidate is also the cheapest: it is never left
        G[np.argmax(U)] = 0.01
    return U, G


def _choice(U: np.ndarray, G: np.ndarray, lam: float) -> int:
    """The planner's choice among candidates: the lowest ``L = lambda Gamma - U``."""
    return int(np.argmin(lam * G - U))


def _ref_switch_lambda(U, Gamma):
    """The smallest lambda at which the choice leaves the most uncertain candidate, found by
    bisection on the planner's rule (inf when it never does)."""
    U, G = np.asarray(U, float), np.asarray(Gamma, float)
    first, hi = _choice(U, G, 0.0), 1.0
    while _choice(U, G, hi) == first:
        hi *= 2.0
        if hi > 1e9:
            return float("inf")
    lo = 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _choice(U, G, mid) == first else (lo, mid)
    return hi


def check_switch_lambda(answer: Callable) -> None:
    """``answer(U (N,), Gamma (N,)) -> float``: the smallest lambda at which ``argmin lambda Gamma - U``
    is no longer the most uncertain candidate (``inf`` if never)."""
    name = "switch_lambda"
    for seed in (0, 1, 2):
        U, G = _lambda_inputs(seed)
        expected = _ref_switch_lambda(U, G)
        got = answer_scalar(call(answer, name, U.copy(), G.copy()), name, "lambda")
        i = int(np.argmax(U))
        if np.isinf(expected):
            if not np.isinf(got):
                raise CheckFailed(f"{name}: here the most uncertain candidate ({i}) is also the cheapest to reach "
                                  f"(Gamma {G[i]:.3f}): no lambda makes another one win, return float('inf')")
            continue
        if close(got, expected, rtol=1e-6):
            continue
        cheaper = G < G[i]
        ratios = (U[i] - U[cheaper]) / (G[i] - G[cheaper])
        if float(got).is_integer() and 0 <= got < len(U):
            raise CheckFailed(f"{name}: return the value of lambda, not a candidate's index")
        if got < 0:
            raise CheckFailed(f"{name}: lambda cannot be negative: only candidates CHEAPER than the most "
                              "uncertain one can overtake it as lambda grows")
        if close(got, ratios.max(), rtol=1e-6):
            raise CheckFailed(f"{name}: you took the largest crossing lambda: the choice changes at the FIRST "
                              "(smallest) lambda where a cheaper candidate's L drops below the current one's")
        raise CheckFailed(f"{name}: expected lambda = {expected:.4f}, got {got:.4f}. At lambda = 0 the choice is "
                          f"candidate {i} (U = {U[i]:.2f}, Gamma = {G[i]:.3f}); candidate j overtakes it when "
                          "lambda Gamma_j - U_j < lambda Gamma_i - U_i")
    passed(name, "matches a bisection on argmin(lambda Gamma - U) on 3 seeded candidate sets")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("move_cost", "04", "the move cost of eq. (8)",
             "alpha_1 (1 - <q1, q2>^2) + alpha_2 ||r1 - r2||, quaternions from the rotation matrices",
             check_move_cost, _ref_move_cost),
    Exercise("diverse_top_k", "04", "the diverse top-k",
             "walk np.argsort(losses); keep a candidate if it is >= min_sep_deg from every kept one; stop at k",
             check_diverse_top_k, _ref_diverse_top_k),
    Exercise("switch_lambda", "04", "the lambda at which the choice changes",
             "a cheaper j (Gamma_j < Gamma_i) overtakes the most uncertain i at (U_i - U_j) / (Gamma_i - Gamma_j)",
             check_switch_lambda, _ref_switch_lambda),
)
