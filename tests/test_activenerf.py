"""ActiveNeRF: the variance head against closed forms, the loss, persistence, the acquisition."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from actnerf_lite import geometry as geo
from actnerf_lite.active import planning as pl
from actnerf_lite.active.activenerf import ActiveNeRF, ActiveNeRFPolicy, expected_variance_reduction
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import AcquisitionConfig, ActiveNeRFConfig, PlannerConfig
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.training import nearest_view_angle_deg
from actnerf_lite.objects import load_object
from actnerf_lite.objects.views import GroundTruthRenderer, training_poses, validation_poses

H = 0.1  # half size of the test cube (m)
N = 16  # samples per ray


def slab_model(density_logit: float, beta_logit: float, colour_logit: float = 0.0, loss: str = "stable") -> ActiveNeRF:
    """A learner whose grid is constant: density, colour and variance logits the same everywhere."""
    m = ActiveNeRF(H, ActiveNeRFConfig(resolution=8, n_samples=N, mask_weight=0.0, loss=loss), device="cpu")
    with torch.no_grad():
        m.field.table[:, 0] = density_logit
        m.field.table[:, 1:] = colour_logit
        m.field.beta_table.fill_(beta_logit)
    return m


def chord_rays() -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    """Rays through the cube with known chord lengths: along x (2h) and along the diagonal (2h sqrt 3)."""
    o = torch.tensor([[-0.3, 0.013, -0.021], [-0.3, -0.3, -0.3]])
    d = torch.tensor([[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    d = d / d.norm(dim=1, keepdim=True)
    return o, d, np.array([2 * H, 2 * H * math.sqrt(3.0)])


def analytic_weights(sigma: float, chord: float) -> np.ndarray:
    """w_i = q^i (1 - q), q = exp(-sigma delta), for N equal bins of a slab of constant density."""
    q = math.exp(-sigma * chord / N)
    return q ** np.arange(N) * (1 - q)


def test_constant_beta_renders_the_sum_of_w_squared_beta_squared():
    s, b = 0.3, -0.7
    m = slab_model(s, b)
    sigma = math.log1p(math.exp(s)) * m.field.sigma_scale
    beta2 = math.log1p(math.exp(b)) + 0.01
    o, d, chords = chord_rays()
    with torch.no_grad():
        out = m.render_rays(o, d, with_weights=True)
    for r, L in enumerate(chords):
        w = analytic_weights(sigma, L)
        np.testing.assert_allclose(out.weights[0, r].numpy(), w, rtol=1e-4, atol=1e-7)
        q = math.exp(-sigma * L / N)  # closed form of the geometric sum
        expected = beta2 * (1 - q) * (1 - q ** (2 * N)) / (1 + q)
        assert out.variance[0, r].item() == pytest.approx(expected, rel=1e-4)
        assert expected == pytest.approx(beta2 * (w**2).sum(), rel=1e-9)
        np.testing.assert_allclose(out.beta2[0, r].numpy(), beta2, rtol=1e-5)
    # ActiveNeRF's acquisition on the same rays: prior minus posterior variance, V floored by 0.01
    pose = geo.look_at(np.array([0.0, 0.0, 0.4]))
    intr = Intrinsics(3, 3, 10.0)
    got = expected_variance_reduction(m, pose[None], intr, N)[0]
    r = m.render(pose, intr, with_weights=True)
    w = r.weights[0, 0].reshape(9, N).double().numpy()
    V = (w**2 * beta2).sum(1, keepdims=True) + 0.01
    prior_minus_posterior = beta2 - 1.0 / (1.0 / beta2 + w**2 / V)
    assert got == pytest.approx(prior_minus_posterior.sum(), rel=1e-4)
    assert 0 < got < 9 * N * beta2


def test_the_variance_floor_holds():
    m = slab_model(0.3, -60.0)  # softplus(-60) ~ 1e-26: only the floor is left
    o, d, chords = chord_rays()
    with torch.no_grad():
        out = m.render_rays(o, d, with_weights=True)
    np.testing.assert_allclose(out.beta2[0].numpy(), 0.01, rtol=1e-6)
    w2 = (out.weights[0] ** 2).sum(-1)
    np.testing.assert_allclose(out.variance[0].numpy(), 0.01 * w2.numpy(), rtol=1e-5)
    # the floor survives training that pushes the variance down (a perfectly fitted target)
    with torch.no_grad():
        target = m.render_rays(o, d).rgb[0]
    opt = torch.optim.Adam([m.field.beta_table], lr=0.5)
    for _ in range(20):
        opt.zero_grad()
        m.loss(o, d, target, torch.ones(2)).backward()
        opt.step()
    assert (m.field.beta2_grid() >= torch.tensor(0.01)).all()  # float32 0.01


@pytest.mark.parametrize("loss", ["stable", "activenerf"])
def test_the_loss_drives_the_variance_to_the_squared_error(loss):
    m = slab_model(0.5, 0.0, colour_logit=0.2, loss=loss)
    o, d, _ = chord_rays()
    with torch.no_grad():
        pred = m.render_rays(o, d).rgb[0]
    offsets = torch.tensor([0.2, -0.1, 0.15])
    target = pred + offsets  # every ray misses its target by the same colour error
    e = float((offsets**2).mean())  # ActiveNeRF averages the squared error over the channels
    opt = torch.optim.Adam([m.field.beta_table], lr=0.05)  # only the variance head learns
    for _ in range(400):
        opt.zero_grad()
        m.loss(o, d, target, torch.ones(2)).backward()
        opt.step()
    V = m.render_rays(o, d).variance[0].detach().numpy()
    np.testing.assert_allclose(V, e, rtol=0.02)
    # at V = e each ray's negative log-likelihood is 0.5 + 0.5 log e, plus the density term
    per_ray = 0.5 + 0.5 * math.log(e) + m.config.density_weight * math.log1p(math.exp(0.5)) * m.field.sigma_scale * H
    expected = per_ray if loss == "activenerf" else 6 * e * per_ray  # "stable" weights it by 6 V
    assert m.loss(o, d, target, torch.ones(2)).item() == pytest.approx(expected, rel=0.02)


@pytest.fixture(scope="module")
def top_views():
    """Views of the Rubik's cube from above only (the underside is never seen)."""
    obj = load_object("rubiks")
    intr = Intrinsics(24, 24, 45.0)
    renderer = GroundTruthRenderer(obj, intr)
    views = renderer.render(training_poses(obj, "top", 8, 0))
    renderer.close()
    ds = ViewDataset()
    ds.extend(views.rgb, views.mask, views.poses, intr)
    return obj, intr, ds


