"""Uncertainty: eq. (3)-(5), the Table II ablations, masking and normalisation."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from actnerf_lite.cameras import Intrinsics
from actnerf_lite.nerf import uncertainty as unc
from actnerf_lite.nerf.ensemble import EnsembleRender
from actnerf_lite.nerf.training import fit_object

INTR = Intrinsics(12, 12, 45.0)


@pytest.fixture(scope="module")
def run():
    return fit_object("rubiks", view_set="top", n_views=6, image_size=16, members=3, steps=40,
                      n_validation=4, progress=False)


@pytest.fixture(scope="module")
def poses(run):
    return unc.sphere_poses(6, run.obj.view_radius, seed=None)


class ScaledSpread:
    """An ensemble whose members' colours deviate ``s`` times as much from their mean."""

    def __init__(self, ensemble, s: float) -> None:
        self.ensemble, self.s, self.half_size = ensemble, s, ensemble.half_size

    def render(self, poses, intr, n_samples=None, with_weights=False):
        r = self.ensemble.render(poses, intr, n_samples=n_samples, with_weights=with_weights)
        mu = r.rgb.mean(0, keepdim=True)
        return EnsembleRender(mu + self.s * (r.rgb - mu), r.depth, r.opacity, r.weights)


def test_rgb_score_is_eq_3_to_5_by_hand(run, poses):
    res = unc.pose_uncertainty(run.ensemble, poses, INTR, "rgb", n_samples=24)
    r = run.ensemble.render(poses, INTR, n_samples=24)
    C = r.rgb.numpy().astype(float)  # (M, B, H, W, 3)
    mu = C.mean(0)
    by_hand = (((C - mu) ** 2).sum(-1)).mean(0)  # eq. (3)
    np.testing.assert_allclose(res.maps, by_hand, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(res.scores, by_hand.sum((1, 2)), rtol=1e-5)  # eq. (5): sum over rays
    assert res.maps.shape == (6, 12, 12) and res.scores.shape == (6,)


@pytest.mark.parametrize("measure", unc.MEASURES)
def test_every_measure_gives_maps_and_scores(run, poses, measure):
    res = unc.pose_uncertainty(run.ensemble, poses, INTR, measure, n_samples=24, chunk=4)
    assert res.maps.shape == (6, 12, 12) and np.all(np.isfinite(res.maps)) and np.all(res.maps >= 0)
    np.testing.assert_allclose(res.scores, res.maps.sum((1, 2)))
    assert res.scores.max() > 0


@pytest.mark.parametrize("measure", ["entropy", "epistemic", "total"])
def test_masked_measures_are_zero_outside_the_mask(run, poses, measure):
    mask = np.zeros((6, 12, 12), bool)
    mask[:, 3:9, 3:9] = True
    res = unc.pose_uncertainty(run.ensemble, poses, INTR, measure, mask=mask, n_samples=24)
    assert np.all(res.maps[~mask] == 0)
    # without a mask, the model's own opacity decides: empty background pixels contribute 0
    own = unc.pose_uncertainty(run.ensemble, poses, INTR, measure, n_samples=24)
    op = run.ensemble.render(poses, INTR, n_samples=24).opacity.mean(0).numpy()
    assert np.all(own.maps[op <= 0.5] == 0)


def test_entropy_of_an_empty_ray_is_zero():
    M, B, H, W, N = 2, 1, 1, 2, 8
    weights = torch.zeros(M, B, H, W, N)
    weights[..., 1, :] = 1.0 / N  # second pixel: spread over all samples
    r = EnsembleRender(torch.zeros(M, B, H, W, 3), torch.zeros(M, B, H, W), weights.sum(-1), weights)
    u = unc.pixel_uncertainty(r, "entropy", mask=np.ones((H, W), bool))
    assert u[0, 0, 0] == 0.0
    assert u[0, 0, 1] == pytest.approx(np.log(N), rel=1e-5)


def test_normalised_uncertainty_is_invariant_to_scaling_the_colour_variance(run, poses):
    base = unc.normalised_uncertainty(run.ensemble, poses, INTR, n=8, radius=run.obj.view_radius, n_samples=24)
    raw = unc.pose_uncertainty(run.ensemble, poses, INTR, n_samples=24).scores
    for s in (0.3, 3.0):
        scaled = ScaledSpread(run.ensemble, s)
        got = unc.normalised_uncertainty(scaled, poses, INTR, n=8, radius=run.obj.view_radius, n_samples=24)
        np.testing.assert_allclose(got.scores, base.scores, rtol=1e-4)
        raw_s = unc.pose_uncertainty(scaled, poses, INTR, n_samples=24).scores
        np.testing.assert_allclose(raw_s, s**2 * raw, rtol=1e-4)  # the raw scores do change


def test_normaliser_is_the_mean_over_the_sphere(run):
    P = unc.sphere_poses(8, 0.3, seed=3)
    mean = unc.pose_uncertainty(run.ensemble, P, INTR, n_samples=24).scores.mean()
    assert unc.normaliser(run.ensemble, INTR, n=8, seed=3, radius=0.3, n_samples=24) == pytest.approx(mean)


def test_bad_inputs(run, poses):
    with pytest.raises(ValueError, match="unknown uncertainty measure"):
        unc.pose_uncertainty(run.ensemble, poses, INTR, "variance")
    with pytest.raises(ValueError, match="no poses"):
        unc.pose_uncertainty(run.ensemble, np.zeros((0, 4, 4)), INTR)
    with pytest.raises(ValueError, match="NaN"):
        unc.pose_uncertainty(run.ensemble, np.full((4, 4), np.nan), INTR)
    with pytest.raises(ValueError, match="with_weights"):
        r = run.ensemble.render(poses[:1], INTR, n_samples=8)
        unc.pixel_uncertainty(r, "entropy")
    with pytest.raises(ValueError, match="positive"):
        unc.sphere_poses(4, -1.0)
    far = unc.sphere_poses(4, 50.0, seed=0)  # the object is far outside the view: nothing to see
    with pytest.raises(ValueError, match="nothing to normalise"):
        unc.normaliser(run.ensemble, Intrinsics(4, 4, 2.0), radius=50.0, n=4)
    assert far.shape == (4, 4, 4)


def _two_member_render() -> EnsembleRender:
    """Two members, one image of two rays (pixels), two samples per ray, every number chosen by hand."""
    rgb = torch.tensor([[[[[1.0, 0.0, 0.0], [0.2, 0.4, 0.6]]]],   # member 0: ray 0 red, ray 1 grey-blue
                        [[[[0.0, 0.0, 0.0], [0.2, 0.4, 0.6]]]]])  # member 1: ray 0 black, ray 1 the same
    depth = torch.tensor([[[[1.0, 2.0]]], [[[3.0, 2.0]]]])
    weights = torch.tensor([[[[[0.5, 0.4], [0.1, 0.1]]]],   # member 0: ray 0 stops (0.9), ray 1 mostly passes
                            [[[[0.3, 0.4], [0.1, 0.3]]]]])  # member 1: ray 0 0.7, ray 1 0.4
    return EnsembleRender(rgb, depth, weights.sum(-1), weights)  # opacity O_k = sum of the weights


class _FixedRender:
    """An ensemble-like object whose every render is the hand-built one (the measures' inputs known)."""

    half_size = 0.05

    def __init__(self, render: EnsembleRender) -> None:
        self.r, self.asked = render, []

    def render(self, poses, intr, n_samples=None, with_weights=False):
        self.asked.append(with_weights)
        return EnsembleRender(self.r.rgb, self.r.depth, self.r.opacity, self.r.weights if with_weights else None)


def test_the_masked_measures_by_hand_on_two_members_and_two_rays():
    r = _two_member_render()
    everywhere = np.ones((1, 2), bool)
    # mean opacity over the members: ray 0 (0.9 + 0.7) / 2 = 0.8, ray 1 (0.2 + 0.4) / 2 = 0.3
    # epistemic (Suenderhauf et al.): 1 - mean_k O_k, the probability that the ray does not terminate
    epistemic = [1.0 - 0.8, 1.0 - 0.3]
    np.testing.assert_allclose(unc.pixel_uncertainty(r, "epistemic", everywhere)[0, 0].numpy(), epistemic, atol=1e-6)
    # eq. (3): mu = (0.5, 0, 0) on ray 0, each member 0.5 away in red: (0.25 + 0.25) / 2; ray 1: members agree
    rgb_var = [0.25, 0.0]
    np.testing.assert_allclose(unc.pixel_uncertainty(r, "rgb")[0, 0].numpy(), rgb_var, atol=1e-6)
    total = [rgb_var[0] + epistemic[0], rgb_var[1] + epistemic[1]]  # "total" = "rgb" + "epistemic"
    np.testing.assert_allclose(unc.pixel_uncertainty(r, "total", everywhere)[0, 0].numpy(), total, atol=1e-6)
    # depth: the (population) variance over the members, ((1 - 2)^2 + (3 - 2)^2) / 2 = 1 and 0; never masked
    np.testing.assert_allclose(unc.pixel_uncertainty(r, "depth")[0, 0].numpy(), [1.0, 0.0], atol=1e-6)
    # entropy (Lee et al.) of the ensemble-mean ray's termination: ray 0 weights (0.4, 0.4), miss 0.2;
    # ray 1 weights (0.1, 0.2), miss 0.7
    ent = [-(2 * 0.4 * np.log(0.4) + 0.2 * np.log(0.2)), -(0.1 * np.log(0.1) + 0.2 * np.log(0.2) + 0.7 * np.log(0.7))]
    np.testing.assert_allclose(unc.pixel_uncertainty(r, "entropy", everywhere)[0, 0].numpy(), ent, rtol=1e-5)
    # without a mask, the model's own one: mean opacity > 0.5, so ray 0 only (0.8 in, 0.3 out)
    for measure, full in (("epistemic", epistemic), ("total", total), ("entropy", ent)):
        np.testing.assert_allclose(unc.pixel_uncertainty(r, measure)[0, 0].numpy(), [full[0], 0.0], rtol=1e-5)
    # the caller's mask wins over the model's: ray 1 only
    only_1 = np.array([[False, True]])
    np.testing.assert_allclose(unc.pixel_uncertainty(r, "epistemic", only_1)[0, 0].numpy(), [0.0, 0.7], atol=1e-6)


def test_entropy_is_of_the_mean_ray_not_the_mean_of_the_members_entropies():
    # two confident members that disagree: member 0 stops at sample 0, member 1 at sample 1.
    # Each member's own entropy is 0; the mean ray's termination is 1/2, 1/2, miss 0: entropy ln 2.
    weights = torch.tensor([[[[[1.0, 0.0]]]], [[[[0.0, 1.0]]]]])
    r = EnsembleRender(torch.zeros(2, 1, 1, 1, 3), torch.zeros(2, 1, 1, 1), weights.sum(-1), weights)
    assert float(unc.pixel_uncertainty(r, "entropy")[0, 0, 0]) == pytest.approx(np.log(2.0), rel=1e-5)
    # epistemic: both rays terminate, nothing is unknown
    assert float(unc.pixel_uncertainty(r, "epistemic")[0, 0, 0]) == pytest.approx(0.0, abs=1e-7)


def test_pose_scores_of_every_measure_are_the_hand_computed_sums_over_the_rays():
    fixed = _FixedRender(_two_member_render())
    intr = Intrinsics(2, 1, 45.0)
    pose = unc.sphere_poses(1, 0.3, seed=None)
    everywhere = np.ones((1, 1, 2), bool)
    expected = {"rgb": 0.25, "depth": 1.0, "epistemic": 0.2 + 0.7, "total": 0.45 + 0.7,
                "entropy": -(2 * 0.4 * np.log(0.4) + 0.2 * np.log(0.2))
                - (0.1 * np.log(0.1) + 0.2 * np.log(0.2) + 0.7 * np.log(0.7))}
    for measure, score in expected.items():
        res = unc.pose_uncertainty(fixed, pose, intr, measure, mask=everywhere)
        assert res.scores.shape == (1,) and res.scores[0] == pytest.approx(score, rel=1e-5), measure
        assert fixed.asked[-1] == (measure == "entropy")  # only entropy asks for the ray weights
    # the model's own mask (ray 0 only) for the masked measures; rgb and depth are never masked
    assert unc.pose_uncertainty(fixed, pose, intr, "epistemic").scores[0] == pytest.approx(0.2, rel=1e-5)
    assert unc.pose_uncertainty(fixed, pose, intr, "depth").scores[0] == pytest.approx(1.0, rel=1e-5)
