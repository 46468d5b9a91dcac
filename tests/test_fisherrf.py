"""FisherRF: the closed-form diagonal of J^T J against autograd, the gain, the policy."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from actnerf_lite import geometry as geo
from actnerf_lite.active import planning as pl
from actnerf_lite.active.fisherrf import (
    FisherRFPolicy,
    corner_weights,
    fisher_diagonal,
    information_gain,
    ray_fisher,
)
from actnerf_lite.active.policies import RandomPolicy
from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.configs import AcquisitionConfig
from actnerf_lite.nerf.fields import VoxelEnsembleField, trilinear
from actnerf_lite.nerf.rendering import render_rays
from actnerf_lite.nerf.training import fit_object

RES, H, N = 6, 0.1, 12


@pytest.fixture()
def tiny_field() -> VoxelEnsembleField:
    """Two members on a 6^3 grid with random densities and colours and a third of the occupancy
    cells empty (so that skipped samples are exercised too)."""
    torch.manual_seed(0)
    f = VoxelEnsembleField(members=2, resolution=RES, half_size=H, seed=1)
    with torch.no_grad():
        f.table[:, :2] = torch.randn(RES**3, 2) * 1.5 - 0.5
        f.table[:, 2:] = torch.randn(RES**3, 6)
        f.occupancy[torch.rand(len(f.occupancy)) < 0.3] = False
    return f


def autograd_diagonal(f: VoxelEnsembleField, member: int, o: torch.Tensor, d: torch.Tensor):
    """Reference: one backward per ray and colour channel through the kit's renderer, squared."""
    M = f.members
    Hd = torch.zeros(RES**3, dtype=torch.float64)
    Hc = torch.zeros(RES**3, 3, dtype=torch.float64)
    for r in range(len(o)):
        out = render_rays(f, o[r:r + 1], d[r:r + 1], H, N)
        for ch in range(3):
            (g,) = torch.autograd.grad(out.rgb[member, 0, ch], f.table, retain_graph=True)
            Hd += g[:, member].double() ** 2
            Hc[:, ch] += g[:, M + 3 * member + ch].double() ** 2
    return Hd, Hc


def test_corner_weights_reproduce_the_kits_trilinear_interpolation(tiny_field):
    x = torch.rand(200, 3) * 2.2 - 1.1  # a few outside the cube: clamped like trilinear
    rows, w = corner_weights(x, RES)
    np.testing.assert_allclose(w.sum(1).numpy(), 1.0, rtol=1e-6)
    mine = (tiny_field.table.detach()[rows] * w[..., None]).sum(1)
    torch.testing.assert_close(mine, trilinear(tiny_field.table.detach(), x, RES), rtol=1e-5, atol=1e-6)


def test_closed_form_diagonal_matches_autograd(tiny_field):
    g = torch.Generator().manual_seed(3)
    o = (torch.rand(9, 3, generator=g) - 0.5) * 0.1 + torch.tensor([0.0, 0.0, 0.35])
    d = (torch.rand(9, 3, generator=g) - 0.5) * 0.1 - o
    d = d / d.norm(dim=1, keepdim=True)
    for member in (0, 1):
        Hd_ref, Hc_ref = autograd_diagonal(tiny_field, member, o, d)
        rf = ray_fisher(tiny_field, member, o, d, N)
        Hd = torch.zeros_like(Hd_ref).index_add_(0, rf.voxel, rf.density.double())
        Hc = torch.zeros_like(Hc_ref).index_add_(0, rf.voxel, rf.colour.double())
        assert (Hd_ref > 0).sum() > 20  # the rays reach many voxels
        torch.testing.assert_close(Hd, Hd_ref, rtol=1e-4, atol=1e-9)
        torch.testing.assert_close(Hc, Hc_ref, rtol=1e-4, atol=1e-9)


def test_gain_matches_autograd_and_a_seen_view_adds_at_most_one_per_parameter(tiny_field):
    intr = Intrinsics(3, 3, 30.0)
    seen, new = geo.look_at(np.array([[0.0, 0.05, 0.35], [0.3, -0.1, -0.2]]))
    train = fisher_diagonal(tiny_field, 1, seen[None], intr, N)
    lam = 1e-3
    gain_seen, gain_new = information_gain(tiny_field, 1, np.stack([seen, new]), intr, train, lam, N)
    # reference: autograd diagonal of each view, then sum H_view / (H_train + lambda)
    ref = {}
    for name, pose in (("seen", seen), ("new", new)):
        o, dd = rays_from_poses(pose, intr)
        ref[name] = autograd_diagonal(tiny_field, 1, o.reshape(-1, 3), dd.reshape(-1, 3))
    Hd_t, Hc_t = ref["seen"]
    torch.testing.assert_close(train[0], Hd_t, rtol=1e-4, atol=1e-9)

    def gain(Hv):
        return float((Hv[0] / (Hd_t + lam)).sum() + (Hv[1] / (Hc_t + lam)).sum())

    assert gain_seen == pytest.approx(gain(ref["seen"]), rel=1e-4)
    assert gain_new == pytest.approx(gain(ref["new"]), rel=1e-4)
    # a view already in the training set: each parameter adds H / (H + lambda) < 1
    n_params = int((Hd_t > 0).sum() + (Hc_t > 0).sum())
    assert 0 < gain_seen < n_params
    with pytest.raises(ValueError, match="reg_lambda"):
        information_gain(tiny_field, 1, seen[None], intr, train, 0.0, N)


