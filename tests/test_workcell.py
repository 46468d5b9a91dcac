"""The workcell: IK, reachability, Move/Capture, capture noise, segmentation, input errors."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
import mujoco  # noqa: E402
import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite.sim.arms import HOME, site_pose
from actnerf_lite.sim.truth import Truth
from actnerf_lite.sim.workcell import SIGMA_POS_M, SIGMA_ROT_DEG, Workcell, apply_pose_noise, sample_pose_noise


@pytest.fixture(scope="module")
def wc():
    w = Workcell("cheezit", seed=0, image_size=64)
    yield w
    w.close()


def view(wc: Workcell, offset) -> np.ndarray:
    c = wc.believed_object_pose[:3, 3]
    return geo.look_at(c + np.asarray(offset, float), c)


def fk_full_model(wc: Workcell, arm: str, q: np.ndarray) -> np.ndarray:
    """Camera pose of joint angles ``q`` computed independently in the full workcell model."""
    d = mujoco.MjData(wc.model)
    d.qpos[:] = wc.data.qpos
    d.qpos[wc.arms[arm].qpos] = q
    mujoco.mj_kinematics(wc.model, d)
    return site_pose(d, wc.arms[arm].site)


def test_ik_reaches_a_known_reachable_pose(wc):
    q_known = HOME + np.array([0.1, 0.5, 0.0, 0.4, 0.0, 0.3, 0.0])  # leaning toward the object
    T = fk_full_model(wc, "left", q_known)
    for roll_free in (True, False):
        res = wc.solve_ik("left", T, roll_free=roll_free)
        assert res.ok, res.reason
        T_got = fk_full_model(wc, "left", res.q)
        rot, pos = geo.pose_error(T_got, T)
        assert pos < 0.005
        gaze = geo.angle_between_deg(-T_got[:3, 2], -T[:3, 2])
        assert gaze < 2.0
        if not roll_free:
            assert rot < 2.0


def test_unreachable_pose_is_reported_not_raised(wc):
    T = view(wc, (0.0, 0.9, 0.5))  # 1 m from either base
    res = wc.solve_ik("right", T)
    assert not res.ok and "out of reach" in res.reason and res.pos_err_m > 0.005
    before = wc.data.qpos.copy()
    mr = wc.move(T)
    assert not mr.ok and mr.T_world_cam is None and mr.reason
    np.testing.assert_array_equal(wc.data.qpos, before)  # the robot did not move
    assert not wc.reachable(T[None])[0]


@pytest.mark.parametrize("call", ["solve_ik", "move"])
def test_bad_inputs_raise_clear_errors(wc, call):
    fn = (lambda T, arm="left": wc.solve_ik(arm, T)) if call == "solve_ik" else (lambda T, arm="left": wc.move(T, arm))
    good = view(wc, (-0.22, 0.0, 0.22))
    with pytest.raises(ValueError, match="unknown arm"):
        fn(good, arm="middle")
    bad = good.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fn(bad)
    inside = good.copy()
    inside[:3, 3] = (0.1, 0.1, 0.3)  # inside the table
    with pytest.raises(ValueError, match="table"):
        fn(inside)
    with pytest.raises(ValueError, match="NaN"):
        wc.reachable(bad[None])
    with pytest.raises(ValueError, match="unknown arm"):
        wc.reachable(good[None], arm="middle")


def test_capture_noise_statistics():
    n = 20000
    noise = sample_pose_noise(np.random.default_rng(1), n)
    t_std = noise[:, :3, 3].std(axis=0)
    rv = np.degrees(geo.Rotation.from_matrix(noise[:, :3, :3]).as_rotvec())
    np.testing.assert_allclose(t_std, SIGMA_POS_M, rtol=0.05)
    np.testing.assert_allclose(rv.std(axis=0), SIGMA_ROT_DEG, rtol=0.05)
    assert np.all(np.abs(noise[:, :3, 3].mean(axis=0)) < 3 * SIGMA_POS_M / np.sqrt(n))
    T = geo.look_at((0.3, 0, 0.6), (0, 0, 0.5))
    noisy = apply_pose_noise(np.broadcast_to(T, (n, 4, 4)), noise)
    err = np.linalg.norm(noisy[:, :3, 3] - T[:3, 3], axis=1)
    np.testing.assert_allclose(np.sqrt(np.mean(err**2)), SIGMA_POS_M * np.sqrt(3), rtol=0.05)
    ang = np.array([geo.pose_error(T, Tn)[0] for Tn in noisy[:2000]])
    np.testing.assert_allclose(np.sqrt(np.mean(ang**2)), SIGMA_ROT_DEG * np.sqrt(3), rtol=0.1)


def test_move_capture_returns_believed_pose_and_noisy_image(wc):
    truth = Truth(wc)
    T = view(wc, (-0.22, 0.05, 0.22))
    mr = wc.move(T)
    assert mr.ok, mr.reason
    assert mr.arm == "left"  # the arm on the pose's side is the cheaper one
    gaze = geo.angle_between_deg(-mr.T_world_cam[:3, 2], -T[:3, 2])
    assert np.linalg.norm(mr.T_world_cam[:3, 3] - T[:3, 3]) < 0.005 and gaze < 2.0
    cap = wc.capture(noise=True)
    assert cap.rgb.shape == (64, 64, 3) and cap.rgb.dtype == np.uint8
    assert cap.depth.dtype == np.float32 and cap.seg.dtype == np.int32 and cap.object_mask.dtype == bool
    np.testing.assert_allclose(cap.T_world_cam, wc.camera_pose("left"))
    achieved = truth.achieved_camera_pose("left")
    assert np.linalg.norm(achieved[:3, 3] - cap.T_world_cam[:3, 3]) < 0.01  # servos track the command
    true_cam = truth.last_camera_pose("left")
    assert not np.allclose(true_cam, achieved)  # the image came from the perturbed pose
    assert 0.02 < cap.object_mask.mean() < 0.9
    other = [a for a in ("left", "right") if a != mr.arm][0]
    np.testing.assert_allclose(wc.commanded_q(other)[0], 1.5)  # idle arm parked


def test_segmentation_marks_exactly_the_object(wc):
    wc.move(view(wc, (0.25, -0.1, 0.2)))
    cap = wc.capture(noise=False)
    T = Truth(wc).last_camera_pose(cap.arm)
    qa = wc._obj_qpos
    saved = wc.data.qpos.copy()
    try:  # render the same view with the object taken away: the pixels that change are the object's
        wc.data.qpos[qa:qa + 3] = (0.0, 0.0, -10.0)
        mujoco.mj_kinematics(wc.model, wc.data)
        empty = wc.renderer.render(wc.data, T, cap.intr.fovy_deg)
    finally:
        wc.data.qpos[:] = saved
        mujoco.mj_forward(wc.model, wc.data)
    changed = np.abs(empty.depth - cap.depth) > 1e-4
    assert cap.object_mask.sum() > 50
    assert np.array_equal(changed, cap.object_mask)
    assert set(np.unique(cap.seg[cap.object_mask])) <= set(Truth(wc).object_geom_ids().tolist())


def test_reachability_map_agrees_with_ik(wc):
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(3)
    eyes = geo.sample_shell(40, 0.28, 0.45, rng, min_elev_deg=5, max_elev_deg=89, center=c)
    poses = geo.look_at(eyes, c)
    fast = wc.reachable(poses, budget_s=0.0)  # map only
    exact = np.array([any(wc.solve_ik(a, T).ok for a in ("left", "right")) for T in poses])
    assert np.mean(fast == exact) >= 0.85
    assert 0.5 < exact.mean()
