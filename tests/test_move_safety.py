"""A move never disturbs the object: checked joint paths (parking included), the touch guard, and
seeded moves over the view shell measured on the simulator's truth."""
from __future__ import annotations

import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite.config import fast_or
from actnerf_lite.objects import OBJECT_NAMES
from actnerf_lite.robot.arms import PARK, sweep_radii
from actnerf_lite.robot.trials import move_trials
from actnerf_lite.robot.truth import Truth
from actnerf_lite.robot.workcell import Workcell

#: The disturbance a move may cause at most (the object's true pose before vs after).
MAX_SHIFT_MM, MAX_TURN_DEG = 1.0, 0.5


def shift(T0: np.ndarray, T1: np.ndarray) -> tuple[float, float]:
    rot, pos = geo.pose_error(T0, T1)
    return 1000 * pos, rot


def test_the_notebook_moves_leave_the_box_standing():
    """Notebook 07's sequence: the right arm's move parks the left arm first; its straight joint
    path back to the parked posture runs through the box (once knocked 20 cm away and 100 deg
    over), so the move must park it another way."""
    wc = Workcell("cheezit", seed=0, image_size=48)
    truth = Truth(wc)
    T0 = truth.object_pose()
    c = wc.believed_object_pose[:3, 3]
    for i, offset in enumerate([(-0.30, 0.10, 0.20), (-0.15, -0.30, 0.15), (0.30, 0.05, 0.25)]):
        if i == 2:
            straight = wc.paths.check_path("left", PARK[None])
            assert not straight.ok and "object" in straight.reason  # the path that knocked it over
        mr = wc.move(geo.look_at(c + np.asarray(offset), c))
        assert mr.ok, mr.reason
        assert mr.arm == ("left" if i < 2 else "right")
        mm, deg = shift(T0, truth.object_pose())
        assert mm < MAX_SHIFT_MM and deg < MAX_TURN_DEG, (offset, mm, deg)
    np.testing.assert_allclose(wc.commanded_q("left"), PARK)
    wc.close()


@pytest.mark.parametrize("name", fast_or(list(OBJECT_NAMES), ["cheezit", "mug", "basket"]))
def test_seeded_moves_over_the_view_shell_never_disturb_the_object(name):
    n = fast_or(100, 12)
    res = move_trials(name, moves=n, seed=7)
    assert res["max_object_shift_mm"] < MAX_SHIFT_MM and res["max_object_turn_deg"] < MAX_TURN_DEG, res
    assert res["ok_rate"] >= 0.75, [r["reason"] for r in res["per_move"] if not r["ok"]]
    assert res["arms_used"] == ["left", "right"]


def test_a_path_into_the_object_is_refused_with_the_reason():
    wc = Workcell("cheezit", seed=0, image_size=16)
    T_obj = wc.believed_object_pose
    T_in = geo.make_pose(geo.Rotation.from_euler("y", 90, degrees=True).as_matrix(), T_obj[:3, 3])
    q_in, pe, _ = wc.ik.site_ik("left", "grasp").solve(T_in, PARK, roll_free=False)  # the hand inside the box
    assert pe < 0.01
    assert "object" in wc.paths.clearance("left", q_in).reason and not wc.paths.clearance("left", q_in).ok
    before = wc.data.qpos.copy()
    path = wc.paths.plan_joint_path("left", q_in)
    assert not path.ok and "object" in path.reason
    into = wc.paths.check_path("left", q_in[None])
    assert not into.ok and "where the path ends" in into.reason  # refused at its end, without walking it
    # from a start inside the margins (an arm the guard stopped) the end is no reason by itself: staying put is allowed
    assert wc.paths.check_path("left", q_in[None], q_from=q_in).ok
    np.testing.assert_array_equal(wc.data.qpos, before)  # checking moved nothing
    # the same configuration with the object believed elsewhere is clear: the object was the reason
    far = T_obj.copy()
    far[1, 3] += 0.6
    assert wc.paths.clearance("left", q_in, T_obj=far).ok
    wc.close()


