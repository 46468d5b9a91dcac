"""Flip: the Cheez-It box is turned over and rests on its former top; grasp validation."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from actnerf_lite import geometry as geo  # noqa: E402
from actnerf_lite.sim.flip import Grasp, default_grasp  # noqa: E402
from actnerf_lite.sim.truth import Truth  # noqa: E402
from actnerf_lite.sim.workcell import Workcell  # noqa: E402


@pytest.fixture(scope="module")
def wc():
    w = Workcell("cheezit", seed=0, image_size=32)
    yield w
    w.close()


def test_flip_turns_the_cheezit_over(wc):
    wc.reset(yaw_deg=8.0, offset_xy=(0.005, -0.004))
    truth = Truth(wc)
    before = truth.object_pose()
    believed = wc.believed_object_pose
    assert truth.object_up_axis()[2] > 0.99
    res = wc.flip()
    assert res.success, res.reason
    up = truth.object_up_axis()
    assert up[2] < -0.97  # the up-axis points down now
    after = truth.object_pose()
    assert abs(after[2, 3] - before[2, 3]) < 0.01  # resting on its former top face (box: same height)
    assert np.linalg.norm(after[:2, 3] - before[:2, 3]) < 0.03  # put back where it was
    rot, pos = geo.pose_error(res.T_world_obj_intended, after)
    assert rot == pytest.approx(res.rot_err_deg) and rot < 5.0 and pos < 0.01
    assert res.seconds_sim > 5.0 and res.seconds_wall > 0.0 and res.arm in ("left", "right")
    np.testing.assert_allclose(wc.believed_object_pose, believed)  # only pose recovery updates it
    assert np.linalg.norm(truth.object_velocity()) < 0.05


def test_default_grasp_is_lateral_and_fits_the_gripper(wc):
    g = default_grasp(wc.obj)
    assert abs(g.closing_axis_obj[2]) < 1e-9 and g.width_m < 0.08
    assert g.width_m == pytest.approx(min(wc.obj.extents[:2]))


def test_bad_grasps_fail_clearly(wc):
    with pytest.raises(ValueError, match="horizontal"):
        Grasp((0, 0, 0), (0, 0, 1), 0.05)
    with pytest.raises(ValueError, match="NaN"):
        Grasp((np.nan, 0, 0), (1, 0, 0), 0.05)
    wc.reset()
    before = Truth(wc).object_pose()
    too_wide = Grasp((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), float(wc.obj.extents[1]))  # across 16 cm
    res = wc.flip(too_wide)
    assert not res.success and "gripper opening" in res.reason and res.seconds_sim == 0.0
    np.testing.assert_allclose(Truth(wc).object_pose(), before)  # nothing moved


def test_second_flip_after_pose_recovery_turns_it_back():
    w = Workcell("rubiks", seed=1, image_size=32)
    truth = Truth(w)
    assert w.flip().success
    assert truth.object_up_axis()[2] < -0.97
    w.set_believed_object_pose(truth.object_pose())  # stands in for pose recovery
    res = w.flip()
    assert res.success, res.reason
    assert truth.object_up_axis()[2] > 0.97
    w.close()
