"""Pose re-acquisition (issue 5): recovery of a known perturbation, combined vs single optimisers,
bad inputs. One small, well-fitted fixture model (views over the whole sphere)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.experiments import recovery_cameras, render_captures
from actnerf_lite.pose_recovery import PoseLoss, pose_from_x, prepare_captures, reacquire, x_from_pose
from actnerf_lite.views import GroundTruthRenderer


@pytest.fixture(scope="module")
def problem(rubiks_sphere):
    """A fitted rubiks model, a nominal pose, the true pose 5 deg and 1 cm away, 4 captures."""
    run = rubiks_sphere
    intr = Intrinsics(64, 64, run.intr.fovy_deg)  # captures at 64 px: 5 deg is ~1 px on a 5.7 cm cube
    T_nom = geo.make_pose(np.eye(3), [0.0, 0.0, 0.43])
    R = Rotation.from_rotvec(np.radians(5.0) * np.array([0.2, 0.3, 1.0]) / np.linalg.norm([0.2, 0.3, 1.0]))
    T_true = geo.make_pose(R.as_matrix(), T_nom[:3, 3] + np.array([0.006, -0.008, 0.0]))
    cams = recovery_cameras(T_nom[:3, 3], run.obj.view_radius, 4)
    with GroundTruthRenderer(run.obj, intr) as renderer:
        caps = render_captures(renderer, T_true, cams)
    return run, intr, T_nom, T_true, caps


@pytest.fixture(scope="module")
def recovery(problem):
    run, intr, T_nom, _, caps = problem
    return reacquire(run.ensemble, caps, intr, T_nom, n_starts=1, max_evals=100, seed=0)


def test_known_perturbation_recovered_within_tight_bound(problem, recovery):
    _, _, T_nom, T_true, _ = problem
    assert geo.pose_error(T_nom, T_true)[0] == pytest.approx(5.0, abs=1e-6)
    rot, trans = geo.pose_error(recovery.T_world_obj, T_true)
    assert rot < 2.0 and trans < 0.005, (rot, trans)


def test_combined_is_never_worse_than_any_single_optimiser(recovery):
    assert {r.optimiser for r in recovery.runs} == {"nelder-mead", "cobyla", "powell"}
    assert len(recovery.runs) == 3 * 2  # nominal + 1 perturbed start each
    for name in ("nelder-mead", "cobyla", "powell"):
        assert recovery.loss <= recovery.best_of(name).loss
    assert all(r.n_evals > 0 and r.seconds > 0 and len(r.trace) == r.n_evals for r in recovery.runs)


def test_true_pose_scores_better_than_nominal_and_adam_runs(problem):
    run, intr, T_nom, T_true, caps = problem
    images, wintr = prepare_captures(caps, intr, 64, max_pixels=256)
    f = PoseLoss(run.ensemble.mean_field(), images, wintr, T_nom)
    assert f.pose_loss(T_true) < f.pose_loss(T_nom)
    rec = reacquire(run.ensemble, caps, intr, T_nom, optimisers=("adam",), adam_steps=5, multi=False)
    assert len(rec.runs) == 1 and rec.runs[0].n_evals == 5 and not rec.multi


def test_search_vector_round_trip():
    T_nom = geo.make_pose(Rotation.from_euler("xyz", [180, 0, 30], degrees=True).as_matrix(), [0.1, 0.2, 0.5])
    x = np.array([0.3, -1.2, 0.5, 0.4, -0.7, 2.0])
    np.testing.assert_allclose(x_from_pose(pose_from_x(x, T_nom), T_nom), x, atol=1e-9)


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
        reacquire(ens, caps, intr, T_nom, optimisers=("bfgs",))
    with pytest.raises(ValueError, match="unknown loss"):
        reacquire(ens, caps, intr, T_nom, loss="ncc", max_evals=1, n_starts=0)
    with pytest.raises(ValueError, match="empty mask"):
        reacquire(ens, [(caps[0][0], np.zeros_like(caps[0][1]), caps[0][2])], intr, T_nom)
