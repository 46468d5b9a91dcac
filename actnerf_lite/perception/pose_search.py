"""A global search for the object's pose over its resting poses, when re-acquisition from the
intended pose is not trusted (paper IV-D starts iNeRF from the pose the flip intended; a flip that
went wrong leaves the object far from it).

The learner's own surface (never the true mesh) is laid on the table on each of its six box faces
(the object frame's axes pointing down), at ``yaws`` headings each, where the object was last
believed to stand. Every such rest is ranked by the image loss of the captures (one render), and
iNeRF (:func:`actnerf_lite.perception.pose_recovery.reacquire`) refines the best few distinct ones. The answer
is trusted only when no distinct pose explains the captures almost as well (:data:`AMBIGUITY_RATIO`).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics

#: Two poses this far apart in rotation (degrees) are different answers, not one answer refined.
DISTINCT_DEG = 30.0
#: A searched pose is ambiguous, so not trusted, when a distinct one's loss is within this factor.
AMBIGUITY_RATIO = 1.25

#: Rotations (object frame) that put each of the object frame's six axis directions down.
FACE_DOWN: tuple[np.ndarray, ...] = tuple(
    Rotation.from_euler(axis, angle, degrees=True).as_matrix()
    for axis, angle in (("x", 0.0), ("x", 180.0), ("x", 90.0), ("x", -90.0), ("y", 90.0), ("y", -90.0)))


def resting_candidates(vertices_obj: np.ndarray, T_near: np.ndarray, table_z: float, yaws: int = 8) -> np.ndarray:
    """Object poses (6 * yaws, 4, 4) resting on the table: each face of the object frame down, at
    ``yaws`` evenly spaced headings about the world's vertical, centred where ``T_near`` stands.

    Args:
        vertices_obj: (V, 3) points of the object's (learned) surface in its frame.
        T_near: a world pose of the object whose position (x, y) the candidates share.
        table_z: the table top's height (m); each candidate's lowest point touches it.
        yaws: headings per face.
    """
    V = np.asarray(vertices_obj, float).reshape(-1, 3)
    if len(V) == 0:
        raise ValueError("resting_candidates needs the object's surface points; got none")
    if yaws < 1:
        raise ValueError(f"yaws must be >= 1, got {yaws}")
    out = []
    for Q in FACE_DOWN:
        for k in range(yaws):
            R = Rotation.from_euler("z", 360.0 * k / yaws, degrees=True).as_matrix() @ Q
            low = float((V @ R.T)[:, 2].min())
            out.append(geo.make_pose(R, (T_near[0, 3], T_near[1, 3], table_z - low)))
    return np.stack(out)


def search_resting_poses(learner, captures: Sequence[Any], intr: Intrinsics, candidates: np.ndarray,
                         config, keep: int = 3, distinct_deg: float = DISTINCT_DEG) -> list:
    """Rank ``candidates`` (N, 4, 4) by the captures' loss and re-acquire from the best ``keep``
    that are at least ``distinct_deg`` apart; return their
    :class:`~actnerf_lite.perception.pose_recovery.Recovery` results, lowest loss first."""
    from actnerf_lite.perception.pose_recovery import pose_loss, reacquire

    losses = np.array([pose_loss(learner, captures, intr, T, config) for T in candidates])
    chosen: list[np.ndarray] = []
    for i in np.argsort(losses, kind="stable"):
        if all(geo.pose_error(candidates[i], T)[0] >= distinct_deg for T in chosen):
            chosen.append(candidates[i])
        if len(chosen) == keep:
            break
    results = [reacquire(learner, captures, intr, T, config=config) for T in chosen]
    return sorted(results, key=lambda r: r.loss_per_image)


def runner_up(results: Sequence[Any], best, distinct_deg: float = DISTINCT_DEG):
    """The lowest-loss result whose pose is at least ``distinct_deg`` from ``best``'s (None if none):
    when it explains the captures almost as well, the pose is ambiguous."""
    others = [r for r in results if geo.pose_error(r.T_world_obj, best.T_world_obj)[0] >= distinct_deg]
    return min(others, key=lambda r: r.loss_per_image) if others else None
