"""Placing the object on any face (``Workcell.place_object``) and the grasp-lift-hold primitive
(``Workcell.lift``), checked against the simulator's truth and closed forms; nothing moves when no
plan exists."""
from __future__ import annotations

import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite.perception.grasps import Grasp
from actnerf_lite.robot.flip import LIFT_M, default_grasp
from actnerf_lite.robot.placement import RESTING_FACES, resting_face, resting_pose
from actnerf_lite.robot.truth import Truth
from actnerf_lite.robot.workcell import Workcell


@pytest.fixture(scope="module")
def wc():
    w = Workcell("spam", seed=0, image_size=16)
    yield w
    w.close()


@pytest.mark.parametrize("face", ["upright", "upside_down", "side_+x", "side_-y"])
def test_place_object_rests_on_the_asked_face(wc, face):
    wc.reset()
    believed = wc.believed_object_pose
    T = resting_pose(wc.obj, face, yaw_deg=37.0, offset_xy=(0.03, -0.02), layout=wc.layout)
    rest = wc.place_object(T)
    truth = Truth(wc).object_pose()
    np.testing.assert_allclose(rest, truth, atol=1e-9)  # the returned pose is the simulator's
    down_obj = truth[:3, :3].T @ np.array([0.0, 0.0, -1.0])  # the world's down in the object frame
    assert down_obj @ np.asarray(RESTING_FACES[face][1]) > 0.99
    assert resting_face(truth) == face
    low = (np.asarray(wc.obj.mesh.vertices) @ truth[:3, :3].T + truth[:3, 3])[:, 2].min()
    assert abs(low - wc.layout.table_top_z) < 0.003  # lying on the table top
    assert np.linalg.norm(truth[:2, 3] - [0.03, -0.02]) < 0.01  # where it was put
    assert np.linalg.norm(Truth(wc).object_velocity()) < 0.05  # at rest
    np.testing.assert_array_equal(wc.believed_object_pose, believed)  # the robot was not told
    assert resting_face(wc.place_object(T, set_belief=True)) == face
    np.testing.assert_allclose(wc.believed_object_pose, Truth(wc).object_pose(), atol=1e-9)


def test_place_object_refuses_bad_poses(wc):
    wc.reset()
    T = resting_pose(wc.obj, "upright", layout=wc.layout)
    inside = T.copy()
    inside[2, 3] -= 0.03
    with pytest.raises(ValueError, match="into the table"):
        wc.place_object(inside)
    off = T.copy()
    off[0, 3] += 5.0
    with pytest.raises(ValueError, match="edge"):
        wc.place_object(off)
    with pytest.raises(ValueError, match="unknown resting face"):
        resting_pose(wc.obj, "edge")


def test_lift_lifts_holds_and_puts_back_a_box(wc, monkeypatch):
    wc.reset()
    rest = wc.place_object(resting_pose(wc.obj, "side_+x", yaw_deg=20.0, layout=wc.layout), set_belief=True)
    truth = Truth(wc)
    rises, step = [], wc.step

    def recording_step(seconds: float):  # the hold steps the simulation through wc.step
        step(seconds)
        rises.append((seconds, truth.object_pose()[2, 3] - rest[2, 3]))

    monkeypatch.setattr(wc, "step", recording_step)
    grasp = default_grasp(wc.obj, wc.believed_object_pose)
    assert abs((rest[:3, :3] @ grasp.closing_axis_obj)[2]) < 1e-6  # horizontal in the world
    res = wc.lift(grasp, hold_s=1.0)
    monkeypatch.undo()
    assert res.ok, res.reason
    assert res.reason == "ok" and res.put_back and res.held_s == pytest.approx(1.0)
    held = [r for s, r in rises if s < 0.2]  # the hold's 0.1 s checks (the settle after is 0.5 s)
    assert sum(s for s, _ in rises if s < 0.2) == pytest.approx(1.0)
    assert min(held) > 0.5 * LIFT_M and max(held) < LIFT_M + 0.02  # up, by the lift height, all along
    after = truth.object_pose()
    rot, pos = geo.pose_error(rest, after)
    assert rot < 5.0 and pos < 0.01, (rot, pos)  # put back where it was
    assert resting_face(after) == "side_+x"


def test_lift_out_of_reach_or_too_wide_fails_clearly_and_nothing_moves(wc):
    wc.reset()
    qpos = wc.data.qpos.copy()
    far = wc.believed_object_pose
    far[0, 3] += 2.0  # the robot believes the object is 2 m away: beyond both arms
    wc.set_believed_object_pose(far)
    res = wc.lift(hold_s=2.0)
    assert not res.ok and res.reason.startswith("no collision-free plan") and "reach" in res.reason
    assert res.seconds_sim == 0.0 and res.lift_m == 0.0
    np.testing.assert_array_equal(wc.data.qpos, qpos)  # nothing moved: arms, fingers, object
    wc.reset()
    too_wide = Grasp((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), float(wc.obj.extents[0]))  # 10 cm across
    res = wc.lift(too_wide)
    assert not res.ok and "gripper opening" in res.reason
    tilted = Grasp((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.05, up_obj=(1.0, 0.0, 0.0))  # closes along z
    assert "horizontal" in wc.lift(tilted).reason  # meant for the object on its side; it stands upright
    with pytest.raises(ValueError, match="hold_s"):
        wc.lift(hold_s=float("nan"))


def test_where_the_touch_guard_is_on_the_plan_keeps_the_arm_beyond_it():
    """Cheez-It upside down, a grasp a learned model once scored best (grasp success rate, seed 1): its lift
    plan slid the hand in with link 4 within the guard's 5 mm of the box, and the guard stopped the arm.
    While the guard is on (sliding in, letting go), only the fingers may come that close in a plan."""
    w = Workcell("cheezit", seed=0, image_size=16)
    try:
        T = resting_pose(w.obj, "upside_down", yaw_deg=350.915, offset_xy=(-0.0037, -0.0112), layout=w.layout)
        w.place_object(T, set_belief=True)
        grasp = Grasp(np.array([0.00043, 0.05333, -0.01027]), np.array([1.0, 0.0, 0.0]), 0.0604,
                      up_obj=np.array([0.0, 0.0, -1.0]))
        lift = w.lift(grasp, hold_s=0.5)
        assert lift.ok, lift.reason
    finally:
        w.close()
