"""Segmentation: masks from simulator ids, and the classical segmenter against them (IoU >= 0.9)."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.perception.segmentation import camera_points, fit_table_plane, mask_from_ids, mask_iou, segment
from actnerf_lite.robot import workcell

TABLE_Z = workcell.Layout().table_top_z
#: Camera offsets from the object's centre: high, medium, low, from both arms' sides.
OFFSETS = [(-0.22, 0.05, 0.22), (0.25, -0.10, 0.20), (-0.28, -0.12, 0.06), (0.24, 0.15, 0.10)]


def captures(name: str, n_random: int = 4):
    """Noisy wrist-camera captures of one object from fixed and seeded random shell views, each
    from a freshly reset workcell (a sweep from one view to the next can push the object)."""
    wc = workcell.Workcell(name, seed=1, image_size=64, pose_noise=True)  # robust to 7 mm / 3 deg pose errors
    try:
        c = wc.believed_object_pose[:3, 3]
        rng = np.random.default_rng(len(name))
        r = wc.obj.view_radius
        offsets = list(OFFSETS) + list(geo.sample_shell(n_random, 0.9 * r, 1.1 * r, rng, 5, 75))
        out = []
        for off in offsets:
            wc.reset()
            mr = wc.move(geo.look_at(c + np.asarray(off), c))
            if mr.ok:
                out.append(wc.capture())
        return out
    finally:
        wc.close()


@pytest.mark.parametrize("name", ["basket", "cheezit", "mug", "rubiks", "spam"])
def test_classical_segmenter_matches_sim_masks(name):
    caps = captures(name)
    assert len(caps) >= 5, "the test poses should be reachable"
    ious = [mask_iou(segment(c.rgb, c.depth, c.intr, c.T_world_cam, table_height=TABLE_Z), mask_from_ids(c))
            for c in caps]
    print(f"{name}: IoU per view {np.round(ious, 3).tolist()}")
    assert min(ious) >= 0.9, ious


def test_mask_from_ids_and_iou():
    seg = np.array([[-1, 3, 4], [7, 3, -1]])
    m = mask_from_ids(seg, [3, 4])
    assert m.tolist() == [[False, True, True], [False, True, False]]
    assert mask_iou(m, m) == 1.0 and mask_iou(m, ~m) == 0.0
    assert mask_iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 1.0
    with pytest.raises(ValueError, match="geom ids"):
        mask_from_ids(seg)


def test_plane_fit_ignores_pose_noise():
    """A synthetic table seen from a camera whose believed pose is 3 degrees off."""
    intr = Intrinsics(32, 32, 45.0)
    T_true = geo.look_at(np.array([0.3, 0.0, 0.7]), np.array([0.0, 0.0, 0.4]))
    d = camera_points(np.ones((32, 32)), intr)  # directions scaled to z-depth 1
    rays = d / np.linalg.norm(d, axis=-1, keepdims=True)
    dirs_w = rays @ T_true[:3, :3].T
    t = (0.4 - T_true[2, 3]) / dirs_w[..., 2]  # hit the plane z = 0.4
    zdepth = t * np.abs(rays[..., 2])
    T_believed = T_true.copy()
    T_believed[:3, :3] = T_true[:3, :3] @ geo.random_rotation_perturbation(np.random.default_rng(0), 3.0)
    P = camera_points(zdepth, intr)
    plane = fit_table_plane(P, T_believed, 0.40, np.ones((32, 32), bool))
    assert np.abs(plane.height(P)).max() < 1e-6


def test_segment_rejects_bad_shapes():
    intr = Intrinsics(8, 8, 45.0)
    with pytest.raises(ValueError, match="depth"):
        segment(np.zeros((8, 8, 3), np.uint8), np.ones((4, 4)), intr, np.eye(4))
    with pytest.raises(ValueError, match="NaN"):
        segment(np.zeros((8, 8, 3), np.uint8), np.ones((8, 8)), intr, np.full((4, 4), np.nan))
