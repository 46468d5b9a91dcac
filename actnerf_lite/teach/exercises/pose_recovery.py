"""Notebook 06's checks (iNeRF pose re-acquisition): the search's pose parametrisation and the
multi-image SSD loss, against ``perception.pose_recovery``.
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
    call,
    check_steps,
    close,
    first_wrong_step,
    fmt,
    mismatch,
    passed,
    random_pose,
    size_factors,
)


def _x_inputs(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.5, 6), random_pose(rng)


def _ref_pose_from_x(x, T_nominal):
    from actnerf_lite.perception.pose_recovery import pose_from_x

    return pose_from_x(x, T_nominal)


def _x_steps() -> list[Step]:
    """One part of the parametrisation at a time: x = 0, a translation, a rotation from the
    identity, then from a nominal pose away from the origin and rotated."""
    from scipy.spatial.transform import Rotation

    away = np.eye(4)
    away[:3, 3] = (0.1, 0.2, 0.5)
    turned = away.copy()
    turned[:3, :3] = Rotation.from_rotvec(np.radians([0.0, 0.0, 90.0])).as_matrix()

    def x(*v: float) -> np.ndarray:
        return np.array(v, float)

    cases = [
        ("x = 0 from a nominal pose at (0.1, 0.2, 0.5) m turned 90 deg about z", "that x = 0 is the nominal pose",
         x(0, 0, 0, 0, 0, 0), turned),
        ("x = (1, 0, 0, 0, 0, 0) from the identity", "x[:3] in units of 1 cm (T_SCALE_M) along the world axes",
         x(1, 0, 0, 0, 0, 0), np.eye(4)),
        ("x = (0, 0, 0, 0, 0, 1) from the identity", "x[3:] a rotation vector in units of 5 deg (R_SCALE_RAD): "
         "5 deg about +z, counter-clockwise seen from above", x(0, 0, 0, 0, 0, 1), np.eye(4)),
        ("x = (0, 0, 0, 0, 0, 1) from a nominal pose at (0.1, 0.2, 0.5) m", "that the rotation turns the object "
         "about its own centre: the position stays t_nom", x(0, 0, 0, 0, 0, 1), away),
        ("x = (0, 0, 0, 2, 0, 0) from a nominal pose turned 90 deg about z", "that the rotation is about WORLD axes: "
         "exp(r) R_nom, not R_nom exp(r)", x(0, 0, 0, 2, 0, 0), turned),
        ("x = (1, 2, 3, 0, 0, 0) from a nominal pose turned 90 deg about z", "that the translation is along WORLD "
         "axes (not rotated by R_nom)", x(1, 2, 3, 0, 0, 0), turned),
    ]
    return [Step(case, tests, (xv, Tn), _ref_pose_from_x(xv, Tn), "your pose", rtol=1e-6, atol=1e-9,
                 describe=describe_pose) for case, tests, xv, Tn in cases]


def describe_pose(T: np.ndarray) -> str:
    """A 4 x 4 pose in words: its rotation (angle about a unit axis) and its position."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, float)
    where = f"the position {fmt(T[:3, 3])} m"
    if not close(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) or np.linalg.det(T[:3, :3]) < 0:
        return f"a rotation part that is not a rotation ({fmt(T[:3, :3])}) and {where}"
    v = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    angle = float(np.degrees(np.linalg.norm(v)))
    turn = f"a rotation of {angle:.4g} deg about {fmt(v / np.linalg.norm(v))}" if angle > 1e-9 else "no rotation"
    return f"{turn} and {where}"


