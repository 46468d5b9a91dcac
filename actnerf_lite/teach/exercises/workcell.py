"""Notebook 07's checks (the workcell): look-at with a fixed roll (``geometry.look_at``) and a
min-jerk profile (``robot.arms.min_jerk``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    Step,
    answer_array,
    as_np,
    call,
    check_steps,
    close,
    first_wrong_step,
    fmt,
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


def _look_steps() -> list[Step]:
    """Cameras whose axes can be read off by hand: on the +x axis, on the -y axis, then above and aside."""
    cases = [("an eye at (1, 0, 0) looking at the origin", "the kit's convention where it is plain: the camera looks "
              "along its -z, so the third column is +x (from the target to the eye); x (the image's right) is forward "
              "x up = (0, 1, 0); y = x x forward = (0, 0, 1)", np.array([1.0, 0.0, 0.0]), np.zeros(3)),
             ("an eye at (0, -2, 0.5) looking at (0, 0, 0.5)", "the same convention from another side, and that the "
              "axes are unit vectors (the eye is 2 m away)", np.array([0.0, -2.0, 0.5]), np.array([0.0, 0.0, 0.5])),
             ("an eye at (0.3, 0.4, 1.2) looking at (0, 0, 0.5)", "a camera looking down at the target: x stays "
              "horizontal, y points up in the image", np.array([0.3, 0.4, 1.2]), np.array([0.0, 0.0, 0.5]))]
    return [Step(case, tests, (eye, target), _ref_look_at(eye, target), "your pose", rtol=1e-6, atol=1e-8,
                 describe=_describe_camera) for case, tests, eye, target in cases]


def _describe_camera(T: np.ndarray) -> str:
    T = np.asarray(T, float)
    return f"columns x {fmt(T[:3, 0])}, y {fmt(T[:3, 1])}, z {fmt(T[:3, 2])}, position {fmt(T[:3, 3])}"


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
            if close(R.T, expected[:3, :3], atol=1e-6):
                raise CheckFailed(f"{name}: your rotation is transposed: the camera's axes x, y, z (in world "
                                  "coordinates) are the COLUMNS of T[:3, :3], not its rows")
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
            if R[2, 1] < 0:
                raise CheckFailed(f"{name}: the image is upside down: +y (second column) must point up (y_z > 0)")
            cause = first_wrong_step(answer, _look_steps())
            raise CheckFailed(f"{name}: for the eye {fmt(eye)} and the target {fmt(target)} your pose has "
                              f"{_describe_camera(got)}; the kit's {_describe_camera(expected)}"
                              + (f". {cause}" if cause else ""))
    n = check_steps(name, answer, _look_steps())
    passed(name, f"matches geometry.look_at on 12 seeded eye/target pairs and on {n} simpler ones")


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
    ], rtol=1e-6, atol=1e-9, diagnose=lambda: _profile_cause(answer))
    if not close(got[[0, -1]], expected[[0, -1]], rtol=1e-6, atol=1e-9):
        raise CheckFailed(f"{name}: phases outside [0, 1] must be clipped: before the start the arm rests at q0, "
                          "after the end at q1")
    passed(name, "matches robot.arms.min_jerk on a 7-joint move at 23 phases, outside [0, 1] included")


def _profile_cause(answer: Callable) -> str | None:
    """The first property of the min-jerk profile that the answer's lacks, read off one joint
    moving from 0 to 1 (its configurations are then the profile p(s) itself): the ends, the
    symmetry p(s) + p(1 - s) = 1, zero speed and zero acceleration at both ends, the values."""
    name = "min_jerk"
    s = np.linspace(0.0, 1.0, 201)
    h = s[1] - s[0]
    ref = _ref_min_jerk(np.zeros(1), np.ones(1), s)[:, 0]
    p = as_np(call(answer, name, np.zeros(1), np.ones(1), s.copy()))
    if p.shape != (len(s), 1) or not np.isfinite(p).all():
        return (f"For one joint moving from 0 to 1 at {len(s)} phases your result has shape {p.shape}, expected "
                f"{(len(s), 1)}")
    p = p[:, 0]
    if close(p, ref, rtol=1e-6, atol=1e-9):
        two = as_np(call(answer, name, np.array([0.0, 0.0]), np.array([1.0, -2.0]), s.copy()))
        if two.shape == (len(s), 2) and not close(two, _ref_min_jerk(np.zeros(2), np.array([1.0, -2.0]), s)):
            return ("For one joint from 0 to 1 your profile is right, but with two joints (0 -> 1 and 0 -> -2) it "
                    "is not: every joint follows the same profile, scaled by its own q1 - q0 (s as a column, "
                    "s[:, None], broadcasts over the joints)")
        return None
    speed = (p[1] - p[0]) / h, (p[-1] - p[-2]) / h
    accel = (p[2] - 2 * p[1] + p[0]) / h ** 2, (p[-1] - 2 * p[-2] + p[-3]) / h ** 2
    head = "For one joint moving from 0 to 1 (so that your configurations are the profile p(s) itself) "
    if abs(p[0]) > 1e-6 or abs(p[-1] - 1) > 1e-6:
        return head + f"your p(0) = {p[0]:.4g} and p(1) = {p[-1]:.4g}: a profile starts at 0 and ends at 1"
    if not close(p + p[::-1], np.ones_like(p), atol=1e-6):
        return head + (f"your p(0.25) = {p[50]:.4g} and p(0.75) = {p[150]:.4g} do not add up to 1: the min-jerk "
                       "profile is symmetric, p(s) + p(1 - s) = 1")
    if max(abs(v) for v in speed) > 0.05:
        return head + (f"your profile starts with a speed of {speed[0]:.3g} and ends with {speed[1]:.3g} (per unit "
                       "phase): min-jerk starts and ends at rest, p'(0) = p'(1) = 0")
    if max(abs(v) for v in accel) > 0.5:
        return head + (f"your profile starts with an acceleration of {accel[0]:.3g} and ends with {accel[1]:.3g}: "
                       "min-jerk also has p''(0) = p''(1) = 0")
    return head + (f"your p(0.25) = {p[50]:.4g}, the quintic's {ref[50]:.4g}; it rests at both ends, but it is not "
                   "10s^3 - 15s^4 + 6s^5")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("look_at", "07", "look-at with a fixed roll",
             "re-read the kit's camera convention in the exercise: which camera axis looks at the target, and "
             "where do a pose's axes go, rows or columns?",
             check_look_at, _ref_look_at),
    Exercise("min_jerk", "07", "a min-jerk profile",
             "the exercise gives the profile; what happens to phases outside [0, 1], and what shape is the "
             "result?",
             check_min_jerk, _ref_min_jerk),
)