def small_config(**kw) -> ActiveNeRFConfig:
    return ActiveNeRFConfig(**{**dict(resolution=20, batch_rays=1024, n_samples=24), **kw})


def test_state_dict_round_trip_is_bit_for_bit(tmp_path, top_views):
    obj, _, ds = top_views
    a = ActiveNeRF(obj.box_half_size, small_config(), seed=3, device="cpu")
    a.fit(ds, steps=6, progress=False)
    a.save(tmp_path / "an.pt")
    a.fit(ds, steps=5, progress=False)
    b = ActiveNeRF.load(tmp_path / "an.pt", device="cpu")  # weights_only=True inside
    assert b.total_steps == 6
    b.fit(ds, steps=5, progress=False)
    c = ActiveNeRF(obj.box_half_size, small_config(), seed=3, device="cpu")
    c.fit(ds, steps=11, progress=False)
    for other in (b, c):
        assert other.total_steps == a.total_steps == 11
        assert torch.equal(other.field.table, a.field.table)
        assert torch.equal(other.field.beta_table, a.field.beta_table)
        assert torch.equal(other.field.occupancy, a.field.occupancy)
    with pytest.raises(ValueError, match="from_state_dict"):
        ActiveNeRF(obj.box_half_size, small_config(resolution=12)).load_state_dict(a.state_dict())


def test_new_views_reopen_carved_space(top_views):
    obj, intr, ds = top_views
    m = ActiveNeRF(obj.box_half_size, small_config(), device="cpu")
    m.fit(ds, steps=2, progress=False)
    assert m.carved_views == len(ds)
    with torch.no_grad():
        m.field.occupancy.zero_()  # as if a density refresh had emptied everything
    m.fit(ds, steps=1, progress=False)
    assert not m.field.occupancy.any()  # same views: nothing re-carved
    more = ViewDataset(list(ds.views))
    more.add(ds.views[0].rgb, ds.views[0].mask, geo.look_at(np.array([0.0, 0.3, -0.2])), intr)
    m.fit(more, steps=1, progress=False)
    assert m.carved_views == len(more) and m.field.occupancy.any()


