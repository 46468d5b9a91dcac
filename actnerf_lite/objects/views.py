"""Ground-truth views of an object alone (no table, black background) and the standard pose sets.

All poses here are camera-to-object (``T_obj_cam``), 4x4, camera looking along its -z at the
object's origin. The validation set of a model fitted to views at ``obj.view_radius`` is a
Fibonacci sphere at that radius (:func:`validation_poses`); the active-learning loop's is spread
over the shell its training and candidate views come from (:func:`shell_validation_poses`). A view
is "exposed" when its camera is above the object's centre (z > 0), as in the paper's PSNR split.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite.cameras import Intrinsics, zdepth_to_ray_depth
from actnerf_lite.geometry import fibonacci_sphere, hemisphere_fibonacci, look_at
from actnerf_lite.objects import ObjectModel, add_object_to_spec, configure_flat_lighting
from actnerf_lite.objects.render import SceneRenderer, add_render_camera

#: The training view sets: elevation bands (degrees); ``None`` means the full sphere.
VIEW_SETS: dict[str, tuple[float, float] | None] = {
    "top": (35.0, 85.0),
    "hemisphere": (10.0, 85.0),
    "sphere": None,
}
_RADIUS_JITTER = 0.05  # relative, uniform +-


@dataclass
class GroundTruthViews:
    """A batch of rendered views: colours in [0, 1] (black off the object), depth along each ray in
    metres (0 off the object), the object mask, the camera-to-object poses and the intrinsics."""

    rgb: np.ndarray  # (B, H, W, 3) float32
    depth: np.ndarray  # (B, H, W) float32
    mask: np.ndarray  # (B, H, W) bool
    poses: np.ndarray  # (B, 4, 4)
    intr: Intrinsics

    def __len__(self) -> int:
        return len(self.poses)

    def save(self, path: str | Path) -> Path:
        """Write the views to a compressed ``.npz`` (colours quantised to uint8)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, rgb=np.round(self.rgb * 255).astype(np.uint8), depth=self.depth,
                            mask=self.mask, poses=self.poses, exposed=exposed_mask(self.poses),
                            intr=np.array([self.intr.width, self.intr.height, self.intr.fovy_deg]))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "GroundTruthViews":
        """Read views written by :meth:`save` (plain arrays only: a file holding pickled objects is refused)."""
        with np.load(path, allow_pickle=False) as z:
            w, h, fovy = z["intr"]
            return cls(rgb=z["rgb"].astype(np.float32) / 255.0, depth=z["depth"], mask=z["mask"],
                       poses=z["poses"], intr=Intrinsics(int(w), int(h), float(fovy)))

    def grid(self, ncols: int = 8) -> np.ndarray:
        """All views tiled into one uint8 image (row-major, black padding)."""
        n, h, w = self.rgb.shape[:3]
        nrows = -(-n // ncols)
        sheet = np.zeros((nrows * h, ncols * w, 3), np.uint8)
        for i, img in enumerate(np.round(self.rgb * 255).astype(np.uint8)):
            r, c = divmod(i, ncols)
            sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = img
        return sheet


def box_downsample(x: np.ndarray, s: int) -> np.ndarray:
    """Average ``s x s`` pixel blocks of an (H*s, W*s, ...) image."""
    if s == 1:
        return x
    H, W = x.shape[0] // s, x.shape[1] // s
    return x.reshape(H, s, W, s, *x.shape[2:]).mean(axis=(1, 3))


class GroundTruthRenderer:
    """Renders an object alone in a flat-lit scene, from camera poses in the object frame.

    Each pixel averages ``supersample x supersample`` rendered samples (MuJoCo's offscreen
    multisampling is off for speed), so that edges and fine texture are anti-aliased the way a
    real camera integrates over its pixels; the mask is where the object covers at least half of
    the pixel, and pixels outside it are black.
    """

    def __init__(self, obj: ObjectModel, intr: Intrinsics, supersample: int = 2) -> None:
        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        self.supersample = supersample
        spec = mujoco.MjSpec()
        spec.modelname = f"gt_{obj.name}"
        configure_flat_lighting(spec)
        add_object_to_spec(spec, obj, name="object", free_joint=False)
        add_render_camera(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.obj, self.intr = obj, intr
        self.geom_id = self.model.geom("object_visual").id
        self._renderer = SceneRenderer(self.model, intr.height * supersample, intr.width * supersample)
        self._fine = intr.scaled(intr.width * supersample, intr.height * supersample)

    def render(self, T_obj_cam: np.ndarray) -> GroundTruthViews:
        """Render a (B, 4, 4) (or a single (4, 4)) stack of camera-to-object poses."""
        poses = np.asarray(T_obj_cam, dtype=float)
        if poses.ndim == 2:
            poses = poses[None]
        B, H, W = len(poses), self.intr.height, self.intr.width
        rgb = np.zeros((B, H, W, 3), np.float32)
        depth = np.zeros((B, H, W), np.float32)
        mask = np.zeros((B, H, W), bool)
        s = self.supersample
        for b, T in enumerate(poses):
            f = self._renderer.render(self.data, T, self.intr.fovy_deg)
            m = f.seg == self.geom_id
            colour = np.where(m[..., None], f.rgb.astype(np.float32) / 255.0, 0.0)
            d = np.where(m, zdepth_to_ray_depth(f.depth, self._fine), 0.0)
            cover = box_downsample(m.astype(np.float32), s)
            mask[b] = cover >= 0.5
            rgb[b] = np.where(mask[b][..., None], box_downsample(colour, s), 0.0)  # black outside
            depth[b] = np.where(mask[b], box_downsample(d, s) / np.maximum(cover, 1e-6), 0.0)
        return GroundTruthViews(rgb=rgb, depth=depth, mask=mask, poses=poses.copy(), intr=self.intr)

    def close(self) -> None:
        """Release the OpenGL context."""
        self._renderer.close()

    def __enter__(self) -> "GroundTruthRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def canonical_poses(obj: ObjectModel) -> np.ndarray:
    """The six axis views at ``obj.view_radius``: from +x, -x, +y, -y, the top and the bottom."""
    eyes = np.vstack([np.eye(3), -np.eye(3)])[[0, 3, 1, 4, 2, 5]] * obj.view_radius
    return look_at(eyes)


def validation_poses(obj: ObjectModel, n: int = 64) -> np.ndarray:
    """``n`` cameras on a Fibonacci full sphere of radius ``obj.view_radius``, looking at the
    origin, shape (n, 4, 4). Deterministic."""
    return look_at(fibonacci_sphere(n, obj.view_radius))


#: The largest radius r0 of the loop's first views (m): the workcell's arms reach all around there.
MAX_INITIAL_SHELL_RADIUS = 0.45


def initial_shell_radius(obj: ObjectModel, minimum: float) -> float:
    """r0 of the loop's first views (and of its validation views): the distance that frames the
    object (``obj.view_radius``), kept within ``[minimum, MAX_INITIAL_SHELL_RADIUS]`` metres."""
    return float(np.clip(obj.view_radius, minimum, MAX_INITIAL_SHELL_RADIUS))


def shell_validation_poses(n: int, r0: float, shell: tuple[float, float] = (0.8, 1.2)) -> np.ndarray:
    """``n`` cameras over the whole sphere of directions (a Fibonacci lattice) at distances spread
    evenly from ``shell[0]·r0`` to ``shell[1]·r0`` (a golden-ratio sequence, so that neighbouring
    directions get different distances), aimed at the origin: the same distances as the loop's
    training and candidate views (paper IV-B), (n, 4, 4). Deterministic."""
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    lo, hi = shell
    if not 0 < lo <= hi:
        raise ValueError(f"shell must be (lo, hi) with 0 < lo <= hi, got {shell}")
    frac = np.mod((np.arange(n) + 0.5) * (np.sqrt(5.0) - 1.0) / 2.0, 1.0)
    radii = r0 * (lo + (hi - lo) * frac)
    return look_at(fibonacci_sphere(n) * radii[:, None])


def pixels_across(obj: ObjectModel, distance: float, image_size: int, fovy_deg: float) -> float:
    """How many pixels the object's largest extent spans in a square image of ``image_size`` px
    and field of view ``fovy_deg``, seen face-on from ``distance`` metres (pinhole)."""
    focal = 0.5 * image_size / np.tan(np.radians(fovy_deg) / 2)
    return float(focal * max(obj.extents) / distance)


def exposed_mask(poses: np.ndarray) -> np.ndarray:
    """True for views whose camera is above the object's centre (z > 0), shape (n,)."""
    return np.asarray(poses)[:, 2, 3] > 0.0


def training_poses(obj: ObjectModel, view_set: str, n: int, seed: int) -> np.ndarray:
    """``n`` training cameras looking at the origin, (n, 4, 4).

    ``view_set``: ``"top"`` (elevation 35-85 deg), ``"hemisphere"`` (10-85 deg) or ``"sphere"``
    (all directions). Directions are Fibonacci-spread, turned by a seeded random rotation about z;
    radii are ``obj.view_radius`` with a +-5 % seeded jitter.
    """
    if view_set not in VIEW_SETS:
        raise ValueError(f"unknown view set {view_set!r}: choose one of {', '.join(VIEW_SETS)}")
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    rng = np.random.default_rng(seed)
    band = VIEW_SETS[view_set]
    dirs = fibonacci_sphere(n) if band is None else hemisphere_fibonacci(n, 1.0, *band)
    dirs = dirs @ Rotation.from_euler("z", rng.uniform(0.0, 2 * np.pi)).as_matrix().T
    radii = obj.view_radius * (1.0 + rng.uniform(-_RADIUS_JITTER, _RADIUS_JITTER, size=n))
    return look_at(dirs * radii[:, None])


def loop_validation(obj: ObjectModel, intr: Intrinsics, n: int, min_shell_radius: float,
                    shell: tuple[float, float] = (0.8, 1.2), poses: np.ndarray | None = None) -> GroundTruthViews:
    """The active-learning loop's validation views: ``n`` cameras over the sphere at the distances
    of its training and candidate views (:func:`shell_validation_poses` around
    :func:`initial_shell_radius`), or the given ``poses`` (a subset of them), rendered
    point-sampled (one sample a pixel), as the workcell's cameras capture the training images."""
    if poses is None:
        poses = shell_validation_poses(n, initial_shell_radius(obj, min_shell_radius), shell)
    with GroundTruthRenderer(obj, intr, supersample=1) as r:
        return r.render(poses)

