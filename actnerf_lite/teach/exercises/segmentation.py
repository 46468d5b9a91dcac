"""Notebook 03's checks (segmentation): a RANSAC table plane and mask IoU, against
``perception.segmentation``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from actnerf_lite.constants import TABLE_TOP_Z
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
    passed,
    size_factors,
)


def _table_scene(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of a tilted table (70 %) and a box standing on it (30 %), world frame; and the true normal."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    tilt = Rotation.from_rotvec(np.radians(3.0 + 2.0 * rng.random()) * np.array([np.cos(seed), np.sin(seed), 0.0]))
    n_table, n_box = 1400, 600
    r = 0.25 * np.sqrt(rng.random(n_table))
    phi = rng.uniform(0, 2 * np.pi, n_table)
    table = np.stack([r * np.cos(phi), r * np.sin(phi), rng.normal(0.0, 0.0015, n_table)], 1)
    # a 6 x 16 x 21 cm box on the table: its top and two sides
    u = rng.random((n_box, 2))
    face = rng.integers(0, 3, n_box)
    box = np.where(face[:, None] == 0, np.stack([-0.03 + 0.06 * u[:, 0], -0.08 + 0.16 * u[:, 1],
                                                 np.full(n_box, 0.21)], 1),
                   np.where(face[:, None] == 1, np.stack([np.full(n_box, 0.03), -0.08 + 0.16 * u[:, 0],
                                                          0.21 * u[:, 1]], 1),
                            np.stack([-0.03 + 0.06 * u[:, 0], np.full(n_box, -0.08), 0.21 * u[:, 1]], 1)))
    pts = tilt.apply(np.vstack([table, box])) + np.array([0.0, 0.0, TABLE_TOP_Z])
    return pts[rng.permutation(len(pts))], tilt.apply([0.0, 0.0, 1.0])


def _ref_table_plane(points):
    """The kit's table plane (``segmentation.fit_table_plane``) as (normal, offset)."""
    from actnerf_lite.perception.segmentation import fit_table_plane

    pts = np.asarray(points, float)
    plane = fit_table_plane(pts, np.eye(4), TABLE_TOP_Z, np.ones(len(pts), bool))
    return plane.normal, plane.offset


