"""Planner: eq. (8), filters, diverse subset, refinement, flip branch, policies, bad inputs."""
from __future__ import annotations

import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite import planning as pl
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.dataset import ViewDataset
from actnerf_lite.ensemble import NerfEnsemble
from actnerf_lite.policies import FurthestPolicy, OursPolicy, RandomPolicy
from actnerf_lite.training import fit_object

INTR = Intrinsics(16, 16, 45.0)
CFG = dict(n_candidates=48, k=3, score_res=10, score_samples=16, norm_poses=12, refine_iters=2)
CENTRE = np.array([0.0, 0.0, 0.43])
BASES = {"left": np.array([-0.45, 0.0, 0.40]), "right": np.array([0.45, 0.0, 0.40])}


@pytest.fixture(scope="module")
def run():
    return fit_object("rubiks", kind="top", n_views=6, res=16, members=3, steps=40,
                      n_validation=4, progress=False)


def fake_state(reachable=None, flip_possible=True) -> pl.RobotState:
    """Object at the table centre, cameras above it; by default an arm reaches what is above the
    table (z > 0.42) and within 0.8 m of its base."""
    if reachable is None:
        def reachable(P):
            p = P[:, :3, 3]
            to_base = np.linalg.norm(p[:, None] - np.stack(list(BASES.values()))[None], axis=-1)
            return (p[:, 2] > 0.42) & (to_base.min(1) < 0.8)
    cams = {a: geo.look_at(CENTRE + np.array([np.sign(b[0]) * 0.2, 0.0, 0.25]), CENTRE) for a, b in BASES.items()}
    return pl.RobotState(geo.make_pose(np.eye(3), CENTRE), cams, reachable, BASES, flip_possible)


def config(**kw) -> pl.PlannerConfig:
    return pl.PlannerConfig(**{**CFG, **kw})


# ------------------------------------------------------------------------------- eq. (8)
def test_move_cost_hand_computed():
    A = geo.look_at(np.array([0.3, 0.0, 0.2]))
    assert pl.move_cost(A, A) == pytest.approx(0.0, abs=1e-12)
    B = A.copy()
    B[:3, 3] += [0.0, 0.1, 0.0]  # 10 cm, same orientation: alpha_2 * 0.1
    assert pl.move_cost(A, B) == pytest.approx(0.4375 * 0.1)
    def Rz(deg):
        return geo.make_pose(geo.Rotation.from_euler("z", deg, degrees=True).as_matrix(), np.zeros(3))
    # 90 degrees: <q1, q2> = cos 45 deg, 1 - <q1,q2>^2 = 0.5 -> alpha_1 * 0.5
    assert pl.move_cost(np.eye(4), Rz(90)) == pytest.approx(0.0625 * 0.5)
    assert pl.move_cost(np.eye(4), Rz(180)) == pytest.approx(0.0625)  # opposite: the maximum
    C = Rz(180)
    C[:3, 3] = [0.3, 0.4, 0.0]  # 0.5 m and 180 degrees
    assert pl.move_cost(np.eye(4), C) == pytest.approx(0.0625 + 0.4375 * 0.5)
    # the authors' form 0.5 (q_dist + 7 t_dist) / 8
    assert pl.move_cost(np.eye(4), C) == pytest.approx(0.5 * (1.0 + 7 * 0.5) / 8)
    np.testing.assert_allclose(pl.move_costs(np.eye(4), np.stack([Rz(90), C])), [0.03125, 0.28125])


def test_diverse_top_k_keeps_the_separation():
    rng = np.random.default_rng(0)
    dirs = geo.uniform_sphere(200, rng)
    kept = pl.diverse_top_k(dirs, np.arange(200), 10, 40.0)
    assert kept[0] == 0 and 1 <= len(kept) <= 10
    for i in kept:
        for j in kept:
            if i != j:
                assert geo.angle_between_deg(dirs[i], dirs[j]) >= 40.0


