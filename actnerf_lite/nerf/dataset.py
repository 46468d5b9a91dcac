"""Training views in the object's frame.

Each view is (rgb, mask, camera pose in the object frame, intrinsics). The simulator knows the
camera in the world frame and the robot believes it knows the object's pose ``T_world_obj``;
:meth:`ViewDataset.add_world` maps one through the other, so a flip only changes the belief
``T_world_obj`` and the stored views never need re-expressing.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.geometry import check_finite_pose, invert
from actnerf_lite.nerf.rendering import ray_box_intersect


@dataclass
class View:
    """One training image: rgb float32 (H, W, 3) in [0, 1], mask bool (H, W), T_obj_cam (4, 4).

    Every pixel is object (``mask``), background (``~mask & known``) or unknown (``~known``):
    another body (an arm's link, a gripper) stands between the camera and where the object could
    be, so the pixel says nothing about the object. Unknown pixels add no colour or mask loss and
    carve nothing (:func:`actnerf_lite.perception.occlusion.unknown_pixels` labels them)."""

    rgb: np.ndarray
    mask: np.ndarray
    T_obj_cam: np.ndarray
    intr: Intrinsics
    segmented: bool = True  # when True, pixels outside the mask are set to black for training
    group: int = 0  # pose group: 0 before any flip, k after the k-th (see actnerf_lite.nerf.pose_refinement)
    known: np.ndarray | None = None  # bool (H, W): False where the pixel is unknown (None: all known)

    @property
    def known_mask(self) -> np.ndarray:
        """``known`` as a bool (H, W) array (all True when the view has no unknown pixels)."""
        return np.ones(self.mask.shape, bool) if self.known is None else self.known


@dataclass
class RayBatchPool:
    """All training rays flattened: origins/dirs (R, 3), target rgb (R, 3), mask (R,), and the pose
    group of each ray's view, group (R,) long."""

    origins: torch.Tensor
    dirs: torch.Tensor
    rgb: torch.Tensor
    mask: torch.Tensor
    group: torch.Tensor

    def __len__(self) -> int:
        return self.origins.shape[0]


@dataclass
class ViewDataset:
    """An ordered list of views; append-only during active learning."""

    views: list[View] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.views)

    def add(self, rgb: np.ndarray, mask: np.ndarray, T_obj_cam: np.ndarray, intr: Intrinsics,
            segmented: bool = True, group: int = 0, known: np.ndarray | None = None) -> None:
        """Add one view given in the object frame. ``rgb`` may be uint8 or float in [0, 1];
        ``group`` is its pose group (0: the frame that defines the model); ``known`` (H, W) bool
        marks the pixels that are object or background (None: all of them)."""
        rgb = np.asarray(rgb)
        if rgb.dtype == np.uint8:
            rgb = rgb.astype(np.float32) / 255.0
        rgb = rgb.astype(np.float32)
        mask = np.asarray(mask, dtype=bool)
        if rgb.shape != (intr.height, intr.width, 3) or mask.shape != (intr.height, intr.width):
            raise ValueError(
                f"view size mismatch: rgb {rgb.shape}, mask {mask.shape}, intrinsics "
                f"{intr.height}x{intr.width}")
        if not np.all(np.isfinite(rgb)):
            raise ValueError("image contains NaN or inf")
        T = check_finite_pose(T_obj_cam, "camera pose")
        if int(group) < 0:
            raise ValueError(f"a pose group is a count of flips, >= 0; got {group}")
        if known is not None:
            known = np.asarray(known, dtype=bool)
            if known.shape != mask.shape:
                raise ValueError(f"the known-pixel mask is {known.shape}, the image {mask.shape}")
            known = None if known.all() else known.copy()
        self.views.append(View(rgb, mask & (known if known is not None else True), T.copy(), intr, segmented,
                               int(group), known))

    def add_world(self, rgb: np.ndarray, mask: np.ndarray, T_world_cam: np.ndarray,
                  T_world_obj: np.ndarray, intr: Intrinsics, segmented: bool = True, group: int = 0,
                  known: np.ndarray | None = None) -> None:
        """Add a view whose camera pose is known in the world frame, through the believed object pose."""
        T_obj_cam = invert(check_finite_pose(T_world_obj, "object pose")) @ check_finite_pose(T_world_cam)
        self.add(rgb, mask, T_obj_cam, intr, segmented, group, known)

    def extend(self, rgbs: np.ndarray, masks: np.ndarray, poses: np.ndarray, intr: Intrinsics,
               segmented: bool = True) -> None:
        """Add a batch of views (B, H, W, 3), (B, H, W), (B, 4, 4)."""
        for rgb, mask, T in zip(rgbs, masks, poses):
            self.add(rgb, mask, T, intr, segmented)

    @property
    def poses(self) -> np.ndarray:
        """Camera poses in the object frame, (N, 4, 4)."""
        return np.stack([v.T_obj_cam for v in self.views]) if self.views else np.zeros((0, 4, 4))

    @property
    def groups(self) -> np.ndarray:
        """Each view's pose group, (N,) int."""
        return np.array([v.group for v in self.views], dtype=int)

    def ray_pool(self, half_size: float, device: torch.device | str = "cpu") -> RayBatchPool:
        """Every ray of every view that passes through the modelled cube, flattened (at the stored
        cameras; a pose group's correction of a few millimetres is applied by the trainer).

        Segmented views train on the object with a black background; unsegmented views train on
        the raw image (table, robots and all) with the whole image counted as "object" for the
        opacity term, which is what makes the background's uncertainty leak into the model.
        Unknown pixels (``View.known``) give no ray at all.
        """
        if not self.views:
            raise ValueError("the dataset is empty: add at least one view before fitting")
        chunks = []
        for v in self.views:
            o, d = rays_from_poses(v.T_obj_cam, v.intr, device)
            o, d = o.reshape(-1, 3), d.reshape(-1, 3)
            rgb = torch.as_tensor(v.rgb, device=device).reshape(-1, 3)
            mask = torch.as_tensor(v.mask, device=device).reshape(-1)
            if v.segmented:
                rgb = rgb * mask[:, None]
            else:
                mask = torch.ones_like(mask)
            _, _, hit = ray_box_intersect(o, d, half_size)
            if v.known is not None:
                hit = hit & torch.as_tensor(v.known, device=device).reshape(-1)
            group = torch.full((int(hit.sum()),), v.group, dtype=torch.long, device=device)
            chunks.append((o[hit], d[hit], rgb[hit], mask[hit], group))
        cat = [torch.cat(parts) for parts in zip(*chunks)]
        return RayBatchPool(cat[0], cat[1], cat[2], cat[3].float(), cat[4])
