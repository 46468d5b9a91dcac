"""Shared test set-up: passive OpenMP waiting (see actnerf_lite/__init__.py) before torch loads."""
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def rubiks_sphere():
    """A small, well-fitted Rubik's cube ensemble trained on views from all around (shared by the
    grasping and pose-recovery tests)."""
    from actnerf_lite.config import torch_threads
    from actnerf_lite.nerf.ensemble import FitConfig
    from actnerf_lite.nerf.training import fit_object

    with torch_threads(1):
        run = fit_object("rubiks", view_set="sphere", n_views=16, image_size=32, members=3, steps=120, progress=False,
                         n_validation=1, config=FitConfig(batch_rays=2048, n_samples=32, lr_decay_steps=300))
    run.renderer.close()
    return run
