"""Wrist-camera captures: rgb, z-depth and segmentation ids rendered from the camera pose the arm
reached, the object's and the robot's pixels, and the actuation noise of robustness studies
(``pose_noise=True``), drawn from the workcell's own random stream.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite.cameras import Intrinsics
from actnerf_lite.objects.render import SceneRenderer
from actnerf_lite.robot.arms import site_pose
from actnerf_lite.robot.collision import CellParts

#: Actuation noise on the camera pose for robustness studies (``pose_noise=True``; paper: 7 mm, 3 deg).
SIGMA_POS_M = 0.007
SIGMA_ROT_DEG = 3.0


def sample_pose_noise(rng: np.random.Generator, n: int | None = None, sigma_pos_m: float = SIGMA_POS_M,
                      sigma_rot_deg: float = SIGMA_ROT_DEG) -> np.ndarray:
    """Actuation-noise transforms: translation N(0, sigma_pos) per world axis, rotation vector
    N(0, sigma_rot) per camera axis. Apply as ``T_true = noise_t @ T @ noise_R`` via
    :func:`apply_pose_noise`. Returns (4, 4), or (n, 4, 4) when ``n`` is given."""
    m = 1 if n is None else n
    out = np.tile(np.eye(4), (m, 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(np.radians(rng.normal(0, sigma_rot_deg, (m, 3)))).as_matrix()
    out[:, :3, 3] = rng.normal(0, sigma_pos_m, (m, 3))
    return out[0] if n is None else out


def apply_pose_noise(T_world_cam: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The noisy camera pose: rotation perturbed in the camera frame, position shifted in the world."""
    T = np.array(T_world_cam, float)
    T[..., :3, :3] = T[..., :3, :3] @ noise[..., :3, :3]
    T[..., :3, 3] = T[..., :3, 3] + noise[..., :3, 3]
    return T


@dataclass
class Capture:
    """One wrist-camera image. ``T_world_cam`` is the pose the camera reached (forward kinematics
    of the measured joints), the pose the image was taken from (unless the workcell was built with
    ``pose_noise=True``: then the image comes from that pose perturbed by 7 mm / 3 deg)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 z-depth, metres
    seg: np.ndarray  # (H, W) int32 geom ids (-1: background)
    object_mask: np.ndarray  # (H, W) bool, pixels of the object's geoms
    T_world_cam: np.ndarray  # camera-to-world pose reached
    intr: Intrinsics
    arm: str = ""


class WristCameras:
    """The wrist cameras of both arms: one offscreen renderer (created on first use), the image-pose
    noise's stream ``rng``, and ``last_true_cam``, the pose each arm's last capture was rendered
    from (read by :class:`actnerf_lite.robot.truth.Truth`)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, parts: CellParts, intr: Intrinsics,
                 rng: np.random.Generator, pose_noise: bool):
        self.model, self.data, self.parts, self.intr = model, data, parts, intr
        self.rng = rng
        self.pose_noise = bool(pose_noise)
        self.last_true_cam: dict[str, np.ndarray] = {}
        self._renderer: SceneRenderer | None = None

    @property
    def renderer(self) -> SceneRenderer:
        """The offscreen renderer (created on first use)."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.model, self.intr.height, self.intr.width)
        return self._renderer

    def capture(self, arm: str) -> Capture:
        """Render ``arm``'s wrist camera at the pose it reached (perturbed when ``pose_noise``)."""
        mujoco.mj_forward(self.model, self.data)
        T_reached = site_pose(self.data, self.parts.arms[arm].site)
        T_image = apply_pose_noise(T_reached, sample_pose_noise(self.rng)) if self.pose_noise else T_reached
        self.last_true_cam[arm] = T_image
        frame = self.renderer.render(self.data, T_image, self.intr.fovy_deg)
        mask = np.isin(frame.seg, self.parts.object_geoms)
        return Capture(frame.rgb, frame.depth, frame.seg, mask, T_reached, self.intr, arm)

    def robot_pixels(self, cap: Capture) -> np.ndarray:
        """Where a capture shows one of the robots (either arm, hand or fingers), (H, W) bool: the
        pixels where the robot's model at the measured joints is the visible surface, read from the
        renderer's geom ids (:mod:`actnerf_lite.perception.occlusion` turns them into unknown pixels)."""
        return self.parts.is_arm_geom[np.clip(cap.seg, 0, None)] & (cap.seg >= 0)

    def close(self) -> None:
        """Release the renderer's OpenGL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
