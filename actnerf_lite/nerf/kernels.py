"""Compiled loops (numba) for the two steps of training that tensor operations do badly on a CPU.

- :func:`scatter_rows`: the table's gradient, ``grad_table[idx[p, k]] += w[p, k] * grad[p]``
  (the backward of the trilinear read), and in the same pass, when points move, the gradient of
  the trilinear weights. As tensor operations this is eight ``index_add_`` calls
  over (samples, channels) products; one loop over the samples does it several times faster.
- :func:`occupied`: which samples lie in occupied cells (the empty-space skipping test), one
  pass instead of eight tensor operations over every sample of every ray.
- :func:`composite_forward` / :func:`composite_backward`: the quadrature of eq. (1)-(2) along
  each ray and its gradient, one ray at a time with its running sums, instead of a float64
  cumulative sum and a dozen gathers and scatters over all samples.

Each loop visits the samples in order and adds in that order, so its result is the same bytes on
every run. numba is optional: without it (or with ``ACTNERF_KERNELS=0``) the callers take their
tensor-operation path, which gives the same numbers to float32 rounding (tests/test_kernels.py).
The loops are compiled on first use (a few seconds) and cached next to this file when it is
writable.
"""
from __future__ import annotations

import os

import numpy as np

try:  # optional: everything runs without it, on tensor operations
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None


def available() -> bool:
    """Whether the compiled loops run: numba importable and ``ACTNERF_KERNELS`` not ``0``."""
    return numba is not None and os.environ.get("ACTNERF_KERNELS", "1") != "0"


def _jit(fn):
    """``fn`` compiled by numba on its first call (cached on disk where possible); ``fn`` itself,
    uncompiled, where numba is absent (the callers then take their tensor path instead)."""
    return numba.njit(cache=True, nogil=True)(fn) if numba is not None else fn


def _scatter_rows(out, idx, w, grad, table, dots, want_out, want_dots):  # pragma: no cover - compiled
    """With ``want_out``, out[idx[p, k]] += w[p, k] * grad[p] for every sample p and corner k, in
    order; with ``want_dots``, dots[p, k] = <table[idx[p, k]], grad[p]> (the gradient of the
    trilinear weights, for moving points), read in the same pass over the rows."""
    P, K = idx.shape
    C = grad.shape[1]
    for p in range(P):
        for k in range(K):
            r = idx[p, k]
            wk = w[p, k]
            if want_out:
                for c in range(C):
                    out[r, c] += wk * grad[p, c]
            if want_dots:
                s = 0.0
                for c in range(C):
                    s += table[r, c] * grad[p, c]
                dots[p, k] = s


def _composite_forward(alpha, rgb, t, starts, out_rgb, out_depth, out_opacity, weights):  # pragma: no cover
    """Eq. (1)-(2) along each ray: samples ``starts[r]:starts[r + 1]`` of ray r, every member;
    ``alpha`` = 1 - exp(-sigma delta), computed beforehand (vectorised)."""
    n_rays = starts.shape[0] - 1
    M = alpha.shape[1]
    for r in range(n_rays):
        for m in range(M):
            trans = 1.0
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            dep = 0.0
            op = 0.0
            for p in range(starts[r], starts[r + 1]):
                a = alpha[p, m]
                w = trans * a
                weights[p, m] = w
                c0 += w * rgb[p, m, 0]
                c1 += w * rgb[p, m, 1]
                c2 += w * rgb[p, m, 2]
                dep += w * t[p]
                op += w
                trans *= 1.0 - a
            out_rgb[m, r, 0] = c0
            out_rgb[m, r, 1] = c1
            out_rgb[m, r, 2] = c2
            out_depth[m, r] = dep
            out_opacity[m, r] = op


def _composite_backward(alpha, sigma, rgb, t, delta, starts, out_rgb, out_depth, out_opacity, g_rgb, g_depth,
                        g_opacity, g_weights, has_gw, g_sigma, g_col, g_delta):  # pragma: no cover - compiled
    """The gradient of :func:`_composite_forward`: with T_{i+1} the transmittance after sample i
    and X_{<=i} the running sum of a composited quantity X, dX/dtau_i = T_{i+1} x_i - (X - X_{<=i}).
    A gradient ``g_weights`` of the weights themselves (``has_gw``) enters as one more such
    quantity, Q = sum_i w_i g_i."""
    n_rays = starts.shape[0] - 1
    M = sigma.shape[1]
    for r in range(n_rays):
        for m in range(M):
            gr0 = g_rgb[m, r, 0]
            gr1 = g_rgb[m, r, 1]
            gr2 = g_rgb[m, r, 2]
            gd = g_depth[m, r]
            go = g_opacity[m, r]
            C0 = out_rgb[m, r, 0]
            C1 = out_rgb[m, r, 1]
            C2 = out_rgb[m, r, 2]
            D = out_depth[m, r]
            Op = out_opacity[m, r]
            Q = 0.0
            if has_gw:
                trans = 1.0
                for p in range(starts[r], starts[r + 1]):
                    Q += trans * alpha[p, m] * g_weights[p, m]
                    trans *= 1.0 - alpha[p, m]
            trans = 1.0
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            ad = 0.0
            ao = 0.0
            aq = 0.0
            for p in range(starts[r], starts[r + 1]):
                a = alpha[p, m]
                w = trans * a
                t_next = trans * (1.0 - a)
                x0 = rgb[p, m, 0]
                x1 = rgb[p, m, 1]
                x2 = rgb[p, m, 2]
                a0 += w * x0
                a1 += w * x1
                a2 += w * x2
                ad += w * t[p]
                ao += w
                dtau = (gr0 * (t_next * x0 - (C0 - a0)) + gr1 * (t_next * x1 - (C1 - a1))
                        + gr2 * (t_next * x2 - (C2 - a2)) + gd * (t_next * t[p] - (D - ad))
                        + go * (t_next - (Op - ao)))
                if has_gw:
                    gw = g_weights[p, m]
                    aq += w * gw
                    dtau += gw * t_next - (Q - aq)
                g_sigma[p, m] = dtau * delta[p]
                g_delta[p] += dtau * sigma[p, m]
                g_col[p, m, 0] = w * gr0
                g_col[p, m, 1] = w * gr1
                g_col[p, m, 2] = w * gr2
                trans = t_next


def _occupied(pts, occupancy, res, half_size, out):  # pragma: no cover - compiled
    """out[p] = whether point p lies inside the cube [-h, h]^3 and in an occupied cell of the
    (res^3,) grid, in float32 like the tensor path (``VoxelEnsembleField.occupied``)."""
    one = np.float32(1.0)
    half = np.float32(0.5)
    fres = np.float32(res)
    for p in range(pts.shape[0]):
        x = pts[p, 0]
        y = pts[p, 1]
        z = pts[p, 2]
        if abs(x) > half_size or abs(y) > half_size or abs(z) > half_size:
            out[p] = False
            continue
        cx = min(int((x / half_size + one) * half * fres), res - 1)
        cy = min(int((y / half_size + one) * half * fres), res - 1)
        cz = min(int((z / half_size + one) * half * fres), res - 1)
        out[p] = occupancy[(cz * res + cy) * res + cx]


scatter_rows = _jit(_scatter_rows)
occupied = _jit(_occupied)
composite_forward = _jit(_composite_forward)
composite_backward = _jit(_composite_backward)

