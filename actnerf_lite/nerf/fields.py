"""Radiance fields with a leading ensemble dimension.

The default field is a dense voxel grid (density + RGB per member) read by trilinear
interpolation, chosen by measurement over a hash grid and a positional-encoding MLP (see the
benchmark and README): it trains to the same PSNR in a fraction of the time on a CPU and renders
far faster than a pure-torch hash grid (benchmarks/timings/results/README.md), which matters when
hundreds of candidate views are scored.

All M members share one table of shape (R^3, 4M), channels last: column ``k`` is member ``k``'s
density logit and columns ``M + 3k .. M + 3k + 2`` its colour logits. One interpolation call then
reads every member at once, so the trilinear weights are computed once per point.
Colours are view-independent: the kit's objects are rendered with pose-invariant (unlit) colour,
so a view-direction input would only add variance.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from actnerf_lite.nerf import kernels


def _corner_offsets(R: int, device: torch.device) -> torch.Tensor:
    """Offsets of a cell's 8 corners in the flattened (z, y, x) table of resolution R."""
    return torch.tensor([(dz * R + dy) * R + dx for dz in (0, 1) for dy in (0, 1) for dx in (0, 1)],
                        device=device)


class _WeightedRows(torch.autograd.Function):
    """``out[p] = sum_k w[p, k] table[idx[p, k]]``, forward by ``embedding_bag``.

    The backward scatters the gradient into the table by the compiled loop of
    :mod:`actnerf_lite.nerf.kernels` (or, without it, one ``index_add_`` per corner, which is
    still ~3x faster on a CPU than ``embedding_bag``'s own backward, which sorts the indices
    first), and computes the gradient of the weights (used when points move, e.g. in pose
    recovery) only when asked for. With a ``sink`` (a zeroed tensor shaped like the table) the
    table's gradient is added into it instead of into a fresh tensor, and none is returned:
    training reuses one buffer rather than paying for a new 20 MB of zeroed pages every step.
    """

    @staticmethod
    def forward(ctx, table: torch.Tensor, idx: torch.Tensor, w: torch.Tensor,
                sink: torch.Tensor | None = None) -> torch.Tensor:
        ctx.save_for_backward(table, idx, w)
        ctx.sink = sink
        return F.embedding_bag(idx, table, per_sample_weights=w, mode="sum")

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        table, idx, w = ctx.saved_tensors
        grad_table = grad_w = None
        grad = grad.contiguous()
        compiled = kernels.available() and table.device.type == "cpu" and table.dtype == torch.float32
        want_table, want_w = ctx.needs_input_grad[0], ctx.needs_input_grad[2]
        out = None
        if want_table:
            out = ctx.sink if ctx.sink is not None else torch.zeros_like(table)
        if compiled:
            grad_w = torch.empty_like(w) if want_w else w.new_empty(1, 1)
            kernels.scatter_rows(out.numpy() if want_table else table.new_empty(1, 1).numpy(), idx.numpy(),
                                 w.detach().contiguous().numpy(), grad.numpy(), table.detach().numpy(),
                                 grad_w.numpy(), want_table, want_w)
            grad_w = grad_w if want_w else None
        else:
            if want_table:
                for k in range(idx.shape[1]):
                    out.index_add_(0, idx[:, k], grad * w[:, k:k + 1])
            if want_w:
                grad_w = torch.stack([(F.embedding(idx[:, k], table) * grad).sum(-1) for k in range(idx.shape[1])], 1)
        grad_table = out if want_table and ctx.sink is None else None
        return grad_table, None, grad_w, None


def trilinear(table: torch.Tensor, x: torch.Tensor, resolution: int,
              grad_sink: torch.Tensor | None = None) -> torch.Tensor:
    """Trilinear interpolation of a (R^3, C) table at points ``x`` (P, 3) in ``[-1, 1]^3``.

    Corner ``(0, 0, 0)`` sits at -1 and corner ``R - 1`` at +1 (``align_corners=True``). A weighted
    sum of 8 rows per point (``embedding_bag``): on a CPU this is much faster than ``grid_sample``
    in 3-D with many channels, forward and backward (benchmarks/timings/results/README.md).
    Differentiable in ``table`` and ``x``; with ``grad_sink`` the table's gradient is added into
    that tensor instead (see :class:`_WeightedRows`).
    """
    R = resolution
    u = ((x.clamp(-1.0, 1.0) + 1.0) * 0.5 * (R - 1))
    u0 = u.detach().floor().clamp_(0, R - 2)
    f = u - u0
    i0 = u0.long()
    base = (i0[:, 2] * R + i0[:, 1]) * R + i0[:, 0]
    idx = base[:, None] + _corner_offsets(R, x.device)[None]
    fz, fy, fx = f[:, 2:3], f[:, 1:2], f[:, 0:1]
    wz = torch.cat([1 - fz, fz], 1)[:, :, None, None]
    wy = torch.cat([1 - fy, fy], 1)[:, None, :, None]
    wx = torch.cat([1 - fx, fx], 1)[:, None, None, :]
    w = (wz * wy * wx).reshape(-1, 8)
    return _WeightedRows.apply(table, idx, w, grad_sink)


