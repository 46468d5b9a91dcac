"""Flip: the object turns over about the hand's approach axis and rests where
``intended_flip_pose`` says (checked against closed forms and the simulator's truth); grasp
validation; nothing moves without a plan."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.constants import MAX_OPENING_M
from actnerf_lite.perception.grasps import Grasp
from actnerf_lite.robot.flip import FlipPlanner, default_grasp, intended_flip_pose
from actnerf_lite.robot.scene import Layout
from actnerf_lite.robot.truth import Truth
from actnerf_lite.robot.workcell import Workcell

#: 180 degrees about the object's own y / x axis, in the object frame.
TURN_Y = np.diag([-1.0, 1.0, -1.0])
TURN_X = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def wc():
    w = Workcell("cheezit", seed=0, image_size=32)
    yield w
    w.close()


def test_flip_turns_the_cheezit_over_about_the_hands_approach_axis(wc):
    """The default grasp closes across the box's narrow x side, so the hand's approach axis is the
    box's y axis: the flip turns the box 180 degrees about its y axis, in place. That is 180 deg
    of yaw away from a turn about its x axis (what a planner assuming 'flip about x' would model)."""
    wc.reset(yaw_deg=8.0, offset_xy=(0.005, -0.004))
    truth = Truth(wc)
    before = truth.object_pose()
    believed = wc.believed_object_pose
    assert truth.object_up_axis()[2] > 0.99
    res = wc.flip()
    assert res.ok, res.reason
    after = truth.object_pose()
    expected = geo.make_pose(before[:3, :3] @ TURN_Y, before[:3, 3])  # closed form, from the truth before
    rot, pos = geo.pose_error(expected, after)
    assert rot < 5.0 and pos < 0.01, (rot, pos)
    about_x = geo.make_pose(before[:3, :3] @ TURN_X, before[:3, 3])
    R_rel = about_x[:3, :3].T @ after[:3, :3]  # what separates the two: a half turn about the box's z
    rotvec = Rotation.from_matrix(R_rel).as_rotvec()
    assert np.degrees(np.linalg.norm(rotvec)) > 170 and abs(rotvec[2]) / np.linalg.norm(rotvec) > 0.99
    # the intended pose is the pure function's, and agrees with the closed form and the outcome
    grasp = default_grasp(wc.obj, believed)
    np.testing.assert_array_equal(res.T_world_obj_intended, intended_flip_pose(grasp, believed, wc.obj, wc.layout))
    rot_i, pos_i = geo.pose_error(expected, res.T_world_obj_intended)
    assert rot_i < 0.5 and pos_i < 0.002
    rot, pos = geo.pose_error(res.T_world_obj_intended, after)
    assert rot == pytest.approx(res.rot_err_deg) and rot < 5.0 and pos < 0.01
    assert res.seconds_sim > 5.0 and res.arm in ("left", "right")  # the simulated flip takes seconds
    np.testing.assert_allclose(wc.believed_object_pose, believed)  # only pose recovery updates it
    assert np.linalg.norm(truth.object_velocity()) < 0.05


def test_intended_flip_pose_in_closed_form():
    box = SimpleNamespace(extents=np.array([0.06, 0.16, 0.20]))
    T = geo.make_pose(Rotation.from_euler("z", 30, degrees=True).as_matrix(), (0.01, -0.02, 0.50))
    across_x = Grasp((0.0, 0.05, 0.0), (1.0, 0.0, 0.0), 0.06)
    across_y = Grasp((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.16)
    out = intended_flip_pose(across_x, T, box)
    np.testing.assert_allclose(out[:3, :3], T[:3, :3] @ TURN_Y, atol=1e-12)  # about the approach axis
    np.testing.assert_allclose(out[:3, 3], T[:3, 3], atol=1e-12)  # grasped on the axis: in place
    np.testing.assert_allclose(intended_flip_pose(across_y, T, box)[:3, :3], T[:3, :3] @ TURN_X, atol=1e-12)
    # grasped high: turned about a raised axis, then put down on the table, centre at half height
    high = Grasp((0.0, 0.0, 0.06), (1.0, 0.0, 0.0), 0.06)
    raised = T.copy()
    raised[2, 3] = 0.7  # held in the air: still put down on the table
    out = intended_flip_pose(high, raised, box, Layout(table_top_z=0.45))
    np.testing.assert_allclose(out[:3, 3], [0.01, -0.02, 0.45 + 0.10], atol=1e-12)
    np.testing.assert_allclose(out[:3, :3], T[:3, :3] @ TURN_Y, atol=1e-12)


@pytest.mark.parametrize("name, closing, yaw", [("cheezit", None, -12.0), ("rubiks", (1.0, 0.0, 0.0), 0.0),
                                                ("rubiks", (0.0, 1.0, 0.0), 80.0)])
def test_executed_flips_end_at_the_intended_pose(name, closing, yaw):
    w = Workcell(name, seed=1, image_size=16)
    try:
        w.reset(yaw_deg=yaw)
        base = default_grasp(w.obj, w.believed_object_pose)
        grasp = base if closing is None else Grasp(base.center_obj * [0, 0, 1], closing,
                                                   float(np.dot(np.abs(closing), w.obj.extents)))
        intended = intended_flip_pose(grasp, w.believed_object_pose, w.obj, w.layout)
        res = w.flip(grasp)
        assert res.ok, res.reason
        np.testing.assert_array_equal(res.T_world_obj_intended, intended)
        rot, pos = geo.pose_error(intended, Truth(w).object_pose())  # the simulator's outcome
        assert rot < 5.0 and pos < 0.01, (rot, pos)
    finally:
        w.close()


def test_default_grasp_is_lateral_and_fits_the_gripper(wc):
    g = default_grasp(wc.obj)
    assert abs(g.closing_axis_obj[2]) < 1e-9 and g.width_m < MAX_OPENING_M
    assert g.width_m == pytest.approx(min(wc.obj.extents[:2]))


def test_bad_grasps_fail_clearly_and_nothing_moves(wc):
    with pytest.raises(ValueError, match="horizontal"):
        Grasp((0, 0, 0), (0, 0, 1), 0.05)
    with pytest.raises(ValueError, match="NaN"):
        Grasp((np.nan, 0, 0), (1, 0, 0), 0.05)
    wc.reset()
    qpos = wc.data.qpos.copy()
    too_wide = Grasp((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), float(wc.obj.extents[1]))  # across 16 cm
    plan = FlipPlanner(wc).plan(too_wide)
    assert not plan.ok and "gripper opening" in plan.reason and plan.T_world_obj_intended is not None
    res = wc.flip(too_wide)
    assert not res.ok and "gripper opening" in res.reason and res.seconds_sim == 0.0
    np.testing.assert_array_equal(wc.data.qpos, qpos)  # nothing moved: arms, fingers, object


def test_second_flip_after_pose_recovery_turns_it_back():
    w = Workcell("rubiks", seed=1, image_size=32)
    truth = Truth(w)
    assert w.flip().ok
    assert truth.object_up_axis()[2] < -0.97
    w.set_believed_object_pose(truth.object_pose())  # stands in for pose recovery
    res = w.flip()
    assert res.ok, res.reason
    assert truth.object_up_axis()[2] > 0.97
    w.close()
