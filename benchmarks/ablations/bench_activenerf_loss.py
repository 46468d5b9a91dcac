"""ActiveNeRF's loss on a voxel grid against the kit's "stable" variant and the squared error, and
the acquisition's variance floor (why: actnerf_lite/active/activenerf.py's docstring; the figures
measured: benchmarks/ablations/results/README.md).

    python benchmarks/ablations/bench_activenerf_loss.py rubiks cheezit

For each object: 12 views from above (32 px), 24^3 voxels, 300 steps, one thread. Prints the
exposed PSNR of the same field trained on the squared error (a one-member ensemble), on
ActiveNeRF's loss and on the stable variant; the 99th percentile of the sample weights (small
means fog); and the mean expected variance reduction per empty ray (opacity < 0.05) and per
object ray (opacity > 0.5) over 7 views from -60 to 85 degrees elevation, without and with the
floor of the rendered variance. The load is printed before and after.
"""
from __future__ import annotations

import argparse
import os

import numpy as np
import torch

import actnerf_lite  # noqa: F401  (before torch: passive OpenMP waiting)
from actnerf_lite import geometry as geo
from actnerf_lite.active.activenerf import ActiveNeRF
from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.configs import ActiveNeRFConfig
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.ensemble import FitConfig, NerfEnsemble
from actnerf_lite.nerf.metrics import evaluate_psnr
from actnerf_lite.objects import load_object
from actnerf_lite.objects.views import GroundTruthRenderer, training_poses, validation_poses

STEPS, RES, SAMPLES = 300, 24, 32


def views(name: str):
    obj = load_object(name)
    intr = Intrinsics(32, 32, CAMERA_FOVY_DEG)
    renderer = GroundTruthRenderer(obj, intr)
    train = renderer.render(training_poses(obj, "top", 12, 0))
    validation = renderer.render(validation_poses(obj, 16))
    renderer.close()
    ds = ViewDataset()
    ds.extend(train.rgb, train.mask, train.poses, intr)
    return obj, ds, validation


def reduction_by_ray_kind(model: ActiveNeRF, poses: np.ndarray, floor: float) -> tuple[float, float]:
    """Mean variance reduction per empty and per object ray, with ``V`` floored by ``floor``."""
    o, d = rays_from_poses(poses, Intrinsics(12, 12, CAMERA_FOVY_DEG))
    with torch.no_grad():
        out = model.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), 24, with_weights=True)
    w, b2 = out.weights[0].numpy(), out.beta2[0].numpy()
    V, opacity = out.variance[0].numpy()[:, None], out.opacity[0].numpy()
    per_ray = (b2**2 * w**2 / (V + floor + w**2 * b2)).sum(1)
    return float(per_ray[opacity < 0.05].mean()), float(per_ray[opacity > 0.5].mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("objects", nargs="*", default=["rubiks", "cheezit"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    print("load before", os.getloadavg())
    el = np.radians(np.array([-60, -30, -10, 10, 30, 60, 85]))
    for name in args.objects:
        obj, ds, validation = views(name)
        mse = NerfEnsemble(obj.box_half_size, 1, RES, config=FitConfig(batch_rays=2048, n_samples=SAMPLES),
                           device="cpu")
        mse.fit(ds, steps=STEPS, progress=False)
        print(f"{name} squared error: exposed PSNR {evaluate_psnr(mse, validation)['psnr_exposed']:.1f} dB")
        poses = geo.look_at(np.stack([np.cos(el), np.zeros_like(el), np.sin(el)], 1) * obj.view_radius)
        for loss in ("activenerf", "stable"):
            cfg = ActiveNeRFConfig(resolution=RES, batch_rays=2048, n_samples=SAMPLES, loss=loss)
            model = ActiveNeRF(obj.box_half_size, cfg, device="cpu")
            model.fit(ds, steps=STEPS, progress=False)
            with torch.no_grad():
                w = model.render(poses, Intrinsics(12, 12, CAMERA_FOVY_DEG), 24, with_weights=True).weights.numpy()
            raw = reduction_by_ray_kind(model, poses, 1e-9)
            floored = reduction_by_ray_kind(model, poses, model.field.beta_min)
            print(f"{name} {loss}: exposed PSNR {evaluate_psnr(model, validation)['psnr_exposed']:.1f} dB, "
                  f"weights q99 {np.quantile(w[w > 0], 0.99):.3f}, reduction per empty / object ray "
                  f"{raw[0]:.3f} / {raw[1]:.3f} (no floor), {floored[0]:.3f} / {floored[1]:.3f} (floor)", flush=True)
    print("load after", os.getloadavg())


if __name__ == "__main__":
    main()