def check_pose_from_x(answer: Callable) -> None:
    """``answer(x (6,), T_nominal (4, 4)) -> T_world_obj (4, 4)``: the search parametrisation."""
    from scipy.spatial.transform import Rotation

    from actnerf_lite.perception.pose_recovery import R_SCALE_RAD, T_SCALE_M

    name = "pose_from_x"
    for seed in range(4):
        x, Tn = _x_inputs(seed)
        expected = _ref_pose_from_x(x, Tn)
        got = answer_array(call(answer, name, x.copy(), Tn.copy()), name, "the pose", (4, 4))
        if close(got, expected, rtol=1e-6, atol=1e-9):
            continue
        R = Rotation.from_rotvec(x[3:] * R_SCALE_RAD).as_matrix()
        if close(got.T, expected, rtol=1e-6, atol=1e-9):
            raise CheckFailed(f"{name}: your pose is the transpose of the kit's: the rotation's columns and the "
                              "position are the pose's COLUMNS, and its last row is [0, 0, 0, 1]")
        if not close(got[3], [0, 0, 0, 1]):
            raise CheckFailed(f"{name}: the last row of a pose is [0, 0, 0, 1], got {fmt(got[3])}")
        if not close(got[:3, :3], expected[:3, :3], atol=1e-6):
            for wrong, msg in ((Tn[:3, :3] @ R, "you rotated about the object's own axes (R_nom exp(r)): the search "
                                "rotates about WORLD axes through the object's centre, exp(r) R_nom"),
                               (Rotation.from_rotvec(x[3:]).as_matrix() @ Tn[:3, :3], "x[3:] is in units of 5 deg: "
                                f"multiply by R_SCALE_RAD = {R_SCALE_RAD:.4f} rad"),
                               (Rotation.from_rotvec(np.radians(x[3:])).as_matrix() @ Tn[:3, :3],
                                "x[3:] counts units of 5 deg, not degrees"),
                               (Rotation.from_euler("xyz", x[3:] * R_SCALE_RAD).as_matrix() @ Tn[:3, :3],
                                "x[3:] is a rotation VECTOR (axis times angle: from_rotvec), not Euler angles")):
                if close(got[:3, :3], wrong, atol=1e-6):
                    raise CheckFailed(f"{name}: {msg}")
            if close(got[:3, :3], expected[:3, :3].T, atol=1e-6):
                raise CheckFailed(f"{name}: your rotation is the transpose (the inverse) of the kit's: R(x) = "
                                  "exp([x_3:] 5 deg) R_nom, and a rotation's inverse is its transpose")
            cause = first_wrong_step(answer, _x_steps())
            try:
                err = np.degrees(np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ expected[:3, :3].T).as_rotvec()))
                off = f" is {err:.2f} deg from the kit's"
            except ValueError:
                off = " is not a rotation matrix"
            if not close(got[:3, :3] @ got[:3, :3].T, np.eye(3), atol=1e-6):
                off = f" is not a rotation (R R^T = {fmt(got[:3, :3] @ got[:3, :3].T)}, not the identity)"
            raise CheckFailed(f"{name}: the rotation{off}" + (f". {cause}" if cause else ""))
        t, tn = got[:3, 3], Tn[:3, 3]
        for wrong, msg in ((tn + x[:3], f"x[:3] is in cm: multiply by T_SCALE_M = {T_SCALE_M} m"),
                           (tn + Tn[:3, :3] @ x[:3] * T_SCALE_M, "the translation is along WORLD axes: do not "
                            "rotate it by the nominal rotation"),
                           (tn + R @ x[:3] * T_SCALE_M, "the translation is along world axes: do not rotate it"),
                           (x[:3] * T_SCALE_M, "the translation is added to the nominal position t_nom")):
            if close(t, wrong, atol=1e-9):
                raise CheckFailed(f"{name}: {msg}")
        cause = first_wrong_step(answer, _x_steps())
        raise CheckFailed(f"{name}: the position is {np.linalg.norm(t - expected[:3, 3]) * 1000:.2f} mm from the kit's"
                          + (f". {cause}" if cause else ""))
    n = check_steps(name, answer, _x_steps())
    passed(name, f"matches pose_recovery.pose_from_x on 4 seeded vectors and nominal poses and on {n} simpler ones")


def _loss_inputs(seed: int):
    rng = np.random.default_rng(seed)
    sizes = [int(s) for s in rng.integers(30, 200, 4)]
    renders = [rng.random((p, 3)) for p in sizes]
    targets = [np.clip(r + rng.normal(0, 0.1 * (k + 1), r.shape), 0, 1) for k, r in enumerate(renders)]
    return renders, targets


