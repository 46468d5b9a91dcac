"""Grasp generation, pruning and the score G_s (paper IV-C, eq. 9) on a small fitted fixture model."""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from actnerf_lite.configs import GraspConfig
from actnerf_lite.perception.grasping import (
    MIN_OPACITY,
    GraspCandidate,
    PointCloud,
    best_grasp,
    choose_feasible,
    generate_candidates,
    grasp_score,
    measure_patches,
    prune,
)
from actnerf_lite.robot.flip import workcell_check
from actnerf_lite.robot.workcell import Workcell


@pytest.fixture(scope="module")
def run(rubiks_sphere):
    return rubiks_sphere


@pytest.fixture(scope="module")
def result(run):
    return best_grasp(run.ensemble, obj_height=run.obj.height)


@dataclass
class Verdict:
    """A stand-in for the flip planner's answer (ok / reason)."""

    ok: bool
    reason: str


def _probe(result, **change) -> GraspCandidate:
    """A fresh, unmeasured copy of the best candidate, optionally moved."""
    b = result.best
    cand = GraspCandidate(b.center.copy(), b.closing_axis.copy(), b.approach.copy(), float("nan"),
                          b.contacts.copy(), height_offset=b.height_offset)
    for k, v in change.items():
        setattr(cand, k, v)
    return cand


def test_best_grasp_is_a_lateral_grasp_the_workcell_accepts(run, result):
    assert result.best is not None and result.candidates[0] is result.best
    scores = [c.score for c in result.candidates]
    assert scores == sorted(scores, reverse=True)
    assert result.flip_possible == (result.best.score >= result.threshold)
    g = result.best.to_sim_grasp()
    assert abs(g.closing_axis_obj[2]) < 1e-9 and 0.01 < g.width_m < 0.075
    # the rubiks cube is 5.7 cm wide: the jaws span about that
    assert g.width_m == pytest.approx(run.obj.extents[0], abs=0.015)
    assert len(result.cloud.points) > 100
    assert all(isinstance(why, str) and why for _, why in result.pruned)


def test_pruning_removes_low_opacity_and_wrong_height(run, result):
    b = result.best
    empty = _probe(result, center=b.center - b.approach * 0.8 * run.ensemble.half_size * 2)  # beside the cube
    high = _probe(result, height_offset=0.3 * result.height)
    measure_patches(run.ensemble, [empty, high])
    assert empty.opacity < MIN_OPACITY
    kept, pruned = prune([empty, high], result.height)
    assert kept == []
    reasons = {id(c): why for c, why in pruned}
    assert reasons[id(empty)].startswith("opacity")
    assert reasons[id(high)].startswith("height")


def test_score_falls_when_depth_variance_rises(run, result):
    assert grasp_score(0.2, 0.004) < grasp_score(0.2, 0.002)
    assert grasp_score(0.4, 0.002) < grasp_score(0.2, 0.002)
    calm, noisy = _probe(result), _probe(result)
    measure_patches(run.ensemble, [calm])
    shaken = copy.deepcopy(run.ensemble)
    with torch.no_grad():  # member 0's density becomes noisy: members disagree on the surface
        g = torch.Generator().manual_seed(0)
        shaken.field.table[:, 0] += 3.0 * torch.randn(shaken.field.table.shape[0], generator=g)
    measure_patches(shaken, [noisy])
    assert noisy.u_d > calm.u_d
    assert noisy.score < calm.score


def _box_cloud(length: float, width: float, n: int = 2000) -> PointCloud:
    """Points on the faces of a box ``length`` (x) x ``width`` (y) x 6 cm (z), centred at 0."""
    g = np.random.default_rng(0)
    p = g.uniform(-0.5, 0.5, (n, 3)) * [length, width, 0.06]
    face = g.integers(0, 2, n)  # on an x face or a y face
    p[face == 0, 0] = np.sign(p[face == 0, 0]) * length / 2
    p[face == 1, 1] = np.sign(p[face == 1, 1]) * width / 2
    z = np.zeros(n)
    return PointCloud(p, np.zeros_like(p), z, z + 1.0, np.eye(4)[None])


