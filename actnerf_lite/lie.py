"""Rotation-vector and pose increments in torch (differentiable, batched): the planner's gradient
refinement and the pose recovery's Adam both optimise a 6-vector (translation, rotation vector)."""
from __future__ import annotations

import torch


def skew(w: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric matrices ``[w]_x`` (..., 3, 3) of vectors (..., 3): ``[w]_x v = w x v``."""
    z = torch.zeros_like(w[..., 0])
    return torch.stack([torch.stack([z, -w[..., 2], w[..., 1]], -1),
                        torch.stack([w[..., 2], z, -w[..., 0]], -1),
                        torch.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def exp_so3(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues; smooth at 0)."""
    theta = torch.sqrt((w * w).sum(-1) + 1e-12)[..., None, None]
    K = skew(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + torch.sin(theta) / theta * K + (1 - torch.cos(theta)) / theta**2 * (K @ K)


def pose_increment(xi: torch.Tensor) -> torch.Tensor:
    """Poses (B, 4, 4) ``[exp([w]) | t]`` of increments (B, 6) = (translation t, rotation vector w)."""
    top = torch.cat([exp_so3(xi[:, 3:]), xi[:, :3, None]], -1)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=xi.dtype, device=xi.device).expand(len(xi), 1, 4)
    return torch.cat([top, bottom], 1)