def _stop_an_arm_at_the_box(wc: Workcell, T0: np.ndarray):
    """With a wrong belief (the box believed 50 cm away) the planner sends an arm through the true
    box; the touch guard must stop it, leaving the box where it was. Returns that move."""
    truth, c = Truth(wc), T0[:3, 3]
    wrong = T0.copy()
    wrong[1, 3] += 0.5
    wc.set_believed_object_pose(wrong)
    for offset in [(0.12, 0.0, 0.08), (-0.12, 0.0, 0.08), (0.0, 0.12, 0.06), (0.0, -0.12, 0.06)]:
        mr = wc.move(geo.look_at(c + np.asarray(offset), c))
        mm, deg = shift(T0, truth.object_pose())
        assert mm < MAX_SHIFT_MM and deg < MAX_TURN_DEG, (offset, mr.reason, mm, deg)
        if not mr.ok and "touched the object" in mr.reason:
            return mr
    raise AssertionError("a move through the true box should have been stopped")


def test_the_guard_stops_an_arm_before_it_touches_the_object():
    """The touch guard stops the arm, the move fails with the reason, the box stays put; with the
    belief corrected, the stopped arm backs out and the next move works."""
    wc = Workcell("cheezit", seed=0, image_size=16)
    truth = Truth(wc)
    T0 = truth.object_pose()
    c = T0[:3, 3]
    stopped = _stop_an_arm_at_the_box(wc, T0)
    assert stopped.T_world_cam is None
    arm = stopped.arm
    np.testing.assert_allclose(wc.commanded_q(arm), wc.data.qpos[wc.arms[arm].qpos], atol=0.02)  # it holds
    wc.set_believed_object_pose(T0)
    mr = wc.move(geo.look_at(c + np.array([0.3, 0.05, 0.25]), c))
    assert mr.ok, mr.reason
    mm, deg = shift(T0, truth.object_pose())
    assert mm < MAX_SHIFT_MM and deg < MAX_TURN_DEG
    wc.close()


def test_withdraw_parks_a_stopped_arm_without_knowing_where_the_object_is():
    """After a stop the robot does not know where the object is (after a failed flip nobody does):
    withdraw parks the arm, checking the path against the table and the other arm only, and the
    guard keeps it from coming closer to the true box, so the box stays put and at rest."""
    wc = Workcell("cheezit", seed=0, image_size=16)
    truth = Truth(wc)
    T0 = truth.object_pose()
    arm = _stop_an_arm_at_the_box(wc, T0).arm
    out = wc.withdraw(arm)  # the belief is still the wrong one, 50 cm away
    assert out.ok, out.reason
    np.testing.assert_allclose(wc.commanded_q(arm), PARK)
    mm, deg = shift(T0, truth.object_pose())
    assert mm < MAX_SHIFT_MM and deg < MAX_TURN_DEG
    assert wc.object.at_rest()
    wc.close()


def test_sweep_radii_bound_how_far_any_part_of_the_arm_moves():
    """The path check's spacing rests on this bound: along a straight joint-space step dq, no point
    of the arm moves more than sum_i |dq_i| R_i (checked on geom centres and the fingertip site
    by forward kinematics in a separate MjData)."""
    import mujoco

    wc = Workcell("rubiks", seed=0, image_size=16)
    h = wc.arms["left"]
    R = sweep_radii(wc.model, h)
    lo, hi = wc.model.jnt_range[h.joints].T
    rng = np.random.default_rng(0)
    d = mujoco.MjData(wc.model)
    geoms = h.geoms[wc.model.geom_contype[h.geoms] > 0]

    def points(q):
        d.qpos[h.qpos] = q
        mujoco.mj_kinematics(wc.model, d)
        return np.vstack([d.geom_xpos[geoms], d.site_xpos[[h.site, h.ee_site]]])

    ratios = []
    for _ in range(40):
        q = rng.uniform(lo, hi)
        dq = rng.normal(0.0, 0.15, 7)
        q1 = np.clip(q + dq, lo, hi)
        p0 = points(q)
        travel = np.zeros(len(p0))
        prev = p0
        for u in np.linspace(0.0, 1.0, 21)[1:]:  # path length, finely sampled
            cur = points(q + (q1 - q) * u)
            travel += np.linalg.norm(cur - prev, axis=1)
            prev = cur
        bound = float(np.abs(q1 - q) @ R)
        assert travel.max() <= bound + 1e-9
        ratios.append(travel.max() / bound)
    assert max(ratios) > 0.3  # the bound is not so loose that the checks would crawl
    wc.close()
