"""Pinhole cameras and rays (torch).

Camera frame: +x right, +y up, looking along -z (MuJoCo / OpenGL). Image row 0 is the top of the
image, as ``mujoco.Renderer`` returns it. Ray directions are unit vectors, so a ray parameter
``t`` is a distance in metres along the ray (not the z-depth MuJoCo's depth buffer gives; see
:func:`zdepth_to_ray_depth`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from actnerf_lite.constants import CAMERA_FOVY_DEG


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with square pixels, defined like MuJoCo's by its vertical field of view."""

    width: int
    height: int
    fovy_deg: float = CAMERA_FOVY_DEG

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 1.0 < self.fovy_deg < 179.0:
            raise ValueError(f"fovy_deg must be between 1 and 179 degrees, got {self.fovy_deg}")

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.height / np.tan(np.radians(self.fovy_deg) / 2.0)

    @property
    def K(self) -> np.ndarray:
        """3x3 calibration matrix (OpenCV layout, for reference)."""
        f = self.focal
        return np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1.0]])

    def scaled(self, width: int, height: int | None = None) -> "Intrinsics":
        """The same field of view at another resolution."""
        return Intrinsics(width, height if height is not None else width, self.fovy_deg)


def camera_directions(intr: Intrinsics, device: torch.device | str = "cpu") -> torch.Tensor:
    """Unit ray directions in the camera frame for every pixel centre, shape (H, W, 3)."""
    f = intr.focal
    u = (torch.arange(intr.width, device=device, dtype=torch.float32) + 0.5 - intr.width / 2) / f
    v = (torch.arange(intr.height, device=device, dtype=torch.float32) + 0.5 - intr.height / 2) / f
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    d = torch.stack([uu, -vv, -torch.ones_like(uu)], dim=-1)
    return d / d.norm(dim=-1, keepdim=True)


def rays_from_poses(
    poses: np.ndarray | torch.Tensor, intr: Intrinsics, device: torch.device | str = "cpu"
) -> tuple[torch.Tensor, torch.Tensor]:
    """World-frame rays for a batch of camera-to-world poses.

    Args:
        poses: (B, 4, 4) or (4, 4) camera-to-world matrices.
        intr: the camera's intrinsics.
    Returns:
        origins, directions: each (B, H, W, 3) float32; directions are unit length.
    """
    P = torch.as_tensor(np.asarray(poses) if not isinstance(poses, torch.Tensor) else poses,
                        dtype=torch.float32, device=device)
    if P.ndim == 2:
        P = P[None]
    if P.shape[-2:] != (4, 4):
        raise ValueError(f"poses must be (B, 4, 4), got {tuple(P.shape)}")
    if not torch.isfinite(P).all():
        raise ValueError("camera poses contain NaN or inf")
    d_cam = camera_directions(intr, device)  # H, W, 3
    R = P[:, :3, :3]  # B, 3, 3
    dirs = torch.einsum("bij,hwj->bhwi", R, d_cam)
    origins = P[:, None, None, :3, 3].expand_as(dirs)
    return origins, dirs


def rays_from_pose_tensor(poses: torch.Tensor, intr: Intrinsics) -> tuple[torch.Tensor, torch.Tensor]:
    """Differentiable variant of :func:`rays_from_poses` (keeps the autograd graph of ``poses``)."""
    d_cam = camera_directions(intr, poses.device)
    dirs = torch.einsum("bij,hwj->bhwi", poses[:, :3, :3], d_cam)
    return poses[:, None, None, :3, 3].expand_as(dirs), dirs


def zdepth_to_ray_depth(zdepth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Convert a z-buffer depth image (distance along the camera axis, as MuJoCo renders it) to
    the distance along each pixel's ray, which is what volume rendering's ``D`` measures."""
    d = camera_directions(intr).numpy()
    return zdepth / np.abs(d[..., 2])


def ray_depth_to_zdepth(ray_depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Inverse of :func:`zdepth_to_ray_depth`."""
    d = camera_directions(intr).numpy()
    return ray_depth * np.abs(d[..., 2])


def project_points(points_world: np.ndarray, T_world_cam: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Pixel coordinates (u = column, v = row, float) of world points, shape (N, 2); NaN behind the camera."""
    T_cam_world = np.linalg.inv(T_world_cam)
    p = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = -p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.focal * p[:, 0] / z + intr.width / 2
        v = -intr.focal * p[:, 1] / z + intr.height / 2
    uv = np.stack([u, v], axis=1)
    uv[z <= 1e-6] = np.nan
    return uv
