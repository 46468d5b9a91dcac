"""Offscreen rendering of a MuJoCo scene from arbitrary camera poses: RGB, depth and segmentation.

Camera handling: the model carries one dedicated world camera, :data:`RENDER_CAMERA` (add it to
the spec with :func:`add_render_camera` before compiling). For each frame the renderer writes the
requested pose into ``model.cam_pos/cam_quat/cam_fovy`` and straight into
``data.cam_xpos/cam_xmat`` (so no ``mj_forward`` is needed and the simulation state is untouched),
then renders from that camera. Any pose works, roll included, and the field of view is per frame.

Speed settings: shadows are switched off after every ``update_scene`` and
``model.vis.quality.offsamples`` is set to 0 (no multisampling), which matters a lot on Mesa.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from actnerf_lite.config import GLBackendError
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.geometry import check_finite_pose, quat_wxyz_from_matrix

#: Name of the world camera the renderer moves around.
RENDER_CAMERA = "actnerf_render_camera"

_NO_GL_HELP = (
    "could not create an OpenGL context for offscreen rendering ({err}). "
    "Set MUJOCO_GL=egl before Python imports mujoco (e.g. `export MUJOCO_GL=egl`) and install "
    "libEGL / Mesa (Debian/Ubuntu: `apt-get install libegl1 libgl1-mesa-dri`); on this kind of "
    "machine only egl works, osmesa and glfw do not."
)


@dataclass
class Frame:
    """One rendered view. ``depth`` is MuJoCo's z-depth in metres (distance along the camera axis;
    the far plane on background pixels); ``seg`` holds geom ids, -1 where no geom was hit."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32
    seg: np.ndarray  # (H, W) int32
    T_world_cam: np.ndarray  # (4, 4)


def add_render_camera(spec: mujoco.MjSpec) -> mujoco.MjsCamera:
    """Add the renderer's movable world camera to ``spec`` (call once, before compiling)."""
    return spec.worldbody.add_camera(name=RENDER_CAMERA)


class SceneRenderer:
    """Render ``(rgb, depth, seg)`` frames of a compiled model from any camera pose.

    Wraps a single ``mujoco.Renderer``; use as a context manager or call :meth:`close`.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        self.model = model
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, RENDER_CAMERA)
        if self.cam_id < 0:
            raise ValueError(f"the model has no camera named {RENDER_CAMERA!r}: call "
                             "actnerf_lite.objects.render.add_render_camera(spec) before compiling")
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
        try:
            self._renderer = mujoco.Renderer(model, height, width)
        except Exception as err:  # noqa: BLE001 - any backend failure means the same thing here
            raise GLBackendError(_NO_GL_HELP.format(err=f"{type(err).__name__}: {err}")) from err
        self.height, self.width = height, width

    def set_camera(self, data: mujoco.MjData, T_world_cam: np.ndarray, fovy_deg: float) -> None:
        """Place the render camera at ``T_world_cam`` (camera looks along its -z, +y up)."""
        T = check_finite_pose(T_world_cam, "T_world_cam")
        if T.shape != (4, 4):
            raise ValueError(f"T_world_cam must be a single 4x4 pose, got shape {T.shape}")
        if not 1.0 < fovy_deg < 179.0:
            raise ValueError(f"fovy_deg must be between 1 and 179 degrees, got {fovy_deg}")
        i = self.cam_id
        self.model.cam_pos[i] = T[:3, 3]
        self.model.cam_quat[i] = quat_wxyz_from_matrix(T[:3, :3])
        self.model.cam_fovy[i] = fovy_deg
        data.cam_xpos[i] = T[:3, 3]
        data.cam_xmat[i] = T[:3, :3].ravel()

    def render(self, data: mujoco.MjData, T_world_cam: np.ndarray, fovy_deg: float = CAMERA_FOVY_DEG) -> Frame:
        """Render RGB, z-depth and geom-id segmentation of the current state of ``data``."""
        self.set_camera(data, T_world_cam, fovy_deg)
        r = self._renderer
        r.update_scene(data, camera=self.cam_id)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32, copy=True)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        ids = r.render()
        r.disable_segmentation_rendering()
        seg = np.where(ids[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, ids[..., 0], -1).astype(np.int32)
        return Frame(rgb=rgb, depth=depth, seg=seg, T_world_cam=np.array(T_world_cam, dtype=float))

    def close(self) -> None:
        """Release the OpenGL context."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