def _plane_steps() -> list[Step]:
    """Simpler point sets: a flat table alone, a tilted one, then the box on the tilted one; compared
    as the check compares (within 0.2 deg and 1 mm at the table's centre)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    r, phi = 0.25 * np.sqrt(rng.random(600)), rng.uniform(0, 2 * np.pi, 600)
    disc = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(600)], 1)
    top = np.array([0.0, 0.0, TABLE_TOP_Z])
    tilt = Rotation.from_rotvec(np.radians(4.0) * np.array([0.6, 0.8, 0.0]))
    box = np.stack([rng.uniform(-0.03, 0.03, 250), rng.uniform(-0.08, 0.08, 250), np.full(250, 0.21)], 1)
    side = np.stack([np.full(250, 0.03), rng.uniform(-0.08, 0.08, 250), rng.uniform(0.0, 0.21, 250)], 1)
    cases = [("a flat table at z = TABLE_TOP_Z with nothing on it, no noise", "the plane through points that all lie "
              "on it: the normal (0, 0, 1) and the offset d = -n . p0", disc + top),
             ("a table tilted 4 deg with nothing on it, no noise", "the normal of a tilted plane (a cross product of "
              "two in-plane vectors, or the smallest singular vector), turned up, with its offset",
              tilt.apply(disc) + top),
             ("the tilted table with a box's top on it, no noise", "that RANSAC keeps the plane with the MOST points "
              "within the tolerance (the table, not the box's top)", tilt.apply(np.vstack([disc, box])) + top),
             ("the tilted table with a box's side rising from it, no noise", "the inlier tolerance: only points "
              "within a few mm of the plane are the table's (the side's lowest points are close to it, but not on it)",
              tilt.apply(np.vstack([disc, side])) + top)]

    def plane(out):
        n, d = np.asarray(out[0], float).reshape(3), float(np.asarray(out[1], float).reshape(()))
        return np.append(n, d)

    def ok(got, exp):
        angle = np.degrees(np.arccos(np.clip(got[:3] @ exp[:3] / max(np.linalg.norm(got[:3]), 1e-12), -1, 1)))
        return angle <= 0.2 and abs((got[:3] @ top + got[3]) - (exp[:3] @ top + exp[3])) <= 0.001

    return [Step(case, tests, (pts,), np.append(*_ref_table_plane(pts)), "your plane (n_x, n_y, n_z, d)",
                 pick=plane, ok=ok) for case, tests, pts in cases]


def check_table_plane(answer: Callable) -> None:
    """``answer(points (N, 3)) -> (normal (3,), offset)``: the table plane ``n·p + d = 0``, n up."""
    name = "table_plane"
    centre = np.array([0.0, 0.0, TABLE_TOP_Z])
    for seed in (0, 1):
        pts, true_n = _table_scene(seed)
        n_ref, d_ref = _ref_table_plane(pts)
        out = call(answer, name, pts.copy())
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise CheckFailed(f"{name}: return (normal, offset), got {type(out).__name__}")
        n = answer_array(out[0], name, "the normal", (3,))
        d = answer_scalar(out[1], name, "the offset")
        if abs(np.linalg.norm(n) - 1.0) > 1e-3:
            raise CheckFailed(f"{name}: the normal has length {np.linalg.norm(n):.4f}: normalise it to 1")
        if n[2] < 0:
            raise CheckFailed(f"{name}: the normal points down (n_z = {n[2]:.3f}): turn it towards +z, the "
                              "table's upper side (and change the sign of the offset with it)")
        angle = float(np.degrees(np.arccos(np.clip(n @ n_ref, -1, 1))))
        lsq_n = np.linalg.svd(pts - pts.mean(0), full_matrices=False)[2][-1]
        lsq_n = lsq_n if lsq_n[2] > 0 else -lsq_n
        if angle > 0.5:
            if np.degrees(np.arccos(np.clip(n @ lsq_n, -1, 1))) < 0.5:
                raise CheckFailed(f"{name}: your plane is tilted {angle:.1f} deg from the kit's: it is a least-squares "
                                  "fit to ALL the points, and the box's points pull it over. Find the table "
                                  "first (RANSAC: the 3-point plane with the most points within the tolerance), "
                                  "then fit only its inliers")
            cause = first_wrong_step(answer, _plane_steps())
            raise CheckFailed(f"{name}: your normal is {angle:.2f} deg from the kit's (true tilt of the table: "
                              f"{np.degrees(np.arccos(true_n[2])):.1f} deg); most points are on the table"
                              + (f". {cause}" if cause else ""))
        h_ref, h = float(n_ref @ centre + d_ref), float(n @ centre + d)
        if abs(h - h_ref) > 0.001:
            if abs(d + d_ref) < 0.001:
                raise CheckFailed(f"{name}: the offset has the wrong sign: the plane is n . p + d = 0, so "
                                  "d = -n . p0 for a point p0 on the table")
            cause = first_wrong_step(answer, _plane_steps())
            raise CheckFailed(f"{name}: your plane passes {100 * abs(h - h_ref):.1f} cm from the kit's at the "
                              f"table centre (offset {d:.4f}, the kit's {d_ref:.4f})" + (f". {cause}" if cause else ""))
        if angle > 0.2:
            raise CheckFailed(f"{name}: your normal is {angle:.2f} deg from the kit's: after RANSAC, refine the "
                              "plane by least squares on its inliers (the 3-point plane carries the noise of "
                              "its 3 points)")
    n = check_steps(name, answer, _plane_steps())
    passed(name, f"the plane matches segmentation.fit_table_plane within 0.2 deg and 1 mm on 2 seeded tables with a "
           f"box on them and on {n} simpler point sets")


def _mask_pairs(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(3):
        a = ndimage.binary_opening(rng.random((24, 32)) < 0.55, iterations=1)
        b = a.copy()
        b[rng.random(b.shape) < 0.12] ^= True
        pairs.append((a, b))
    pairs.append((np.zeros((8, 8), bool), np.zeros((8, 8), bool)))
    pairs.append((np.ones((8, 8), bool), np.zeros((8, 8), bool)))
    return pairs


def _ref_mask_iou(a, b):
    from actnerf_lite.perception.segmentation import mask_iou

    return mask_iou(a, b)


def _iou_steps() -> list[Step]:
    """Small masks whose IoU is plain to see."""
    def m(*rows: str) -> np.ndarray:
        return np.array([[c == "#" for c in row] for row in rows])

    cases = [("two identical masks", "that masks that agree score 1", m("##..", "##.."), m("##..", "##..")),
             ("two disjoint masks", "that masks that share no pixel score 0", m("##..", "...."), m("....", "..##")),
             ("a = ##.., b = .##. (one row)", "|A n B| / |A u B| = 1 / 3 on a tiny case", m("##.."), m(".##.")),
             ("a 2 x 2 block inside a 4 x 4 block", "|A n B| / |A u B| = 4 / 16 when one mask holds the other",
              m("....", ".##.", ".##.", "...."), m("####", "####", "####", "####"))]
    return [Step(case, tests, (a, b), _ref_mask_iou(a, b), "your IoU", factors=size_factors(pixels=a.size))
            for case, tests, a, b in cases]


def check_mask_iou(answer: Callable) -> None:
    """``answer(a (H, W) bool, b (H, W) bool) -> float``: intersection over union."""
    name = "mask_iou"
    for seed in (0, 1):
        for a, b in _mask_pairs(seed):
            expected = _ref_mask_iou(a, b)
            got = answer_scalar(call(answer, name, a.copy(), b.copy()), name, "the IoU")
            if close(got, expected, rtol=1e-9):
                continue
            inter, union = np.logical_and(a, b).sum(), np.logical_or(a, b).sum()
            if union == 0:
                raise CheckFailed(f"{name}: two empty masks agree perfectly, so the kit's IoU is 1.0 "
                                  f"(you returned {got}): handle the empty union first")
            for wrong, msg in ((2 * inter / (a.sum() + b.sum()), "that is the Dice coefficient 2|A n B| / "
                                "(|A| + |B|): the IoU divides |A n B| by |A u B|"),
                               (inter / max(a.sum(), 1), "you divided by |A| (that is a precision or recall): "
                                "the IoU divides by the union |A u B|"),
                               (inter / max(b.sum(), 1), "you divided by |B| (that is a precision or recall): "
                                "the IoU divides by the union |A u B|"),
                               (float(np.mean(a == b)), "that is the share of pixels on which the masks agree "
                                "(pixel accuracy): the IoU ignores pixels outside both masks")):
                if close(got, wrong, rtol=1e-9):
                    raise CheckFailed(f"{name}: {msg}")
            implied = [(inter / got if got else np.inf, "union"), (got * union, "intersection")]
            counts = {"|A| + |B|, which counts the overlap twice (|A u B| = |A| + |B| - |A n B|)": a.sum() + b.sum(),
                      "|A| + |B| - |A n B|": union, "|A n B|": inter,
                      "|A| + |B| - 2 |A n B| (the pixels in exactly one mask)": union - inter,
                      "the pixels in neither mask": a.size - union, "all the pixels": a.size}
            said = []
            for value, what in implied:
                match = next((k for k, v in counts.items() if np.isfinite(value) and abs(value - v) < 1e-6), None)
                if match and not (what == "union" and match.startswith("|A| + |B| - |A n B|")) and \
                        not (what == "intersection" and match == "|A n B|"):
                    said.append(f"your {what} is {value:g} = {match}")
            cause = "; ".join(said) or first_wrong_step(answer, _iou_steps())
            raise CheckFailed(f"{name}: expected {expected:.4f}, got {got:.4f} (|A n B| = {inter}, |A u B| = {union})"
                              + (f": {cause}" if said else f". {cause}" if cause else ""))
    n = check_steps(name, answer, _iou_steps())
    passed(name, f"matches segmentation.mask_iou on 10 seeded mask pairs, empty ones included, and on {n} small ones")


#: This notebook's exercises, in the order of the notebook (indexed in :data:`actnerf_lite.teach.exercises.EXERCISES`).
EXERCISES: tuple[Exercise, ...] = (
    Exercise("table_plane", "03", "a RANSAC table plane",
             "re-read the exercise: why does a fit to all the points fail, and which points should the final fit "
             "use?",
             check_table_plane, _ref_table_plane),
    Exercise("mask_iou", "03", "mask IoU",
             "intersection over union: which pixels count in each, and what do two empty masks score?",
             check_mask_iou, _ref_mask_iou),
)