class VoxelEnsembleField(torch.nn.Module):
    """M voxel-grid radiance fields over the cube ``[-h, h]^3``.

    Args:
        members: ensemble size M.
        resolution: voxels per side R.
        half_size: h, half the side of the modelled cube (metres).
        seed: base seed; member ``k`` is initialised from its own generator (``seed``, ``k``);
            None leaves the table at zero for the caller to fill.
        init_bound: half-width of the uniform draws of the colour logits (see :meth:`reset`).
    """

    def __init__(self, members: int = 5, resolution: int = 64, half_size: float = 0.15,
                 seed: int | None = 0, init_bound: float = 2.5) -> None:
        super().__init__()
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        if resolution < 4:
            raise ValueError(f"resolution must be >= 4, got {resolution}")
        if not (half_size > 0 and math.isfinite(half_size)):
            raise ValueError(f"half_size must be a positive number of metres, got {half_size}")
        self.members = members
        self.resolution = resolution
        self.half_size = float(half_size)
        self.init_bound = init_bound
        # density scale: a logit of 0 makes one voxel ~50 % opaque
        self.sigma_scale = resolution / (2.0 * half_size)
        self.table = torch.nn.Parameter(torch.empty(resolution**3, 4 * members))
        # coarse occupancy (cells of 2 voxels): samples in empty cells are skipped entirely
        self.occ_res = max(resolution // 2, 2)
        self.register_buffer("occupancy", torch.ones(self.occ_res**3, dtype=torch.bool))
        #: while set (by training), the table's gradient is added into this tensor (trilinear's grad_sink)
        self.grad_sink: torch.Tensor | None = None
        if seed is None:
            torch.nn.init.zeros_(self.table)
        else:
            self.reset(seed)

    def grid(self) -> torch.Tensor:
        """The table as a (R, R, R, 4M) grid indexed [z, y, x, channel] (a view, no copy)."""
        R = self.resolution
        return self.table.view(R, R, R, 4 * self.members)

    @torch.no_grad()
    def reset(self, seed: int) -> None:
        """Distinct random initialisation per member.

        The paper gives each member its own Xavier-uniform draw of the network weights. A voxel
        grid has no fan-in, so we draw each member's colour logits uniformly in
        ``[-init_bound, init_bound]`` on a coarse 6^3 lattice (low spatial frequency, so that never
        observed faces get a smooth but member-specific colour), upsample trilinearly and add a
        small uniform fine-scale draw. Densities start nearly empty (logit -5 +- 0.5).
        """
        M, R = self.members, self.resolution
        grid = self.grid()
        for k in range(M):
            g = torch.Generator().manual_seed(int(seed) * 1009 + k)
            coarse = (torch.rand(1, 3, 6, 6, 6, generator=g) * 2 - 1) * self.init_bound
            colour = F.interpolate(coarse, size=(R, R, R), mode="trilinear", align_corners=True)[0]
            colour += (torch.rand(3, R, R, R, generator=g) * 2 - 1) * 0.25
            density = -5.0 + (torch.rand(R, R, R, generator=g) * 2 - 1) * 0.5
            grid[..., k] = density
            grid[..., M + 3 * k: M + 3 * k + 3] = colour.permute(1, 2, 3, 0)

    def density_grid(self, member: int | None = None) -> torch.Tensor:
        """Densities (1/m) indexed [z, y, x] of one member, or their mean when ``member`` is None."""
        sig = self.density_grid_all()
        return sig.mean(-1) if member is None else sig[..., member]

    @torch.no_grad()
    def update_occupancy(self, min_alpha: float = 0.05, allowed: torch.Tensor | None = None) -> float:
        """Mark the cells where some member's density makes one voxel at least ``min_alpha`` opaque,
        dilated by one cell so that surfaces can still move, and (when given) only among the
        ``allowed`` cells (Ro^3,) bool, e.g. those that no view saw as background.
        Returns the occupied share."""
        Ro = self.occ_res
        thr = -math.log(1.0 - min_alpha) * self.sigma_scale  # sigma giving that alpha over a voxel
        dens = self.density_grid_all().amax(-1)[None, None]  # (1, 1, R, R, R)
        cells = F.adaptive_max_pool3d(dens, Ro) > thr
        cells = (F.max_pool3d(cells.float(), 3, stride=1, padding=1) > 0).view(-1)
        self.occupancy.copy_(cells if allowed is None else cells & allowed)
        return float(self.occupancy.float().mean())

    def cell_centres(self) -> torch.Tensor:
        """Object-frame centres of the occupancy cells, (Ro^3, 3) in the table's [z, y, x] order."""
        Ro = self.occ_res
        c = (torch.arange(Ro, dtype=torch.float32) + 0.5) / Ro * 2.0 - 1.0
        z, y, x = torch.meshgrid(c, c, c, indexing="ij")
        return torch.stack([x, y, z], -1).view(-1, 3) * self.half_size

    def occupied(self, pts: torch.Tensor) -> torch.Tensor:
        """Whether each point (P, 3) lies inside the cube and in an occupied cell."""
        Ro = self.occ_res
        if kernels.available() and pts.device.type == "cpu" and pts.dtype == torch.float32:
            out = torch.empty(pts.shape[0], dtype=torch.bool)
            kernels.occupied(pts.detach().contiguous().numpy(), self.occupancy.numpy(), Ro,
                             np.float32(self.half_size), out.numpy())
            return out
        c = ((pts / self.half_size + 1.0) * 0.5 * Ro).long().clamp_(0, Ro - 1)
        inside = (pts.abs() <= self.half_size).all(dim=-1)
        return inside & self.occupancy[(c[:, 2] * Ro + c[:, 1]) * Ro + c[:, 0]]

    def density_grid_all(self) -> torch.Tensor:
        """Densities (1/m) of all members, (R, R, R, M)."""
        return F.softplus(self.grid()[..., : self.members].detach()) * self.sigma_scale

    def query(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Densities (P, M) and colours (P, M, 3) at object-frame points (P, 3) inside the cube,
        samples first (what the renderer composites); points outside read the boundary voxels."""
        M = self.members
        out = trilinear(self.table, pts / self.half_size, self.resolution, self.grad_sink)  # (P, 4M)
        density, colour = out.split([M, 3 * M], dim=1)
        # softplus on a strided view runs ~7x slower than on a contiguous copy (torch 2.13, CPU)
        return F.softplus(density.contiguous()) * self.sigma_scale, torch.sigmoid(colour).view(-1, M, 3)

    def forward(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Densities (M, P) and colours (M, P, 3) at object-frame points (P, 3); empty outside the cube."""
        sigma, rgb = self.query(pts)
        inside = (pts.abs() <= self.half_size).all(dim=-1)
        return (sigma * inside[:, None]).T, rgb.transpose(0, 1)

    @torch.no_grad()
    def mean_member(self) -> "VoxelEnsembleField":
        """A one-member field holding the members' mean density and mean colour (same grid and
        occupancy): where the members agree, it renders the ensemble-mean image at 1/M the cost."""
        M = self.members
        out = VoxelEnsembleField(1, self.resolution, self.half_size, seed=None, init_bound=self.init_bound)
        table = self.table.detach()
        sigma = F.softplus(table[:, :M]).mean(1)
        colour = torch.sigmoid(table[:, M:].view(-1, M, 3)).mean(1).clamp(1e-4, 1 - 1e-4)
        out.table[:, 0] = inverse_softplus(sigma)
        out.table[:, 1:] = torch.logit(colour)
        out.occupancy.copy_(self.occupancy)
        return out.to(self.table.device)


def inverse_softplus(y: torch.Tensor, floor: float = 1e-6) -> torch.Tensor:
    """``x`` with ``softplus(x) = y`` (y clamped to at least ``floor``)."""
    y = y.clamp_min(floor)
    return y + torch.log(-torch.expm1(-y))
