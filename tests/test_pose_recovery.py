"""Pose re-acquisition: recovery of a known perturbation against the true pose, what "combined"
buys, Adam's descent, the loop preset, the settings and bad inputs. One small, well-fitted
fixture model (views over the whole sphere)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import RecoveryConfig
from actnerf_lite.experiments.table3 import LOOSE, TIGHT, render_captures
from actnerf_lite.geometry import recovery_cameras
from actnerf_lite.objects.views import GroundTruthRenderer
from actnerf_lite.perception.pose_recovery import (
    PoseLoss,
    pose_from_x,
    pose_loss,
    prepare_captures,
    reacquire,
    x_from_pose,
)

AXIS = np.array([0.2, 0.3, 1.0]) / np.linalg.norm([0.2, 0.3, 1.0])


def turned(T: np.ndarray, deg: float, shift_m) -> np.ndarray:
    """``T`` turned by ``deg`` about AXIS (world axes, about its own centre) and shifted."""
    R = Rotation.from_rotvec(np.radians(deg) * AXIS).as_matrix() @ T[:3, :3]
    return geo.make_pose(R, T[:3, 3] + np.asarray(shift_m, float))


@pytest.fixture(scope="module")
def problem(rubiks_sphere):
    """A fitted rubiks model, a nominal pose, the true pose 10 deg and 2 cm away (twice the loose
    bound), 4 ground-truth captures of the object at the true pose."""
    run = rubiks_sphere
    intr = Intrinsics(64, 64, run.intr.fovy_deg)  # captures at 64 px: 5 deg is ~1 px on a 5.7 cm cube
    T_nom = geo.make_pose(np.eye(3), [0.0, 0.0, 0.43])
    T_true = turned(T_nom, 10.0, [0.012, -0.016, 0.0])
    cams = recovery_cameras(T_nom[:3, 3], run.obj.view_radius, 4)
    with GroundTruthRenderer(run.obj, intr) as renderer:
        caps = render_captures(renderer, T_true, cams)
    return run, intr, T_nom, T_true, caps


@pytest.fixture(scope="module")
def recovery(problem):
    run, intr, T_nom, _, caps = problem
    return reacquire(run.ensemble, caps, intr, T_nom, RecoveryConfig(n_starts=1, max_evals=100))


def test_a_large_perturbation_is_recovered_within_the_tight_bound(problem, recovery):
    _, _, T_nom, T_true, _ = problem
    start_rot, start_trans = geo.pose_error(T_nom, T_true)
    assert start_rot == pytest.approx(10.0, abs=1e-6) and start_trans == pytest.approx(0.02)
    assert start_rot >= 2 * LOOSE[0] - 1e-9 and start_trans >= 2 * LOOSE[1] - 1e-9
    rot, trans = geo.pose_error(recovery.T_world_obj, T_true)
    assert rot < TIGHT[0] and trans < TIGHT[1], (rot, trans)
    assert recovery.ok and recovery.reason == "ok"


def test_combined_beats_every_single_optimiser_against_the_truth(problem, recovery):
    _, _, _, T_true, _ = problem
    assert {r.optimiser for r in recovery.runs} == {"nelder-mead", "cobyla", "powell", "polish"}
    members = [r for r in recovery.runs if r.optimiser != "polish"]
    assert len(members) == 3 * 2  # nominal + 1 perturbed start each
    rot, trans = geo.pose_error(recovery.T_world_obj, T_true)
    for r in members:  # the gradient polish of the best run lands closer to the truth than any run
        r_rot, r_trans = geo.pose_error(r.T_world_obj, T_true)
        assert rot < r_rot, (r.optimiser, r.start, rot, r_rot)
        assert trans <= r_trans + 0.0005, (r.optimiser, r.start, trans, r_trans)
    assert all(r.n_evals > 0 and len(r.trace) == r.n_evals for r in recovery.runs)


def test_adam_lowers_the_pose_error_from_a_perturbed_start(problem):
    run, intr, _, T_true, caps = problem
    T_start = turned(T_true, -5.0, [-0.006, 0.008, 0.0])  # 5 deg and 1 cm from the truth
    start = geo.pose_error(T_start, T_true)
    rec = reacquire(run.ensemble, caps, intr, T_start, RecoveryConfig(optimisers=("adam",), polish_steps=0))
    assert [r.optimiser for r in rec.runs] == ["adam"] and rec.runs[0].n_evals == RecoveryConfig().adam_steps
    rot, trans = geo.pose_error(rec.T_world_obj, T_true)
    assert rot < 0.5 * start[0] and trans < 0.5 * start[1], (start, rot, trans)


def test_the_polish_lowers_the_loss_and_moves_toward_the_truth_from_an_improvable_start(problem):
    """The gradient polish on its own: a 1-step Adam run returns its start unchanged (it keeps the
    best pose it evaluated, and evaluates only the start), so the polish refines exactly that start.
    From 4 deg / 5 mm off the truth (beyond the tight bound) it must close most of the referee
    loss's gap to the truth's loss, and its correction must point from the start to the truth."""
    run, intr, _, T_true, caps = problem
    T_start = turned(T_true, -4.0, [-0.003, 0.004, 0.001])
    start_rot, start_trans = geo.pose_error(T_start, T_true)
    assert start_rot > TIGHT[0] and start_trans > TIGHT[1]
    cfg = RecoveryConfig(optimisers=("adam",), adam_steps=1)
    rec = reacquire(run.ensemble, caps, intr, T_start, cfg)
    start, polish = rec.runs
    assert (start.optimiser, polish.optimiser) == ("adam", "polish") and polish.n_evals == cfg.polish_steps
    np.testing.assert_allclose(start.T_world_obj, T_start, atol=1e-9)  # the polish's start: unimproved
    # the same referee pixels score both (and the truth): a decrease of most of the gap, far above noise
    truth_loss = pose_loss(run.ensemble, caps, intr, T_true, cfg) * rec.n_images
    assert truth_loss < start.loss
    assert polish.loss < start.loss - 0.5 * (start.loss - truth_loss), (start.loss, polish.loss, truth_loss)
    assert polish.loss < 0.8 * start.loss and rec.T_world_obj is polish.T_world_obj
    # the correction (the polish's pose relative to its start) points at the truth and closes most of it
    moved, wanted = x_from_pose(polish.T_world_obj, T_start), x_from_pose(T_true, T_start)
    for part in (slice(0, 3), slice(3, 6)):  # translation, then rotation
        cos = moved[part] @ wanted[part] / (np.linalg.norm(moved[part]) * np.linalg.norm(wanted[part]))
        assert cos > 0.9, (part, moved, wanted)
    assert np.linalg.norm(moved - wanted) < 0.5 * np.linalg.norm(wanted), (moved, wanted)
    rot, trans = geo.pose_error(polish.T_world_obj, T_true)
    assert rot < TIGHT[0] and trans < TIGHT[1], (rot, trans)


def test_the_loop_preset_is_cheaper_and_recovers_within_the_loose_bound(problem, recovery):
    run, intr, T_nom, T_true, caps = problem
    rec = reacquire(run.ensemble, caps, intr, T_nom, RecoveryConfig.loop())
    assert rec.n_evals < 0.5 * recovery.n_evals
    rot, trans = geo.pose_error(rec.T_world_obj, T_true)
    assert rot < LOOSE[0] and trans < LOOSE[1], (rot, trans)


def test_single_image_uses_the_first_capture_only(problem):
    run, intr, T_nom, _, caps = problem
    cfg = RecoveryConfig(optimisers=("powell",), n_starts=0, max_evals=5, polish_steps=0, multi=False)
    single = reacquire(run.ensemble, caps, intr, T_nom, cfg)
    alone = reacquire(run.ensemble, caps[:1], intr, T_nom, replace(cfg, multi=True))
    assert not single.multi and single.n_images == 1
    np.testing.assert_allclose(single.T_world_obj, alone.T_world_obj)


def test_true_pose_scores_better_than_nominal(problem):
    run, intr, T_nom, T_true, caps = problem
    images, wintr = prepare_captures(caps, intr, 64, max_pixels=256)
    f = PoseLoss(run.ensemble.mean_field(), images, wintr, T_nom)
    assert f.pose_loss(T_true) < f.pose_loss(T_nom)


def test_captures_that_match_no_pose_are_not_ok(problem):
    run, intr, T_nom, _, caps = problem
    wrong = [(np.where(m[..., None], 1.0 - rgb, rgb), m, T) for rgb, m, T in caps]  # colours inverted
    rec = reacquire(run.ensemble, wrong, intr, T_nom, RecoveryConfig(optimisers=("powell",), n_starts=0,
                                                                     max_evals=20, polish_steps=0))
    assert not rec.ok and "re-capture" in rec.reason
    assert rec.loss_per_image > RecoveryConfig().max_loss, rec.loss_per_image


def test_search_vector_round_trip():
    T_nom = geo.make_pose(Rotation.from_euler("xyz", [180, 0, 30], degrees=True).as_matrix(), [0.1, 0.2, 0.5])
    x = np.array([0.3, -1.2, 0.5, 0.4, -0.7, 2.0])
    np.testing.assert_allclose(x_from_pose(pose_from_x(x, T_nom), T_nom), x, atol=1e-9)


def test_settings_are_taken_as_given(problem):
    run, intr, T_nom, _, caps = problem
    cfg = RecoveryConfig(optimisers=("nelder-mead",), n_starts=0, max_evals=7, polish_steps=0)
    rec = reacquire(run.ensemble, caps, intr, T_nom, cfg)
    assert [r.optimiser for r in rec.runs] == ["nelder-mead"]  # 0 polish steps: no polish (not "the default")
    for bad, match in ((dict(max_evals=0), "max_evals must be >= 1"), (dict(n_starts=-1), "n_starts must be >= 0"),
                       (dict(optimisers=()), "at least one optimiser"), (dict(model="nerf"), "model must be")):
        with pytest.raises(ValueError, match=match):
            reacquire(run.ensemble, caps, intr, T_nom, RecoveryConfig(**bad))


def test_bad_inputs_raise_clear_errors(problem):
    run, intr, T_nom, _, caps = problem
    ens = run.ensemble
    with pytest.raises(ValueError, match="at least one capture"):
        reacquire(ens, [], intr, T_nom)
    small = [(caps[0][0][:16, :16], caps[0][1][:16, :16], caps[0][2])]
    with pytest.raises(ValueError, match="rgb has shape"):
        reacquire(ens, small, intr, T_nom)
    with pytest.raises(ValueError, match="mask has shape"):
        reacquire(ens, [(caps[0][0], caps[0][1][:5], caps[0][2])], intr, T_nom)
    bad = T_nom.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        reacquire(ens, caps, intr, bad)
    with pytest.raises(ValueError, match="unknown optimiser"):
        reacquire(ens, caps, intr, T_nom, RecoveryConfig(optimisers=("bfgs",)))
    with pytest.raises(ValueError, match="unknown loss"):
        reacquire(ens, caps, intr, T_nom, RecoveryConfig(loss="ncc"))
    with pytest.raises(ValueError, match="empty mask"):
        reacquire(ens, [(caps[0][0], np.zeros_like(caps[0][1]), caps[0][2])], intr, T_nom)
