"""Object masks for training views: from the simulator's geom ids, or a classical segmenter.

The paper segments with Grounded-SAM (text prompt -> box -> SAM mask). This kit needs no model
weights: :func:`segment` uses the geometry of the workcell instead.

1. Back-project the depth image to camera-frame points.
2. Fit the table plane *in the camera frame* (RANSAC near the believed table height, planes
   within 15 degrees of the believed up, then least squares on the inliers). The fit uses only the
   image, so actuation noise on the believed camera pose (a few degrees: centimetres at the
   table) does not shift the plane.
3. Keep the pixels more than ``min_height`` above the plane, below ``max_height``, within
   ``radius`` of the workspace centre along the plane (a cylinder around the object's expected
   place; the robots and the far table are outside it) and further than ``min_range`` from the
   camera (the wrist's own hardware); keep the connected component nearest the centre (and
   large components close to it).
4. Refine by colour: a border of pixels just above / on the plane (the object's bottom rim, and
   table pixels the height test let in) is relabelled by whether its colour is nearer the table's
   colour (estimated from the plane's inliers) or the object's.

:func:`mask_iou` compares masks; ``tests/test_segmentation.py`` reports the IoU against the
simulator's masks on the five objects.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from actnerf_lite.cameras import Intrinsics, camera_directions
from actnerf_lite.constants import TABLE_TOP_Z
from actnerf_lite.geometry import check_finite_pose, invert


def mask_from_ids(capture_or_seg, object_geom_ids: np.ndarray | None = None) -> np.ndarray:
    """The object's pixels from a segmentation image of geom ids (H, W) or a capture.

    With a capture (anything with ``.seg``) and no ids, its ``object_mask`` is returned; otherwise
    the pixels whose id is in ``object_geom_ids``.
    """
    seg = getattr(capture_or_seg, "seg", capture_or_seg)
    if object_geom_ids is None:
        mask = getattr(capture_or_seg, "object_mask", None)
        if mask is None:
            raise ValueError("pass the object's geom ids (e.g. Truth(workcell).object_geom_ids()) "
                             "or a Capture that carries object_mask")
        return np.asarray(mask, bool).copy()
    seg = np.asarray(seg)
    if seg.ndim != 2:
        raise ValueError(f"a segmentation image must be (H, W) geom ids, got shape {seg.shape}")
    return np.isin(seg, np.asarray(object_geom_ids).ravel())


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def camera_points(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Camera-frame points (H, W, 3) of a z-depth image (MuJoCo's depth buffer, metres)."""
    d = camera_directions(intr).numpy().astype(np.float64)
    return d * (np.asarray(depth, np.float64) / np.abs(d[..., 2]))[..., None]