BASES = {"left": np.array([-0.5, 0.0, 0.0]), "right": np.array([0.5, 0.0, 0.0])}


def fake_state() -> pl.RobotState:
    """Object at the origin; an arm reaches every pose except those in the -y half-space (which
    the policies must never return)."""
    cams = {a: geo.look_at(np.array([np.sign(b[0]) * 0.3, 0.0, 0.2])) for a, b in BASES.items()}
    return pl.RobotState(np.eye(4), cams, lambda P: P[:, :3, 3][:, 1] > -0.05, BASES)


@pytest.fixture(scope="module")
def fitted(top_views):
    obj, _, ds = top_views
    m = ActiveNeRF(obj.box_half_size, small_config(), device="cpu")
    m.fit(ds, steps=150, progress=False)
    return m


def test_training_views_promise_less_variance_reduction_than_unexplored_ones(top_views, fitted):
    # ActiveNeRF's premise: where the training views already constrain the model, its variance is
    # low and a view adds little; views far from every training view promise more
    obj, _, ds = top_views
    intr = Intrinsics(10, 10, 45.0)
    far = validation_poses(obj, 64)
    far = far[nearest_view_angle_deg(far, ds.poses) >= 40]
    assert len(far) >= 10
    seen = expected_variance_reduction(fitted, ds.poses, intr, 16)
    unseen = expected_variance_reduction(fitted, far, intr, 16)
    assert seen.mean() < 0.75 * unseen.mean(), (seen.mean(), unseen.mean())


def test_policy_picks_the_best_reachable_in_frame_candidate(top_views, fitted):
    _, intr, ds = top_views
    score_intr = Intrinsics(10, 10, 45.0)
    cfg = AcquisitionConfig(n_candidates=48, score_image_size=10, score_samples=16, n_alternatives=4)
    points = pl.object_points(fitted)
    for seed in range(3):
        a = ActiveNeRFPolicy(config=cfg).choose(fitted, ds, fake_state(), intr, np.random.default_rng(seed))
        assert a.kind == "move" and a.T_world_obj_after is None
        assert fake_state().check_reachable(a.T_world_cam[None])[0]
        assert pl.in_frame(a.T_obj_cam[None], points, score_intr, cfg.border_margin)[0]
        np.testing.assert_allclose(a.T_obj_cam, a.T_world_cam)  # object at the origin
        assert a.alternatives_obj.shape == (4, 4, 4) and a.L == -a.U and a.U > 0
        assert a.counts["scored"] == a.counts["in_frame"] <= a.counts["reachable"] < a.counts["sampled"] == 48
        # its score is recomputed independently; the fallbacks are reachable and score no higher
        assert expected_variance_reduction(fitted, a.T_obj_cam[None], score_intr, 16)[0] == pytest.approx(a.U)
        assert fake_state().check_reachable(a.alternatives_obj).all()
        alt = expected_variance_reduction(fitted, a.alternatives_obj, score_intr, 16)
        assert (alt <= a.U + 1e-9).all() and (np.diff(alt) <= 1e-9).all()


def test_policy_flip_protocol_and_bad_model(top_views):
    policy = ActiveNeRFPolicy()
    assert policy.flip_at_iteration == 10 and policy.flip_due(10) and not policy.flip_due(9)
    assert policy.learner == "activenerf"
    obj, intr, ds = top_views
    from actnerf_lite.nerf.ensemble import NerfEnsemble

    ens = NerfEnsemble(obj.box_half_size, 2, 8, device="cpu")
    ens.total_steps = 1
    with pytest.raises(ValueError, match="variance head"):
        policy.choose(ens, ds, fake_state(), intr, np.random.default_rng(0))


def test_acquisition_uses_the_planners_candidate_settings():
    a, p = AcquisitionConfig(), PlannerConfig()
    assert (a.n_candidates, tuple(a.shell), a.border_margin) == (p.n_candidates, tuple(p.shell), p.border_margin)
