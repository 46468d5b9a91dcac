"""The compiled loops (actnerf_lite.nerf.kernels) against the tensor operations they replace.

Each compiled path must give the tensor path's outputs and gradients to float32 rounding, the same
bytes when run twice, and training must fall back to the tensor path when the loops are off.
"""
from __future__ import annotations

import pytest
import torch

from actnerf_lite.nerf import kernels
from actnerf_lite.nerf.fields import VoxelEnsembleField, trilinear
from actnerf_lite.nerf.rendering import composite_packed, composite_packed_tensors, render_rays

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed (pip install numba)")


def _packed_samples(K: int = 2000, M: int = 3, R: int = 150, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    ray = torch.sort(torch.randint(0, R - 5, (K,), generator=g))[0] + 5  # rays 0-4 have no sample
    sigma = (torch.rand(K, M, generator=g) * 40).requires_grad_()
    rgb = torch.rand(K, M, 3, generator=g).requires_grad_()
    t = torch.rand(K, generator=g).requires_grad_()
    delta = (torch.rand(K, generator=g) * 0.02).requires_grad_()
    return sigma, rgb, t, delta, ray, R


def _compiled(monkeypatch, on: bool) -> None:
    monkeypatch.setenv("ACTNERF_KERNELS", "1" if on else "0")


def test_composite_loop_matches_the_tensor_quadrature_and_its_gradient(monkeypatch):
    sigma, rgb, t, delta, ray, R = _packed_samples()
    K, M = sigma.shape
    g = torch.Generator().manual_seed(1)
    upstream = [torch.randn(M, R, 3, generator=g), torch.randn(M, R, generator=g), torch.randn(M, R, generator=g),
                torch.randn(K, M, generator=g)]  # every output is used, the weights too (ActiveNeRF's loss)
    results = []
    for on in (False, True):
        _compiled(monkeypatch, on)
        outs = composite_packed(sigma, rgb, t, delta, ray, R)
        grads = torch.autograd.grad(outs, [sigma, rgb, t, delta], upstream)
        results.append((outs, grads))
    (ref_out, ref_grad), (out, grad) = results
    for a, b in zip(ref_out, out):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    for a, b in zip(ref_grad, grad):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5 * float(a.abs().max()))
    # an empty ray (no sample) renders black with zero opacity
    hit = torch.bincount(ray, minlength=R) > 0
    assert (~hit).any()
    assert float(out[2][:, ~hit].abs().max()) == 0.0


def test_composite_loop_without_the_weights_gradient_matches_too(monkeypatch):
    sigma, rgb, t, delta, ray, R = _packed_samples(seed=3)
    results = []
    for on in (False, True):
        _compiled(monkeypatch, on)
        out_rgb, _, opacity, _ = composite_packed(sigma, rgb, t, delta, ray, R)
        loss = (out_rgb ** 2).sum() + opacity.sum()  # depth and weights unused: their gradients are None
        results.append(torch.autograd.grad(loss, [sigma, rgb, delta]))
    for a, b in zip(*results):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5 * float(a.abs().max()))


def test_trilinear_backward_scatter_and_weight_gradient_match_index_add(monkeypatch):
    g = torch.Generator().manual_seed(2)
    R, C, P = 12, 7, 3000
    table = torch.randn(R**3, C, generator=g).requires_grad_()
    x = (torch.rand(P, 3, generator=g) * 2.2 - 1.1).requires_grad_()  # some outside the cube: clamped
    upstream = torch.randn(P, C, generator=g)
    results = []
    for on in (False, True):
        _compiled(monkeypatch, on)
        results.append(torch.autograd.grad(trilinear(table, x, R), [table, x], upstream))
    for a, b in zip(*results):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)
    # the sink receives the table's gradient instead of autograd
    _compiled(monkeypatch, True)
    sink = torch.zeros_like(table)
    out = trilinear(table, x.detach(), R, grad_sink=sink)
    (gx,) = torch.autograd.grad(out, [table], upstream, allow_unused=True, materialize_grads=True)
    assert float(gx.abs().max()) == 0.0
    torch.testing.assert_close(sink, results[0][0], rtol=1e-5, atol=1e-5)


def test_a_training_render_gives_the_same_bytes_twice_and_the_tensor_path_to_rounding(monkeypatch):
    field = VoxelEnsembleField(members=3, resolution=16, half_size=0.1, seed=4)
    with torch.no_grad():
        field.table[:, :3] += 6.0 * torch.rand(field.table.shape[0], 3, generator=torch.Generator().manual_seed(5))
    g = torch.Generator().manual_seed(6)
    origins = torch.randn(500, 3, generator=g) * 0.02 + torch.tensor([0.0, 0.0, 0.4])
    dirs = torch.nn.functional.normalize(-origins + torch.randn(500, 3, generator=g) * 0.03, dim=-1)

    def loss_grad():
        field.table.grad = None
        out = render_rays(field, origins, dirs, field.half_size, 48, jitter=True,
                          generator=torch.Generator().manual_seed(7), with_weights=False)
        loss = (out.rgb ** 2).sum() + out.opacity.sum()
        loss.backward()
        return float(loss), field.table.grad.clone()

    _compiled(monkeypatch, True)
    a, b = loss_grad(), loss_grad()
    assert a[0] == b[0] and torch.equal(a[1], b[1])
    _compiled(monkeypatch, False)
    ref = loss_grad()
    assert a[0] == pytest.approx(ref[0], rel=1e-5)
    torch.testing.assert_close(a[1], ref[1], rtol=1e-4, atol=1e-6 * float(ref[1].abs().max()))


def test_composite_packed_tensors_is_what_the_switch_falls_back_to(monkeypatch):
    sigma, rgb, t, delta, ray, R = _packed_samples(seed=8)
    _compiled(monkeypatch, False)
    assert not kernels.available()
    switched = composite_packed(sigma, rgb, t, delta, ray, R)
    for a, b in zip(switched, composite_packed_tensors(sigma, rgb, t, delta, ray, R)):
        assert torch.equal(a, b)


def test_the_occupancy_test_matches_the_tensor_one_at_cell_borders_and_faces(monkeypatch):
    field = VoxelEnsembleField(members=1, resolution=16, half_size=0.1, seed=0)
    field.occupancy.copy_(torch.rand(field.occ_res**3, generator=torch.Generator().manual_seed(9)) > 0.5)
    edges = (torch.arange(field.occ_res + 1) / field.occ_res * 2 - 1) * 0.1  # cell borders, the faces included
    g = torch.Generator().manual_seed(10)
    pts = torch.cat([torch.rand(20000, 3, generator=g) * 0.24 - 0.12,
                     edges[torch.randint(0, len(edges), (3000, 3), generator=g)]])
    results = []
    for on in (False, True):
        _compiled(monkeypatch, on)
        results.append(field.occupied(pts))
    assert torch.equal(results[0], results[1])
    assert 0.2 < float(results[1].float().mean()) < 0.5