# ------------------------------------------------------------------------------- the search
def test_planner_never_returns_an_unreachable_pose(run):
    # only the +y half of the workspace, above the table: a strict fake
    def half(P):
        p = P[:, :3, 3]
        return (p[:, 1] > 0.05) & (p[:, 2] > 0.45)
    calls = []
    def recording(P):
        calls.append(P.copy())
        return half(P)
    for seed in range(3):
        a = pl.next_action(run.ensemble, fake_state(recording), INTR, allow_flip=True, seed=seed,
                           dataset=run.dataset, config=config())
        assert half(a.T_world_cam[None])[0], a.T_world_cam
        for b in a.branches.values():
            assert half(b.refined_world).all() and half(b.candidates_world).all()
        np.testing.assert_allclose(a.T_world_cam[:3, 3], CENTRE + (a.T_world_obj_after if a.kind == "flip"
                                   else np.eye(4))[:3, :3] @ a.T_obj_cam[:3, 3], atol=1e-9)
    assert calls


def test_action_breakdown_and_refinement_never_raises_the_loss(run):
    a = pl.next_action(run.ensemble, fake_state(), INTR, seed=0, dataset=run.dataset, config=config())
    assert a.kind == "move" and a.arm in ("left", "right") and set(a.branches) == {"move"}
    assert a.L == pytest.approx(a.Gamma - a.U) and a.U > 0 and a.Gamma >= 0
    c = a.counts
    assert c["sampled"] == 48 and c["sampled"] >= c["reachable"] >= c["in_frame"] == c["scored"] >= c["diverse"]
    b = a.branches["move"]
    assert np.all(b.refined_losses <= b.start_losses + 1e-9)
    assert all(t[-1] <= t[0] + 1e-9 for t in b.traces)
    assert a.L <= b.losses.min() + 1e-9  # refinement starts from the best candidate
    assert a.below_centre == (a.T_obj_cam[2, 3] < 0)
    # the arm on the pose's side of the table moves
    assert a.arm == ("left" if a.T_world_cam[0, 3] < 0 else "right")
    assert a.Gamma == pytest.approx(pl.move_cost(fake_state().arm_cameras[a.arm], a.T_world_cam))
    summary = a.summary()
    assert summary["kind"] == "move" and "move_reachable" in summary


def test_lambda_trades_uncertainty_for_cost(run):
    kw = dict(seed=1, dataset=run.dataset, config=config(refine="none"))
    cheap = pl.next_action(run.ensemble, fake_state(), INTR, lam=50.0, **kw)
    free = pl.next_action(run.ensemble, fake_state(), INTR, lam=0.0, **kw)
    assert cheap.Gamma <= free.Gamma + 1e-9 and free.U >= cheap.U - 1e-9


def test_flip_branch_only_when_possible_and_worth_it(run):
    kw = dict(seed=0, dataset=run.dataset, config=config(refine="none"))
    huge = pl.next_action(run.ensemble, fake_state(), INTR, allow_flip=True, flip_cost=1e6, **kw)
    assert huge.kind == "move" and "flip" in huge.branches and huge.branches["flip"].L > 1e5
    impossible = pl.next_action(run.ensemble, fake_state(), INTR, allow_flip=True, flip_possible=False,
                                flip_cost=-1e6, **kw)
    assert impossible.kind == "move" and "flip" not in impossible.branches and impossible.notes
    off = pl.next_action(run.ensemble, fake_state(), INTR, allow_flip=False, flip_cost=-1e6, **kw)
    assert off.kind == "move" and "flip" not in off.branches
    free = pl.next_action(run.ensemble, fake_state(), INTR, allow_flip=True, flip_cost=-1e6, **kw)
    assert free.kind == "flip" and free.Gamma < -1e5
    np.testing.assert_allclose(free.T_world_obj_after[:3, :3], geo.flip_transform("x")[:3, :3], atol=1e-12)
    # the camera pose in the flipped object's frame: world pose through the object pose after the flip
    np.testing.assert_allclose(free.T_obj_cam, geo.invert(free.T_world_obj_after) @ free.T_world_cam, atol=1e-9)


def test_exact_verification_picks_the_best_verified_pose(run):
    kw = dict(seed=0, dataset=run.dataset, config=config(refine="none"))
    free = pl.next_action(run.ensemble, fake_state(), INTR, **kw)
    state = fake_state()
    state.verify = lambda T: not np.allclose(T, free.T_world_cam)  # the unverified best is rejected
    a = pl.next_action(run.ensemble, state, INTR, **kw)
    assert not np.allclose(a.T_world_cam, free.T_world_cam) and a.L >= free.L
    state.verify = lambda T: False
    with pytest.raises(ValueError, match="exact reachability check"):
        pl.next_action(run.ensemble, state, INTR, **kw)


