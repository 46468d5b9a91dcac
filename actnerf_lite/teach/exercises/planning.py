"""Notebook 04's checks (the next-best action, paper eq. 8): the move cost, the diverse top-k and
the lambda at which the planner's choice changes, against ``active.planning``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    Step,
    answer_scalar,
    as_np,
    call,
    check_steps,
    close,
    first_wrong_step,
    mismatch,
    passed,
    random_pose,
    wrong_step,
)


def _ref_move_cost(T_from, T_to):
    from actnerf_lite.active.planning import move_cost

    return move_cost(T_from, T_to)


def _pose(rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0), position=(0.0, 0.0, 0.0),
          then: np.ndarray | None = None) -> np.ndarray:
    """A pose rotated by a rotation vector (degrees), after ``then``'s rotation, at ``position``."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix() @ (np.eye(3) if then is None else then)
    T[:3, 3] = position
    return T


def _move_steps() -> list[Step]:
    """Simpler moves, one term of eq. (8) at a time."""
    from actnerf_lite.active.planning import ALPHA_1, ALPHA_2

    R0 = _pose((20.0, -60.0, 45.0))[:3, :3]
    cases = [
        ("no move (the same pose twice)", "that both terms vanish when nothing moves: <q, q>^2 = 1 (one quaternion "
         "convention, w first or last, for both poses) and ||r - r|| = 0",
         _pose((20.0, -60.0, 45.0), (0.1, 0.2, 0.3)), _pose((20.0, -60.0, 45.0), (0.1, 0.2, 0.3))),
        ("a pure translation by (0.1, 0.2, -0.2) m, 0.3 m long", f"the translation term alpha_2 ||r1 - r2|| "
         f"(alpha_2 = {ALPHA_2}, the Euclidean distance in metres)", _pose(), _pose(position=(0.1, 0.2, -0.2))),
        ("a pure rotation of 90 deg about z", f"the rotation term alpha_1 (1 - <q1, q2>^2) (alpha_1 = {ALPHA_1}; "
         "here <q1, q2> = cos 45 deg)", _pose(), _pose((0.0, 0.0, 90.0))),
        ("a pure rotation of 180 deg about x", "the rotation term at its largest, alpha_1 (q2 = +-(0, 1, 0, 0) is "
         "orthogonal to q1 = (1, 0, 0, 0))", _pose(), _pose((180.0, 0.0, 0.0))),
        ("a pure rotation of 90 deg about z from a start turned 78 deg about (0.26, -0.77, 0.58)", "the quaternions of "
         "general rotation matrices (one convention, w first or last, for both)", _pose(then=R0),
         _pose((0.0, 0.0, 90.0), then=R0)),
        ("a rotation of 90 deg about z and a move of 0.3 m together", "that the two terms add",
         _pose(), _pose((0.0, 0.0, 90.0), (0.1, 0.2, -0.2))),
    ]
    return [Step(case, tests, (A, B), _ref_move_cost(A, B), "your cost",
                 factors={"alpha_1 where alpha_2 belongs (or the reverse)": ALPHA_1 / ALPHA_2,
                          "alpha_2 where alpha_1 belongs (or the reverse)": ALPHA_2 / ALPHA_1})
            for case, tests, A, B in cases]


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
        ], rtol=1e-6, diagnose=lambda: first_wrong_step(answer, _move_steps()))
    n = check_steps(name, answer, _move_steps())
    passed(name, f"matches planning.move_cost on 8 seeded pose pairs and on {n} simpler ones")


def _diverse_inputs(seed: int):
    from actnerf_lite.geometry import uniform_sphere

    rng = np.random.default_rng(seed)
    d = uniform_sphere(60, rng) * rng.uniform(0.3, 0.5, (60, 1))
    return d, rng.normal(size=60)


def _ref_diverse_top_k(directions, losses, k, min_sep_deg):
    from actnerf_lite.active.planning import diverse_top_k

    return diverse_top_k(np.asarray(directions), np.argsort(losses), k, min_sep_deg)


_SAME_DIRECTION = "the same direction at 0.4 m and at 0.2 m with the two lowest losses, separation 40 deg"


