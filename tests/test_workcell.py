"""The workcell: IK, reachability, Move/Capture (the pose reached), pose noise, segmentation,
state save/restore, input errors."""
from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite.robot.arms import HOME, PARK, site_pose
from actnerf_lite.robot.capture import SIGMA_POS_M, SIGMA_ROT_DEG, apply_pose_noise, sample_pose_noise
from actnerf_lite.robot.truth import Truth
from actnerf_lite.robot.workcell import Workcell


@pytest.fixture(scope="module")
def wc():
    w = Workcell("cheezit", seed=0, image_size=64)
    yield w
    w.close()


def view(wc: Workcell, offset) -> np.ndarray:
    c = wc.believed_object_pose[:3, 3]
    return geo.look_at(c + np.asarray(offset, float), c)


def fk_full_model(wc: Workcell, arm: str, q: np.ndarray, qpos: np.ndarray | None = None) -> np.ndarray:
    """Camera pose of joint angles ``q`` computed independently in the full workcell model."""
    d = mujoco.MjData(wc.model)
    d.qpos[:] = wc.data.qpos if qpos is None else qpos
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


def test_ik_does_not_depend_on_what_was_solved_before(wc):
    T = view(wc, (-0.25, 0.1, 0.2))
    fresh = Workcell("cheezit", seed=5, image_size=16)  # another workcell: no solve before this one
    first = fresh.solve_ik("left", T).q
    fresh.close()
    for other in (view(wc, (-0.1, -0.3, 0.3)), view(wc, (0.05, 0.3, 0.15))):  # unrelated solves in between
        wc.solve_ik("left", other)
        wc.ik.site_ik("left", "grasp").solve(other, HOME, roll_free=False)
        np.testing.assert_array_equal(wc.solve_ik("left", T).q, first)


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
    with pytest.raises(ValueError, match="max_ik"):
        wc.reachable(good[None], max_ik=-1)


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


def test_capture_returns_the_pose_reached_and_its_image(wc):
    T = view(wc, (-0.22, 0.05, 0.22))
    mr = wc.move(T)
    assert mr.ok, mr.reason
    assert mr.arm == "left"  # the arm on the pose's side is the cheaper one
    gaze = geo.angle_between_deg(-mr.T_world_cam[:3, 2], -T[:3, 2])
    assert np.linalg.norm(mr.T_world_cam[:3, 3] - T[:3, 3]) < 0.01 and gaze < 2.0
    cap = wc.capture()
    assert cap.rgb.shape == (64, 64, 3) and cap.rgb.dtype == np.uint8
    assert cap.depth.dtype == np.float32 and cap.seg.dtype == np.int32 and cap.object_mask.dtype == bool
    # independent source: forward kinematics of the measured joints in a separate MjData
    q_measured = wc.data.qpos[wc.arms["left"].qpos].copy()
    rot, pos = geo.pose_error(cap.T_world_cam, fk_full_model(wc, "left", q_measured))
    assert rot < 1e-6 and pos < 1e-9
    rot, pos = geo.pose_error(mr.T_world_cam, cap.T_world_cam)
    assert rot < 1e-6 and pos < 1e-9  # nothing moved between the move's end and the capture
    # the image is the one of that pose: re-rendered from the returned pose it is the same
    again = wc.renderer.render(wc.data, cap.T_world_cam, cap.intr.fovy_deg)
    np.testing.assert_array_equal(again.rgb, cap.rgb)
    # ... and the pose reached is not the commanded one (the servos lag a little)
    rot, pos = geo.pose_error(wc.camera_pose("left"), cap.T_world_cam)
    assert pos < 0.01 and rot < 2.0
    assert 0.02 < cap.object_mask.mean() < 0.9
    np.testing.assert_allclose(wc.commanded_q("right"), PARK)  # idle arm parked