# ---------------------------------------------------------------------------------- the policy
BASES = {"left": np.array([-0.5, 0.0, 0.0]), "right": np.array([0.5, 0.0, 0.0])}


def fake_state(flip_pose: np.ndarray | None = None) -> pl.RobotState:
    """Object at the origin; an arm reaches every pose except those in the -y half-space."""
    cams = {a: geo.look_at(np.array([np.sign(b[0]) * 0.3, 0.0, 0.2])) for a, b in BASES.items()}
    return pl.RobotState(np.eye(4), cams, lambda P: P[:, :3, 3][:, 1] > -0.05, BASES, flip_pose=flip_pose)


@pytest.fixture(scope="module")
def top_run():
    """A small ensemble of the Cheez-It box trained on views from above only."""
    return fit_object("cheezit", view_set="top", n_views=8, image_size=24, members=2, steps=60, resolution=20,
                      n_validation=1, progress=False)


CFG = AcquisitionConfig(n_candidates=40, score_image_size=10, score_samples=16, n_alternatives=3)


def test_policy_looks_at_the_unseen_underside_and_respects_reachability(top_run):
    ens, ds, intr = top_run.ensemble, top_run.dataset, top_run.intr
    seeds = range(3)
    chosen = [FisherRFPolicy(config=CFG).choose(ens, ds, fake_state(), intr, np.random.default_rng(s)) for s in seeds]
    rnd = [RandomPolicy(n_samples=CFG.n_candidates).choose(ens, ds, fake_state(), intr, np.random.default_rng(s))
           for s in seeds]
    below = np.mean([a.below_centre for a in chosen])
    assert below == 1.0 and below > np.mean([a.below_centre for a in rnd])
    points = pl.object_points(ens)
    for a in chosen:
        assert a.kind == "move" and fake_state().check_reachable(a.T_world_cam[None])[0]
        assert pl.in_frame(a.T_obj_cam[None], points, Intrinsics(10, 10, 45.0), CFG.border_margin)[0]
        assert a.alternatives_obj.shape == (3, 4, 4) and fake_state().check_reachable(a.alternatives_obj).all()
        assert a.U > 0 and a.L == -a.U


def test_policy_flips_whenever_a_flip_is_offered(top_run):
    ens, ds, intr = top_run.ensemble, top_run.dataset, top_run.intr
    policy = FisherRFPolicy(config=CFG)
    # a flip on offer: the object turned over about x
    a = policy.choose(ens, ds, fake_state(flip_pose=geo.flip_transform("x")), intr, np.random.default_rng(0))
    assert a.kind == "flip"
    np.testing.assert_allclose(a.T_world_obj_after, geo.flip_transform("x"), atol=1e-12)
    np.testing.assert_allclose(a.T_obj_cam, geo.invert(a.T_world_obj_after) @ a.T_world_cam, atol=1e-12)
    assert a.Gamma == pytest.approx(pl.move_cost(fake_state().arm_cameras[a.arm], a.T_world_cam) + pl.FLIP_COST)
    # a state carrying the post-flip pose: that pose is used, and None means no flip
    state = fake_state()
    T_after = geo.make_pose(geo.Rotation.from_euler("y", 180, degrees=True).as_matrix(), [0.01, 0.0, 0.0])
    state.flip_pose = T_after
    b = policy.choose(ens, ds, state, intr, np.random.default_rng(0))
    assert b.kind == "flip"
    np.testing.assert_allclose(b.T_world_obj_after, T_after)
    np.testing.assert_allclose(b.T_obj_cam, geo.invert(T_after) @ b.T_world_cam, atol=1e-12)
    state.flip_pose = None
    assert policy.choose(ens, ds, state, intr, np.random.default_rng(0)).kind == "move"


def test_bad_inputs(top_run, tiny_field):
    from actnerf_lite.nerf.dataset import ViewDataset

    with pytest.raises(ValueError, match="dataset is empty"):
        FisherRFPolicy(config=CFG).choose(top_run.ensemble, ViewDataset(), fake_state(), top_run.intr,
                                          np.random.default_rng(0))
    with pytest.raises(ValueError, match="member"):
        ray_fisher(tiny_field, 2, torch.zeros(1, 3), torch.tensor([[0.0, 0.0, 1.0]]), N)
    with pytest.raises(ValueError, match="reachable"):
        state = pl.RobotState(np.eye(4), fake_state().arm_cameras, lambda P: np.zeros(len(P), bool), BASES)
        FisherRFPolicy(config=CFG).choose(top_run.ensemble, top_run.dataset, state, top_run.intr,
                                          np.random.default_rng(0))
