"""One way to get a fitted ensemble of an object from ground-truth views (no robot).

Used by ``python -m actnerf_lite fit``, the notebooks, the benchmark and the later stages' tests:

    >>> from actnerf_lite.nerf.training import fit_object
    >>> run = fit_object("cheezit", view_set="top", n_views=20, steps=300)
    >>> run.ensemble.render(run.validation.poses[:4], run.intr).rgb_variance
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import FitObjectConfig
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.ensemble import FitConfig, FitReport, NerfEnsemble
from actnerf_lite.objects import ObjectModel, load_object
from actnerf_lite.objects.views import GroundTruthRenderer, GroundTruthViews, training_poses, validation_poses

#: Validation views within this angle of a training view count as "near", beyond FAR_DEG as "far".
NEAR_DEG = 15.0
FAR_DEG = 40.0


@dataclass
class FitRun:
    """A fitted ensemble with everything needed to evaluate or extend it."""

    obj: ObjectModel
    intr: Intrinsics
    ensemble: NerfEnsemble
    dataset: ViewDataset
    train: GroundTruthViews
    validation: GroundTruthViews
    renderer: GroundTruthRenderer
    report: FitReport


def default_intrinsics(image_size: int | None = None) -> Intrinsics:
    """The kit's camera: square images (default :attr:`FitObjectConfig.image_size` px), 45 degree
    vertical field of view."""
    image_size = image_size if image_size is not None else FitObjectConfig().image_size
    return Intrinsics(image_size, image_size, CAMERA_FOVY_DEG)


def fit_object(
    obj: str | ObjectModel = "cheezit",
    view_set: str | None = None,
    n_views: int | None = None,
    image_size: int | None = None,
    members: int | None = None,
    steps: int | None = None,
    seconds: float | None = None,
    seed: int = 0,
    size: float | None = None,
    resolution: int | None = None,
    n_validation: int | None = None,
    config: FitConfig | None = None,
    progress: bool = True,
    up_axis: str = "z",
) -> FitRun:
    """Render training views of ``obj`` (``view_set``: "top", "hemisphere" or "sphere"), fit an
    ensemble on them, and render the validation set.

    Defaults (None): the views and ensemble of :class:`FitObjectConfig` (``view_set``, ``n_views``
    at ``image_size``, ``n_validation`` validation views, ``members``) and ``config.steps`` training
    steps (:class:`FitConfig`; ``seconds`` stops earlier on the clock, for benchmarks). A name or
    path is loaded with ``size`` and ``up_axis`` (:func:`load_object`).
    """
    if isinstance(obj, str):
        obj = load_object(obj, size, up_axis)
    config = config if config is not None else FitConfig()
    intr = default_intrinsics(image_size)
    d = FitObjectConfig()
    view_set = view_set if view_set is not None else d.view_set
    members = members if members is not None else d.members
    n_views = n_views if n_views is not None else d.n_views
    if n_views < 1:
        raise ValueError(f"need at least one training view, got {n_views}")
    if steps is None and seconds is None:
        steps = config.steps
    renderer = GroundTruthRenderer(obj, intr)
    train = renderer.render(training_poses(obj, view_set, n_views, seed))
    validation = renderer.render(validation_poses(obj, n_validation if n_validation is not None else d.n_validation))
    dataset = ViewDataset()
    dataset.extend(train.rgb, train.mask, train.poses, intr)
    ensemble = NerfEnsemble(obj.box_half_size, members, resolution, seed, config)
    report = ensemble.fit(dataset, steps=steps, seconds=seconds, progress=progress)
    return FitRun(obj, intr, ensemble, dataset, train, validation, renderer, report)


def nearest_view_angle_deg(poses: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """For each camera pose, the angle (degrees, seen from the object's centre) to the nearest
    reference camera: small for validation views "near" the training views, large for "far" ones."""
    a = poses[:, :3, 3] / np.linalg.norm(poses[:, :3, 3], axis=1, keepdims=True)
    b = reference[:, :3, 3] / np.linalg.norm(reference[:, :3, 3], axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(a @ b.T, -1.0, 1.0))).min(axis=1)