def test_pose_noise_renders_from_a_perturbed_pose_and_returns_the_reached_one():
    w = Workcell("cheezit", seed=3, image_size=48, pose_noise=True)
    try:
        mr = w.move(view(w, (-0.22, 0.05, 0.22)))
        assert mr.ok, mr.reason
        shifts = []
        for _ in range(3):
            cap = w.capture()
            reached = fk_full_model(w, cap.arm, w.data.qpos[w.arms[cap.arm].qpos])
            rot, pos = geo.pose_error(cap.T_world_cam, reached)
            assert rot < 1e-6 and pos < 1e-9  # the unperturbed pose is returned
            rendered_from = Truth(w).last_camera_pose(cap.arm)
            assert not np.array_equal(w.renderer.render(w.data, cap.T_world_cam, 45.0).rgb, cap.rgb)
            np.testing.assert_array_equal(w.renderer.render(w.data, rendered_from, 45.0).rgb, cap.rgb)
            shifts.append(geo.pose_error(rendered_from, cap.T_world_cam))
        rot, pos = np.array(shifts).T
        assert np.all(pos < 6 * SIGMA_POS_M) and np.all(rot < 6 * SIGMA_ROT_DEG) and np.all(rot > 0.05)
    finally:
        w.close()


def test_segmentation_marks_exactly_the_object(wc):
    wc.move(view(wc, (0.25, -0.1, 0.2)))
    cap = wc.capture()
    T = Truth(wc).last_camera_pose(cap.arm)
    qa = wc.model.jnt_qposadr[wc.model.body_jntadr[wc.object_body]]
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
    fast = wc.reachable(poses, max_ik=0)  # map only
    exact = np.array([any(wc.solve_ik(a, T).ok for a in ("left", "right")) for T in poses])
    assert np.mean(fast == exact) >= 0.85
    assert 0.5 < exact.mean()


def test_reachable_spends_an_ik_count_budget_deterministically(wc):
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(11)
    poses = geo.look_at(geo.sample_shell(120, 0.25, 0.5, rng, center=c), c)
    map_only = wc.reachable(poses, max_ik=0)
    everything = wc.reachable(poses, max_ik=10_000)
    assert np.sum(everything != map_only) > 0  # IK settles some doubtful poses differently from the map
    for k in (1, 4):
        assert np.sum(wc.reachable(poses, max_ik=k) != map_only) <= k  # at most k poses were solved
    budget = wc.reachable(poses, max_ik=4)
    wc.move(view(wc, (0.2, 0.2, 0.2)))  # the arms' state must not matter
    np.testing.assert_array_equal(wc.reachable(poses, max_ik=4), budget)
    exact = np.array([wc.layout.above_table(T[None, :3, 3])[0] and any(wc.solve_ik(a, T).ok for a in ("left", "right"))
                      for T in poses])
    assert np.mean(everything == exact) >= np.mean(map_only == exact)


def _walk_is_plain(x) -> bool:
    if isinstance(x, dict):
        return all(isinstance(k, str) and _walk_is_plain(v) for k, v in x.items())
    if isinstance(x, (list, tuple)):
        return all(_walk_is_plain(v) for v in x)
    return isinstance(x, (np.ndarray, str, int, float, bool)) or x is None


def test_state_restore_continues_bit_identically():
    w = Workcell("rubiks", seed=2, image_size=32, pose_noise=True)  # pose noise: the RNG is part of the state
    try:
        assert w.move(view(w, (-0.25, 0.05, 0.2))).ok
        state = w.get_state()
        assert _walk_is_plain(state)
        json.dumps({k: v for k, v in state.items() if not isinstance(v, np.ndarray)}, default=lambda a: a.tolist())

        def episode():
            out = []
            for offset in ((0.25, -0.1, 0.2), (-0.1, 0.3, 0.25)):
                mr = w.move(view(w, offset))
                cap = w.capture()
                out.append((mr.ok, mr.T_world_cam, cap.rgb, cap.depth, cap.T_world_cam, w.data.qpos.copy()))
            return out

        first = episode()
        w.set_state(state)
        second = episode()
        for a, b in zip(first, second):
            assert a[0] and b[0]
            for x, y in zip(a[1:], b[1:]):
                np.testing.assert_array_equal(x, y)
        other = Workcell("cheezit", seed=2, image_size=16)
        with pytest.raises(ValueError, match="object"):
            other.set_state(state)
        other.close()
    finally:
        w.close()


def test_reach_command_takes_a_method(capsys):
    from actnerf_lite.__main__ import main

    assert main(["workcell", "reach", "--method", "map", "--poses", "40", "--radius", "0.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["method"] == "map" and out["poses"] == 40
    assert out["share_either"] >= max(out["share_left"], out["share_right"]) > 0.3
    with pytest.raises(SystemExit):  # --fast means only the fast mode now
        main(["workcell", "reach", "--fast"])
