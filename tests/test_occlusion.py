"""Occlusion-safe learning: unknown pixels, captures set aside, the collapse guard, and no image fused
through a pose the loop does not trust."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from actnerf_lite import geometry as geo
from actnerf_lite.active import reorientation
from actnerf_lite.active.loop import ActiveLearningLoop
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import LoopConfig
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.ensemble import carve_occupancy
from actnerf_lite.perception.occlusion import hidden_share, unknown_pixels

INTR = Intrinsics(16, 16, 45.0)
H = 0.05  # the cube [-h, h]^3


def _camera_on_z(distance: float) -> np.ndarray:
    """A camera on the +z axis looking at the origin (down -z)."""
    return geo.look_at(np.array([[0.0, 0.0, distance]]), np.zeros(3))[0]


def test_a_robot_in_front_of_the_cube_is_unknown_behind_it_is_background():
    T = _camera_on_z(0.3)  # the cube spans z-depths 0.25 .. 0.35 on the axis
    robot = np.zeros((16, 16), bool)
    robot[6:10, 6:10] = True
    near = np.full((16, 16), 0.2, np.float32)  # 10 cm in front of the cube
    far = np.full((16, 16), 0.5, np.float32)  # 15 cm behind it
    assert (unknown_pixels(robot, near, T, INTR, H) == robot).all()
    assert not unknown_pixels(robot, far, T, INTR, H).any()
    # inside the cube (in front of its far face): part of the cube is hidden, so unknown
    assert unknown_pixels(robot, np.full((16, 16), 0.3, np.float32), T, INTR, H)[8, 8]
    # a robot pixel whose ray misses the cube says nothing about the object: not unknown
    corner = np.zeros((16, 16), bool)
    corner[0, 0] = True
    assert not unknown_pixels(corner, near, geo.look_at(np.array([[0.0, 0.0, 0.12]]), np.zeros(3))[0],
                              Intrinsics(16, 16, 120.0), H)[0, 0]


def test_hidden_share_counts_the_silhouette_behind_the_robot():
    sil = np.zeros((4, 4), bool)
    sil[:2] = True  # 8 pixels
    unknown = np.zeros((4, 4), bool)
    unknown[0, :2] = True  # 2 of them
    unknown[3, 3] = True  # outside the silhouette
    assert hidden_share(unknown, sil) == 0.25
    assert hidden_share(unknown, np.zeros((4, 4), bool)) == 0.0


def _view_dataset(known: np.ndarray | None, votes: int) -> ViewDataset:
    ds = ViewDataset()
    for k in range(votes):  # the same view, e.g. a chosen capture and its perturbed twin
        mask = np.zeros((16, 16), bool)  # the segmenter saw no object at all (an arm hid it)
        ds.add(np.zeros((16, 16, 3), np.float32), mask, _camera_on_z(0.3 + 0.001 * k), INTR, known=known)
    return ds


def test_unknown_pixels_carve_nothing_and_give_no_rays():
    centre = torch.zeros(1, 3)
    # two views that see the object's centre as background carve it ...
    assert not carve_occupancy(centre, _view_dataset(None, 2), min_votes=2)[0]
    # ... unless those pixels are unknown (an arm stood in front of the object)
    known = np.ones((16, 16), bool)
    known[4:12, 4:12] = False
    assert carve_occupancy(centre, _view_dataset(known, 2), min_votes=2)[0]
    pool = _view_dataset(known, 1).ray_pool(H)
    full = _view_dataset(None, 1).ray_pool(H)
    assert len(pool) == len(full) - 64  # the 8 x 8 unknown pixels all pass through the cube


def _occluded_run(tmp_path, name: str, iterations: int = 3):
    """A run whose captures, from iteration 2 on, have the other arm between camera and box."""
    from actnerf_lite.robot.trials import occluding_captures

    cfg = replace(LoopConfig(), object="cheezit", flip=False, iterations=iterations, eval_every=1, seed=0)
    loop = ActiveLearningLoop(cfg, tmp_path / name)
    try:
        with occluding_captures(loop.wc, lambda: loop.iteration + 1 >= 2):
            loop.run()
    finally:
        loop.close()
    return loop.records


def test_captures_behind_the_other_arm_no_longer_lower_validation_psnr(tmp_path):
    """From iteration 2 on, every capture is taken with the other arm between the camera and the
    box. The loop sets those captures aside (the record says so, with the hidden share), fuses none
    of them, and its validation PSNR never falls more than 1 dB below its value before the occluder
    came (``benchmarks/ablations/occlusion_fixture.py`` measures the same at full size, with and without the
    handling)."""
    occluded = _occluded_run(tmp_path, "occluded")
    aside = [a for r in occluded for a in r.get("set_aside", [])]
    assert aside and all(a["reason"] == "occluded" and a["hidden_share"] > 0.15 for a in aside)
    assert all(r["views"] == occluded[1]["views"] for r in occluded[2:]), "no occluded capture was fused"
    assert all("none of" in r["note"] for r in occluded[2:]), "each occluded iteration says why it took no view"
    before = occluded[1]["psnr"]["psnr"]
    assert all(r["psnr"]["psnr"] > before - 1.0 for r in occluded[2:]), [r["psnr"] for r in occluded]


def _the_default_grasp(wc, learner, config):
    from actnerf_lite.robot.flip import default_grasp, intended_flip_pose

    grasp = default_grasp(wc.obj, wc.believed_object_pose)
    pose = intended_flip_pose(grasp, wc.believed_object_pose, wc.obj, wc.layout)
    return grasp, pose, {"flip_possible": True, "score": float("nan"), "threshold": float("nan")}


def test_a_flip_that_turns_the_object_part_way_never_lowers_validation_psnr(tmp_path, monkeypatch):
    """The flip turns the box only a quarter turn, onto its side (neither the pose it intended nor
    the one before). No image may be fused through a pose the loop does not trust: the validation
    PSNR after the flip never falls below its value before it, and the record says what was done."""
    from actnerf_lite.robot.flip import FlipResult, intended_flip_pose
    from actnerf_lite.robot.workcell import Workcell

    def quarter_turn(self, grasp=None):
        T_intended = intended_flip_pose(grasp, self.believed_object_pose, self.obj, self.layout)
        T = self.believed_object_pose
        R = T[:3, :3] @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # a quarter turn about its x axis
        low = float((np.asarray(self.obj.mesh.vertices) @ R.T)[:, 2].min())
        self.place_object(geo.make_pose(R, (T[0, 3], T[1, 3], self.layout.table_top_z + 0.002 - low)))
        return FlipResult(False, "not turned over: the up-axis is 90 deg from the flipped direction", T_intended,
                          "left", 0.1, 2.0)

    monkeypatch.setattr(reorientation, "grasp_check", _the_default_grasp)
    monkeypatch.setattr(Workcell, "flip", quarter_turn)
    cfg = replace(LoopConfig(), object="cheezit", policy="random", flip=True, iterations=3, eval_every=1,
                  min_views_before_flip=0)
    loop = ActiveLearningLoop(cfg, tmp_path / "q")
    try:
        loop.run()
    finally:
        loop.close()
    recs = loop.records
    flip_at = next(r["iteration"] for r in recs if "flip" in r)
    flip = recs[flip_at]["flip"]
    assert flip["executed"] and not flip["ok"]
    before = recs[flip_at - 1]["psnr"]["psnr"]
    for r in recs[flip_at:]:
        assert r["psnr"]["psnr"] >= before - 0.05, (flip, before, r["psnr"])
    if flip["recovery_trusted"]:  # the search found the side it rests on: the belief is right
        assert flip["true_rot_err_deg"] < 5.0, flip
    else:  # nothing was fused: the run stopped at the flip, and says so
        assert recs[-1]["stopped"] == "pose_untrusted" and recs[-1]["iteration"] == flip_at
        assert recs[-1]["views"] == recs[flip_at - 1]["views"]
    assert "pose_action" in flip or flip["recovery_trusted"]


def test_the_collapse_guard_rolls_back_an_iteration_that_wrecks_the_model(tmp_path):
    """Iteration 2's captures come back with an empty mask, as from a segmenter that missed the
    object (or an occluder nothing labelled): two such views carve the box away. Training on them
    wrecks the guard views; the loop warns, rolls back, sets the two captures aside and keeps
    learning without them."""
    from actnerf_lite.active import guard
    from actnerf_lite.robot.workcell import Capture

    cfg = replace(LoopConfig(), object="cheezit", policy="random", flip=False, iterations=3, eval_every=1,
                  masks="sim")
    loop = ActiveLearningLoop(cfg, tmp_path / "g")
    original = loop.wc.capture

    def noisy(arm=None):
        cap = original(arm)
        if loop.iteration + 1 != 2:
            return cap
        return Capture(cap.rgb, cap.depth, cap.seg, np.zeros_like(cap.object_mask), cap.T_world_cam, cap.intr,
                       cap.arm)

    loop.wc.capture = noisy
    try:
        loop.run()
    finally:
        loop.close()
    recs = loop.records
    bad = recs[2]
    assert "collapse guard" in bad["warning"], bad.get("guard")
    assert [a["reason"] for a in bad["set_aside"]] == ["collapse"] * cfg.views_per_iteration
    assert bad["views"] == recs[1]["views"], "the wrecking captures are out of the training set"
    drop = guard.GUARD_DROP_DB
    assert bad["guard"]["rolled_back_from"] < recs[1]["guard"]["psnr"] - drop <= bad["guard"]["psnr"]
    assert recs[3]["views"] == recs[1]["views"] + cfg.views_per_iteration  # learning goes on
    aside = (tmp_path / "g" / "captures" / "set_aside.jsonl").read_text().splitlines()
    assert len(aside) == cfg.views_per_iteration
