"""Notebook 07's checks (the workcell): look-at with a fixed roll (``geometry.look_at``) and a
min-jerk profile (``robot.arms.min_jerk``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    answer_array,
    as_np,
    call,
    close,
    mismatch,
    passed,
)


def _eyes(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(6):
        target = rng.uniform(-0.2, 0.2, 3) + np.array([0.0, 0.0, 0.5])
        el, az, r = np.radians(rng.uniform(-70, 70)), rng.uniform(0, 2 * np.pi), rng.uniform(0.2, 0.6)
        out.append((target + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]), target))
    return out


def _ref_look_at(eye, target):
    from actnerf_lite.geometry import look_at

    return look_at(eye, target)


def check_look_at(answer: Callable) -> None:
    """``answer(eye (3,), target (3,)) -> T_world_cam (4, 4)``: looks along -z, +y up, x horizontal."""
    name = "look_at"
    for seed in (0, 1):
        for eye, target in _eyes(seed):
            expected = _ref_look_at(eye, target)
            got = answer_array(call(answer, name, eye.copy(), target.copy()), name, "the pose", (4, 4))
            if close(got, expected, rtol=1e-6, atol=1e-8):
                continue
            R = got[:3, :3]
            if not close(got[:3, 3], eye, atol=1e-9):
                raise CheckFailed(f"{name}: the translation column must be the eye position {eye.round(3).tolist()}")
            if not close(R.T @ R, np.eye(3), atol=1e-6):
                raise CheckFailed(f"{name}: the rotation's columns are not orthonormal: normalise each axis")
            fwd = (target - eye) / np.linalg.norm(target - eye)
            if close(R[:, 2], fwd, atol=1e-6):
                raise CheckFailed(f"{name}: your camera's +z points at the target: the camera looks along its "
                                  "-z (MuJoCo / OpenGL), so the third column is -forward")
            if not close(R[:, 2], -fwd, atol=1e-6):
                raise CheckFailed(f"{name}: the camera does not look at the target: the third column must be "
                                  "-(target - eye) / ||target - eye||")
            if np.linalg.det(R) < 0:
                raise CheckFailed(f"{name}: your frame is left-handed (det = -1): x = forward x up, y = x x forward")
            if abs(R[2, 0]) > 1e-6:
                raise CheckFailed(f"{name}: the image is rolled: its x axis (first column) must be horizontal, "
                                  f"x = forward x world-up (yours has x_z = {R[2, 0]:.3f})")
            raise CheckFailed(f"{name}: the image is upside down: +y (second column) must point up (y_z > 0)")
    passed(name, "matches geometry.look_at on 12 seeded eye/target pairs")


def _ref_min_jerk(q0, q1, s):
    from actnerf_lite.robot.arms import min_jerk

    return min_jerk(q0, q1, s)


def check_min_jerk(answer: Callable) -> None:
    """``answer(q0 (n,), q1 (n,), s (K,)) -> (K, n)``: min-jerk interpolation at phases s (clipped to [0, 1])."""
    name = "min_jerk"
    rng = np.random.default_rng(0)
    q0, q1 = rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7)
    s = np.concatenate([[-0.2], np.linspace(0.0, 1.0, 21), [1.3]])
    expected = _ref_min_jerk(q0, q1, s)
    out = call(answer, name, q0.copy(), q1.copy(), s.copy())
    if as_np(out).shape == expected.shape[::-1]:
        raise CheckFailed(f"{name}: the result is transposed: one row per phase, shape {expected.shape}")
    got = answer_array(out, name, "the trajectory", expected.shape)
    inner = slice(1, -1)
    u = np.clip(s, 0, 1)[:, None]
    mismatch(name, "a configuration", got[inner], expected[inner], [
        ((q0 + (q1 - q0) * (3 * u ** 2 - 2 * u ** 3))[inner], "that is the cubic 3s^2 - 2s^3: its speed "
         "is 0 at both ends but its acceleration jumps there; min-jerk is the quintic 10s^3 - 15s^4 + 6s^5 (zero speed "
         "AND acceleration at both ends)"),
        ((q0 + (q1 - q0) * u)[inner], "that is a straight line in time (constant speed, so a jump in speed "
         "at the start and the end): use the quintic 10s^3 - 15s^4 + 6s^5"),
        ((q1 + (q0 - q1) * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5))[inner], "you go from q1 to q0: s = 0 is "
         "the start q0"),
    ], rtol=1e-6, atol=1e-9)
    if not close(got[[0, -1]], expected[[0, -1]], rtol=1e-6, atol=1e-9):
        raise CheckFailed(f"{name}: phases outside [0, 1] must be clipped: before the start the arm rests at q0, "
                          "after the end at q1")
    passed(name, "matches robot.arms.min_jerk on a 7-joint move at 23 phases, outside [0, 1] included")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("look_at", "07", "look-at with a fixed roll",
             "f = (target - eye) / norm; x = f x (0, 0, 1) normalised; y = x x f; columns x, y, -f and the eye",
             check_look_at, _ref_look_at),
    Exercise("min_jerk", "07", "a min-jerk profile",
             "clip s to [0, 1]; q0 + (q1 - q0) (10 s^3 - 15 s^4 + 6 s^5), one row per phase",
             check_min_jerk, _ref_min_jerk),
)