def _diverse_steps() -> list[Step]:
    """Small candidate sets: no separation, far-apart directions, a near pair, the same direction at
    two lengths, too few far-apart candidates."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    axes = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    near = Rotation.from_rotvec(np.radians(10.0) * np.array([0.0, 0.0, 1.0])).apply(axes[0])
    cone = Rotation.from_rotvec(np.radians(rng.uniform(-6, 6, (5, 3)))).apply(np.array([0.0, 0.0, 0.4]))
    losses6 = np.array([0.3, -0.2, 0.9, 0.1, -0.5, 0.4])
    pair_losses = np.array([-1.0, -0.9, 0.5, 0.6, 0.7, 0.8])
    cases = [
        ("min_sep_deg = 0 (nothing is too close), 6 candidates, k = 4", "that the candidates are taken by "
         "increasing loss (lowest first)", (0.4 * axes, losses6, 4, 0.0)),
        ("6 directions 90 deg apart, separation 40 deg, k = 4", "the same order when no candidate is too close",
         (0.4 * axes, losses6, 4, 40.0)),
        (_SAME_DIRECTION, "that angles are between DIRECTIONS, whatever the vectors' lengths (divide the dot "
         "product by both norms)", (np.vstack([0.4 * axes[0], 0.2 * axes[0], 0.4 * axes[2:]]), pair_losses, 4, 40.0)),
        ("two unit directions 10 deg apart with the two lowest losses, separation 40 deg", "that a candidate "
         "within min_sep_deg (degrees) of a kept one is skipped", (np.vstack([axes[0], near, axes[2:]]),
                                                                  pair_losses, 4, 40.0)),
        ("5 directions within 10 deg of each other, k = 3, separation 40 deg", "that fewer than k are kept when "
         "the candidates run out (here 1)", (cone, rng.normal(size=5), 3, 40.0)),
    ]
    return [Step(case, tests, args, np.asarray(_ref_diverse_top_k(*args)), "your indices",
                 pick=lambda out: np.asarray(out).reshape(-1).astype(float)) for case, tests, args in cases]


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
            found = wrong_step(answer, _diverse_steps())
            if found and found[0].case == _SAME_DIRECTION:  # unnormalised vectors also keep everything
                raise CheckFailed(f"{name}: your separation test keeps candidates that are too close. {found[1]}")
            raise CheckFailed(f"{name}: degrees and radians are mixed up: the separation is {sep} degrees")
        ang = angle_between_deg(d[got][:, None], d[got][None])
        np.fill_diagonal(ang, 180.0)
        if len(got) > 1 and ang.min() < sep:
            i, j = np.unravel_index(int(np.argmin(ang)), ang.shape)
            raise CheckFailed(f"{name}: candidates {got[i]} and {got[j]} are only {ang.min():.1f} deg apart "
                              f"(seen from the object): each kept one must be >= {sep} deg from EVERY kept one")
        cause = first_wrong_step(answer, _diverse_steps())
        raise CheckFailed(f"{name}: expected {expected.tolist()}, got {got.tolist()} (k = {k}, {sep} deg)"
                          + (f". {cause}" if cause else ": walk the candidates by increasing loss and keep one when "
                             "it is far enough from all kept"))
    n = check_steps(name, answer, _diverse_steps())
    passed(name, f"matches planning.diverse_top_k on 3 seeded sets of 60 candidates and on {n} small ones")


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


def _lambda_steps() -> list[Step]:
    """Two and three candidates, where the crossings can be worked out by hand."""
    cases = [
        ("two candidates, U = [2, 1], Gamma = [0.3, 0.1]", "where two lines lambda Gamma - U cross: "
         "lambda 0.3 - 2 = lambda 0.1 - 1 at lambda = 5", [2.0, 1.0], [0.3, 0.1]),
        ("three candidates, U = [2, 1, 1.5], Gamma = [0.3, 0.1, 0.5]", "that a candidate DEARER than the most "
         "uncertain one (the third) never overtakes it: its L falls further behind as lambda grows",
         [2.0, 1.0, 1.5], [0.3, 0.1, 0.5]),
        ("three candidates, U = [2, 1, 0.5], Gamma = [0.3, 0.1, 0.05]", "that the choice changes at the SMALLEST "
         "crossing (5 with the second, 6 with the third)", [2.0, 1.0, 0.5], [0.3, 0.1, 0.05]),
        ("three candidates, U = [1, 2, 0.5], Gamma = [0.1, 0.3, 0.05]", "that lambda = 0 picks the most uncertain "
         "candidate wherever it is in the list (here the second)", [1.0, 2.0, 0.5], [0.1, 0.3, 0.05]),
    ]
    return [Step(case, tests, (np.array(U), np.array(G)), _ref_switch_lambda(U, G), "your lambda")
            for case, tests, U, G in cases]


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
        cause = first_wrong_step(answer, _lambda_steps())
        raise CheckFailed(f"{name}: expected lambda = {expected:.4f}, got {got:.4f}. At lambda = 0 the choice is "
                          f"candidate {i} (U = {U[i]:.2f}, Gamma = {G[i]:.3f}); candidate j overtakes it when "
                          "lambda Gamma_j - U_j < lambda Gamma_i - U_i" + (f". {cause}" if cause else ""))
    n = check_steps(name, answer, _lambda_steps())
    passed(name, f"matches a bisection on argmin(lambda Gamma - U) on 3 seeded candidate sets and on {n} small ones")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("move_cost", "04", "the move cost of eq. (8)",
             "read eq. (8) in the exercise: one term per kind of motion; why is the quaternion product squared?",
             check_move_cost, _ref_move_cost),
    Exercise("diverse_top_k", "04", "the diverse top-k",
             "re-read the exercise (and the circled top-k in 'Candidates on the view shell'): in which order are "
             "the candidates walked, and against which kept ones is a new one tested?",
             check_diverse_top_k, _ref_diverse_top_k),
    Exercise("switch_lambda", "04", "the lambda at which the choice changes",
             "see 'The effect of lambda' above: each candidate's L is a line in lambda; where do two lines cross, "
             "and which candidates can cross first?",
             check_switch_lambda, _ref_switch_lambda),
)