def test_gradient_refinement_runs_and_keeps_reachability(run):
    a = pl.next_action(run.ensemble, fake_state(), INTR, seed=0, dataset=run.dataset,
                       config=config(refine="gradient", grad_steps=4, grad_patience=2))
    b = a.branches["move"]
    assert np.all(b.refined_losses <= b.start_losses + 1e-9)
    assert fake_state().reachable(a.T_world_cam[None])[0]


# ------------------------------------------------------------------------------- bad inputs
def test_bad_inputs_give_clear_errors(run):
    with pytest.raises(ValueError, match="reachable"):
        pl.next_action(run.ensemble, fake_state(lambda P: np.zeros(len(P), bool)), INTR,
                       dataset=run.dataset, config=config())
    with pytest.raises(ValueError, match="dataset is empty"):
        pl.next_action(run.ensemble, fake_state(), INTR, dataset=ViewDataset(), config=config())
    with pytest.raises(ValueError, match="not been fitted"):
        pl.next_action(NerfEnsemble(0.05, 2, 8), fake_state(), INTR, config=config())
    with pytest.raises(ValueError, match="must return"):
        pl.next_action(run.ensemble, fake_state(lambda P: np.ones(3, bool)), INTR, dataset=run.dataset,
                       config=config())
    with pytest.raises(ValueError, match="unknown refinement"):
        pl.next_action(run.ensemble, fake_state(), INTR, dataset=run.dataset, config=config(refine="newton"))
    with pytest.raises(ValueError, match="NaN"):
        pl.RobotState(np.full((4, 4), np.nan), {"left": np.eye(4)}, lambda P: np.ones(len(P), bool))
    with pytest.raises(ValueError, match="at least one arm"):
        pl.RobotState(np.eye(4), {}, lambda P: np.ones(len(P), bool))


# ------------------------------------------------------------------------------- policies
def test_policies_share_the_harness_and_respect_reachability(run):
    state = fake_state()
    rng = np.random.default_rng(0)
    for policy in (OursPolicy(config=config(refine="none")), RandomPolicy(), FurthestPolicy(n_samples=64)):
        a = policy.choose(run.ensemble, run.dataset, state, INTR, rng)
        assert isinstance(a, pl.Action) and a.kind == "move", policy
        assert state.reachable(a.T_world_cam[None])[0]
        np.testing.assert_allclose(a.T_obj_cam, geo.invert(state.T_world_obj) @ a.T_world_cam, atol=1e-9)
    # top-only training views: the furthest view is below the object's centre
    far = FurthestPolicy(n_samples=200).choose(run.ensemble, run.dataset, state, INTR, rng)
    assert far.T_obj_cam[2, 3] < run.dataset.poses[:, 2, 3].min()
    with pytest.raises(ValueError, match="dataset is empty"):
        FurthestPolicy().choose(run.ensemble, ViewDataset(), state, INTR, rng)


def test_baselines_flip_when_a_grasp_passes(run):
    state = fake_state(flip_possible=True)
    rng = np.random.default_rng(0)
    for policy in (RandomPolicy(allow_flip=True), FurthestPolicy(allow_flip=True, n_samples=32)):
        first = policy.choose(run.ensemble, run.dataset, state, INTR, rng)
        again = policy.choose(run.ensemble, run.dataset, state, INTR, rng)
        assert first.kind == "flip" and again.kind == "move"  # they flip once, at the first chance


def test_state_from_workcell():
    wc_mod = pytest.importorskip("actnerf_lite.sim.workcell", reason="the workcell is not importable yet")
    wc = wc_mod.Workcell("rubiks", seed=0, image_size=32)
    try:
        state = pl.RobotState.from_workcell(wc)
        c = wc.believed_object_pose[:3, 3]
        P = geo.look_at(c + np.array([[-0.2, 0.1, 0.25], [0.0, 0.0, -0.5]]), c)
        ok = state.check_reachable(P)
        assert ok.tolist() == [True, False]  # the second is under the table
        assert state.verify(P[0])  # exact IK agrees with the map here
        assert state.arm_for(P[:1]) == ["left"]
        np.testing.assert_allclose(state.arm_cameras["left"], wc.camera_pose("left"))
    finally:
        wc.close()