def _ref_multi_image_loss(renders, targets):
    """``pose_recovery.PoseLoss``'s SSD over several images (its per-image means, summed)."""
    import torch

    from actnerf_lite.perception.pose_recovery import PoseLoss, _Image

    class _Model:
        device = "cpu"

    images = [_Image(np.eye(4), torch.arange(len(t)), torch.as_tensor(np.asarray(t), dtype=torch.float64),
                     (0, 0, 0, 0)) for t in targets]
    loss = PoseLoss(_Model(), images, None, np.eye(4), "ssd")
    return float(loss._discrepancy(torch.cat([torch.as_tensor(np.asarray(r), dtype=torch.float64)
                                              for r in renders])))


def _loss_steps() -> list[Step]:
    """One image of one pixel, then of four, then two images of different sizes."""
    def img(*pixels: list[float]) -> np.ndarray:
        return np.array(pixels, float)

    grey = [0.5, 0.5, 0.5]
    cases = [
        ("one image of one pixel, 0.3 off in red only", "the per-pixel term: the mean over the three channels of "
         "the squared difference (0.09 / 3)", [img(grey)], [img([0.8, 0.5, 0.5])]),
        ("one image of four pixels, one of them 0.3 off in red", "the mean over the image's pixels (0.09 / 12)",
         [img(grey, grey, grey, grey)], [img([0.8, 0.5, 0.5], grey, grey, grey)]),
        ("two images of 1 and 3 pixels, each with one pixel 0.3 off in red", "that each image's mean counts once "
         "whatever its size: 0.09 / 3 + 0.09 / 9", [img(grey), img(grey, grey, grey)],
         [img([0.8, 0.5, 0.5]), img([0.8, 0.5, 0.5], grey, grey)]),
    ]
    return [Step(case, tests, (r, t), _ref_multi_image_loss(r, t), "your loss",
                 factors=size_factors(K=len(r), channels=3, pixels=sum(len(x) for x in r)))
            for case, tests, r, t in cases]


def check_multi_image_loss(answer: Callable) -> None:
    """``answer(renders, targets) -> float``: lists of K (P_k, 3) colour arrays; the multi-image SSD."""
    name = "multi_image_loss"
    for seed in (0, 1):
        renders, targets = _loss_inputs(seed)
        expected = _ref_multi_image_loss(renders, targets)
        got = answer_scalar(call(answer, name, [r.copy() for r in renders], [t.copy() for t in targets]), name,
                            "the loss")
        K = len(renders)
        sq = [((r - t) ** 2) for r, t in zip(renders, targets)]
        mismatch(name, "the loss", np.float64(got), np.float64(expected), [
            (np.concatenate(sq).mean(), "you took one mean over all pixels of all images: that weighs "
             "each image by its crop size. Take each image's mean, then sum over the images"),
            (expected / K, f"you averaged over the {K} images: the loss SUMS the per-image means"),
            (sum(s.sum() for s in sq), "you summed the squared differences: take each image's MEAN (per "
             "pixel and channel), so that the scale does not depend on the crop size"),
            (sum(s.sum(-1).mean() for s in sq), "you summed over the colour channels: the per-pixel term "
             "is the mean over the three channels"),
            (sum(np.abs(r - t).mean() for r, t in zip(renders, targets)), "that is the L1 loss: the SSD "
             "squares the differences"),
        ], rtol=1e-6, diagnose=lambda: first_wrong_step(answer, _loss_steps()), factors=size_factors(K=K, channels=3))
    n = check_steps(name, answer, _loss_steps())
    passed(name, f"matches pose_recovery.PoseLoss (SSD) on 2 seeded sets of 4 images and on {n} small ones")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("pose_from_x", "06", "the pose parametrisation",
             "re-read the exercise's T(x): the units of each half of x, and on which side of R_nom the rotation "
             "goes",
             check_pose_from_x, _ref_pose_from_x),
    Exercise("multi_image_loss", "06", "the multi-image SSD loss",
             "re-read the exercise: what is averaged within an image, and how are the images combined?",
             check_multi_image_loss, _ref_multi_image_loss),
)
