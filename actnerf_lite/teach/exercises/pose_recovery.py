"""Notebook 06's checks (iNeRF pose re-acquisition): the search's pose parametrisation and the
multi-image SSD loss, against ``perception.pose_recovery``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.teach.exercises._common import (
    CheckFailed,
    Exercise,
    answer_array,
    answer_scalar,
    call,
    close,
    mismatch,
    passed,
    random_pose,
)


def _x_inputs(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.5, 6), random_pose(rng)


def _ref_pose_from_x(x, T_nominal):
    from actnerf_lite.perception.pose_recovery import pose_from_x

    return pose_from_x(x, T_nominal)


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
        if not close(got[3], [0, 0, 0, 1]):
            raise CheckFailed(f"{name}: the last row of a pose is [0, 0, 0, 1], got {got[3].tolist()}")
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
            err = np.degrees(np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ expected[:3, :3].T).as_rotvec()))
            raise CheckFailed(f"{name}: the rotation is {err:.2f} deg from the kit's")
        t, tn = got[:3, 3], Tn[:3, 3]
        for wrong, msg in ((tn + x[:3], f"x[:3] is in cm: multiply by T_SCALE_M = {T_SCALE_M} m"),
                           (tn + Tn[:3, :3] @ x[:3] * T_SCALE_M, "the translation is along WORLD axes: do not "
                            "rotate it by the nominal rotation"),
                           (tn + R @ x[:3] * T_SCALE_M, "the translation is along world axes: do not rotate it"),
                           (x[:3] * T_SCALE_M, "the translation is added to the nominal position t_nom")):
            if close(t, wrong, atol=1e-9):
                raise CheckFailed(f"{name}: {msg}")
        raise CheckFailed(f"{name}: the position is {np.linalg.norm(t - expected[:3, 3]) * 1000:.2f} mm from the kit's")
    passed(name, "matches pose_recovery.pose_from_x on 4 seeded vectors and nominal poses")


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
        ], rtol=1e-6)
    passed(name, "matches pose_recovery.PoseLoss (SSD) on 2 seeded sets of 4 images")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("pose_from_x", "06", "the pose parametrisation",
             "R = Rotation.from_rotvec(x[3:] * R_SCALE_RAD).as_matrix() @ R_nom, t = t_nom + x[:3] * T_SCALE_M",
             check_pose_from_x, _ref_pose_from_x),
    Exercise("multi_image_loss", "06", "the multi-image SSD loss",
             "per image: mean over pixels and channels of the squared difference; then sum over images",
             check_multi_image_loss, _ref_multi_image_loss),
)
