"""Uncertainty: eq. (3)-(5), the Table II ablations, masking and normalisation."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from actnerf_lite import uncertainty as unc
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.ensemble import EnsembleRender
from actnerf_lite.training import fit_object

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
