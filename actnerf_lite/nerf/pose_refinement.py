"""Refining the re-acquired pose while training: one rigid correction per pose group.

After a flip the robot re-acquires the object's pose (paper IV-D) with a model that has never seen
the face the flip turned up, and every image taken afterwards is stored through that pose. A pose
error of a few degrees then blurs the fusion of old and new images. Joint pose refinement, as in
NeRF-- (Wang et al., 2021) and BARF (Lin et al., ICCV 2021), removes it: the views are split into
*pose groups* (group 0: before any flip, the frame that defines the model; group k: after the k-th
flip), and each group k >= 1 gets one correction ``C_k`` in SE(3), trained with the NeRF by the
same photometric and mask loss. A camera of group k is used at ``C_k @ T_obj_cam``.

One correction per group is exact: all views of a group were stored through the same believed
pose ``B``, so if the truth is ``T``, each view's true camera is ``inv(T) B`` times the stored one.
The corrected belief of the object's world pose is then ``B @ inv(C_k)``
(:func:`corrected_object_pose`).
"""
from __future__ import annotations

import numpy as np
import torch

from actnerf_lite.lie import pose_increment


class GroupCorrections:
    """The trainable corrections ``C_1``, ..., ``C_G`` (group 0 is fixed to the identity), each a 6-vector
    (translation in metres, rotation vector in radians) optimised by its own Adam."""

    def __init__(self, device: torch.device | str = "cpu") -> None:
        self.device = torch.device(device)
        self.xi = torch.zeros(0, 6, device=self.device, requires_grad=True)
        self.optimizer: torch.optim.Adam | None = None

    @property
    def groups(self) -> int:
        """The number of corrected groups G (group 0 not counted)."""
        return int(self.xi.shape[0])

    def ensure(self, groups: int) -> None:
        """Grow to ``groups`` corrected groups (new ones start at the identity)."""
        if groups <= self.groups:
            return
        grown = torch.zeros(groups, 6, device=self.device)
        grown[: self.groups] = self.xi.detach()
        self.xi = grown.requires_grad_(True)
        self.optimizer = self._new_optimizer()

    def _new_optimizer(self) -> torch.optim.Adam:
        return torch.optim.Adam([self.xi], lr=1e-3)  # the lr is set at every step()

    def matrices(self) -> torch.Tensor:
        """``C_g`` for every group, identity first: (G + 1, 4, 4)."""
        eye = torch.eye(4, device=self.device)[None]
        if not self.groups:
            return eye
        return torch.cat([eye, pose_increment(self.xi)], 0)

    def apply(self, origins: torch.Tensor, dirs: torch.Tensor,
              group: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rays (R, 3) of cameras in groups ``group`` (R,) moved to their corrected cameras.

        The per-ray matrices are gathered with ``index_select``, whose backward sums the rays of a
        group in a fixed order. Advanced indexing (``matrices()[group]``) would back-propagate
        through ``index_put_(accumulate=True)``, which on a CPU adds float32 gradients with atomic
        adds from several threads once a batch is large: every one of the thousands of rays of a
        group lands on the same 16 numbers, in an order set by thread timing, so two runs of the
        same seed drifted apart in the 7th digit after the first flip, and more on a busy machine.
        """
        C = torch.index_select(self.matrices(), 0, group)
        R, t = C[:, :3, :3], C[:, :3, 3]
        return (R @ origins[..., None])[..., 0] + t, (R @ dirs[..., None])[..., 0]

    def step(self, lr: float) -> None:
        """One Adam step on the gradient that the last backward left (no-op before any group)."""
        if self.optimizer is None or self.xi.grad is None:
            return
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)

    def numpy(self) -> np.ndarray:
        """``C_g`` as float64 arrays (G + 1, 4, 4)."""
        return self.matrices().detach().cpu().double().numpy()

    def state_dict(self) -> dict:
        return {"xi": self.xi.detach().cpu().clone(),
                "optimizer": self.optimizer.state_dict() if self.optimizer is not None else None}

    def load_state_dict(self, state: dict) -> None:
        xi = state["xi"].to(self.device)
        self.xi = xi.clone().requires_grad_(True)
        self.optimizer = None
        if self.groups:
            self.optimizer = self._new_optimizer()
            if state.get("optimizer") is not None:
                self.optimizer.load_state_dict(state["optimizer"])


def corrected_object_pose(T_world_obj_stored: np.ndarray, correction: np.ndarray) -> np.ndarray:
    """The object's world pose implied by a group's correction ``C``: ``B @ inv(C)``, where ``B`` is
    the believed pose its views were stored through."""
    from actnerf_lite.geometry import invert

    return np.asarray(T_world_obj_stored, float) @ invert(np.asarray(correction, float))