@dataclass
class Plane:
    """A plane ``n·p + d = 0`` in the camera frame, ``n`` pointing to the table's upper side."""

    normal: np.ndarray
    offset: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance above the plane of points (..., 3)."""
        return points @ self.normal + self.offset


def fit_table_plane(points_cam: np.ndarray, T_world_cam: np.ndarray, table_height: float,
                    valid: np.ndarray, band: float = 0.08, max_tilt_deg: float = 15.0, tol: float = 0.004,
                    iters: int = 200, seed: int = 0) -> Plane:
    """Table plane in the camera frame (module docstring, step 2): RANSAC over the points whose
    believed world height is within ``band`` of ``table_height``, planes tilted at most
    ``max_tilt_deg`` from the believed up, most inliers within ``tol`` wins; then least squares
    on its inliers (twice). Deterministic (``seed``)."""
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    up_cam = R.T @ np.array([0.0, 0.0, 1.0])
    believed = Plane(up_cam, float(t[2] - table_height))  # world z = table_height
    P = points_cam[valid]
    Q = P[np.abs(believed.height(P)) < band]
    if len(Q) < 3:
        return believed
    rng = np.random.default_rng(seed)
    best, best_count = believed, int((np.abs(believed.height(Q)) < tol).sum())
    cos_max = np.cos(np.radians(max_tilt_deg))
    for _ in range(iters):
        a, b, c = Q[rng.choice(len(Q), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n = n / norm
        n = n if n @ up_cam > 0 else -n
        if n @ up_cam < cos_max:
            continue
        plane = Plane(n, float(-n @ a))
        count = int((np.abs(plane.height(Q)) < tol).sum())
        if count > best_count:
            best, best_count = plane, count
    for _ in range(2):  # least-squares polish on the inliers
        inl = Q[np.abs(best.height(Q)) < tol]
        if len(inl) < 10:
            break
        centre = inl.mean(0)
        n = np.linalg.svd(inl - centre, full_matrices=False)[2][-1]
        n = n if n @ up_cam > 0 else -n
        best = Plane(n, float(-n @ centre))
    return best


def segment(rgb: np.ndarray, depth: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray,
            table_height: float = TABLE_TOP_Z, centre_world: np.ndarray | None = None, radius: float = 0.16,
            min_height: float = 0.004, max_height: float = 0.30, min_range: float = 0.06,
            colour_band_px: int = 2, min_component: float = 0.25) -> np.ndarray:
    """Classical object mask (H, W) bool from one RGB-D capture (see the module docstring).

    Args:
        rgb: (H, W, 3) uint8 or float in [0, 1]. depth: (H, W) z-depth in metres.
        T_world_cam: the believed camera pose. table_height: z of the table top (world).
        centre_world: where the object stands (default: the table centre, (0, 0, table_height)).
        radius: half-width of the workspace cylinder (metres, along the table).
        min_height, max_height: the band above the plane the object can occupy (metres).
        min_range: points nearer the camera than this are the robot's own hardware.
        min_component: other components must be at least this share of the central one.
    """
    T = check_finite_pose(T_world_cam, "T_world_cam")
    depth = np.asarray(depth, np.float64)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth is {depth.shape}, the intrinsics say {intr.height}x{intr.width}")
    col = np.asarray(rgb, np.float64)
    col = col / 255.0 if np.asarray(rgb).dtype == np.uint8 else col
    if col.shape != (intr.height, intr.width, 3):
        raise ValueError(f"rgb is {col.shape}, expected {(intr.height, intr.width, 3)}")
    valid = np.isfinite(depth) & (depth > 1e-4) & (depth < 0.99 * np.nanmax(depth, initial=0.0) + 1e-9)
    P = camera_points(np.where(valid, depth, 0.0), intr)
    plane = fit_table_plane(P, T, table_height, valid)
    h = plane.height(P)

    c_world = np.array([0.0, 0.0, table_height]) if centre_world is None else np.asarray(centre_world, float)
    c_cam = (invert(T) @ np.append(c_world, 1.0))[:3]
    c_foot = c_cam - plane.height(c_cam) * plane.normal
    foot = P - h[..., None] * plane.normal
    near = valid & (np.linalg.norm(foot - c_foot, axis=-1) < radius)

    mask = near & (h > min_height) & (h < max_height) & (np.linalg.norm(P, axis=-1) > min_range)
    mask = _central_components(mask, np.linalg.norm(foot - c_foot, axis=-1), radius, min_component)
    if colour_band_px and mask.any():
        mask = _refine_by_colour(mask, col, h, near, valid, colour_band_px, min_height)
    return mask


def _central_components(mask: np.ndarray, dist: np.ndarray, radius: float, min_share: float) -> np.ndarray:
    """The connected component nearest the workspace centre (smallest median distance ``dist``
    along the table), plus any other component at least ``min_share`` of its size whose median
    distance is under ``radius / 2`` (parts split in the image by a thin occlusion)."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return mask
    idx = np.arange(1, n + 1)
    sizes = ndimage.sum(mask, labels, index=idx)
    med = np.array([np.median(dist[labels == i]) for i in idx])
    main = int(np.argmin(np.where(sizes >= 3, med, np.inf)))
    keep = (idx == main + 1) | ((sizes >= min_share * sizes[main]) & (med < radius / 2))
    return np.isin(labels, idx[keep])


def _refine_by_colour(mask: np.ndarray, col: np.ndarray, h: np.ndarray, near: np.ndarray,
                      valid: np.ndarray, band_px: int, min_height: float) -> np.ndarray:
    """Relabel a thin band around the mask's boundary, near the plane, by nearest mean colour."""
    table = valid & (np.abs(h) < min_height / 2) & ~ndimage.binary_dilation(mask, iterations=band_px + 2)
    core = ndimage.binary_erosion(mask, iterations=1) & (h > 2 * min_height)
    if table.sum() < 5 or core.sum() < 5:
        return mask
    t_mu, o_mu = col[table].mean(0), col[core].mean(0)
    t_sd = col[table].std(0).mean() + 0.02
    band = (ndimage.binary_dilation(mask, iterations=band_px) & ~ndimage.binary_erosion(mask, iterations=band_px))
    band &= near & (h < 3 * min_height) & (h > -min_height)
    d_table = np.linalg.norm(col - t_mu, axis=-1)
    d_obj = np.linalg.norm(col - o_mu, axis=-1)
    objectish = (d_table > 3 * t_sd) | (d_obj < d_table)
    out = mask.copy()
    out[band] = objectish[band]
    return out