def test_candidates_come_at_each_pad_depth():
    length = 0.16
    cloud = _box_cloud(length, 0.04)
    for depths in ((0.025,), (0.025, 0.04)):
        cands = generate_candidates(cloud, 0.0, 0.06, n_angles=2, n_heights=3, depths=depths)
        along_x = [c for c in cands if abs(c.closing_axis[1]) > 0.99]  # closing along y: the hand comes along x
        assert len(along_x) == 6 * len(depths)  # both sides, three heights, each depth
        inside = sorted(round(length / 2 - c.center @ -c.approach, 4) for c in along_x)  # below the near face
        assert inside == sorted(depths * 6)


def test_pad_depth_beyond_the_palm_is_refused(run):
    with pytest.raises(ValueError, match="pad_depths_m"):
        best_grasp(run.ensemble, GraspConfig(pad_depths_m=(0.025, 0.06)), obj_height=0.05)


def test_height_estimated_from_the_model(run):
    est = best_grasp(run.ensemble, GraspConfig(n_angles=4))
    assert est.height == pytest.approx(run.obj.height, abs=0.012)


def test_bad_inputs(run):
    with pytest.raises(ValueError, match="obj_height"):
        best_grasp(run.ensemble, obj_height=-0.1)
    with pytest.raises(ValueError, match="obj_height"):
        best_grasp(run.ensemble, obj_height=float("nan"))
    with pytest.raises(ValueError, match="threshold"):
        best_grasp(run.ensemble, GraspConfig(threshold=float("nan")), obj_height=0.05)
    with pytest.raises(ValueError, match="n_views must be >= 1"):
        best_grasp(run.ensemble, GraspConfig(n_views=0), obj_height=0.05)
    assert np.isfinite(grasp_score(0.0, 0.0))


def test_choose_feasible_skips_grasps_the_robot_cannot_execute(result):
    first = result.best
    calls = []

    def feasible(grasp) -> Verdict:
        calls.append(grasp)
        if np.allclose(grasp.center_obj, first.center):
            return Verdict(False, "out of reach")
        return Verdict(True, "ok")

    chosen = choose_feasible(result, feasible)
    assert chosen.best is not None and chosen.best is not first
    assert chosen.best is result.candidates[1] and len(calls) == 2
    assert chosen.plan is not None and chosen.plan.ok
    assert (first, "reach: out of reach") in chosen.pruned and first not in chosen.candidates
    assert result.best is first and result.plan is None  # the input is left alone
    none = choose_feasible(result, lambda g: Verdict(False, "no"), max_checks=3)
    assert none.best is None and not none.flip_possible and none.prune_counts["reach"] == 3 and none.plan is None


def test_workcell_check_plans_the_flip_of_the_chosen_grasp(run, result):
    wc = Workcell("rubiks", seed=0, image_size=32)
    try:
        chosen = choose_feasible(result, workcell_check(wc))
        assert chosen.best is not None and chosen.plan.ok and chosen.plan.reason == "ok"
        T = chosen.plan.T_world_obj_intended  # the object after the flip: turned over, on the table
        T_before = wc.believed_object_pose
        assert T[:3, 2] @ T_before[:3, 2] == pytest.approx(-1.0, abs=1e-6)
        assert T[2, 3] == pytest.approx(T_before[2, 3], abs=0.005)
        wide = GraspCandidate(chosen.best.center.copy(), chosen.best.closing_axis.copy(),
                              chosen.best.approach.copy(), 0.09, chosen.best.contacts.copy())
        answer = workcell_check(wc)(wide.to_sim_grasp())  # wider than the gripper opens
        assert not answer.ok and "opening" in answer.reason
    finally:
        wc.close()
