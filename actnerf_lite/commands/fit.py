"""``python -m actnerf_lite fit``: train an ensemble on views of one object and report its quality."""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from actnerf_lite.cli_flags import add_config_flags, config_from_args
from actnerf_lite.configs import FitConfig, FitObjectConfig

HELP = "Fit a NeRF ensemble on upper-hemisphere views of an object; report PSNR, F-score and uncertainty."

#: Older spellings of the generated flags (``--views`` for ``n_views``).
FLAGS: dict[str, dict] = {"n_views": {"option_strings": ["--views", "--n-views"], "help": "training views"}}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--object", default="cheezit", help="a benchmark object name or a path to a textured .obj")
    p.add_argument("--size", type=float, default=None, metavar="M",
                   help="rescale the object so that its largest extent is M metres (default: its real size; "
                        "a mesh file's own units are read as metres)")
    p.add_argument("--up-axis", default="z", choices=["z", "y"],
                   help="the mesh file's up direction; y (the usual export) is turned z-up (default z)")
    add_config_flags(p, FitObjectConfig, flags=FLAGS, title="views (FitObjectConfig)")
    add_config_flags(p, FitConfig, title="training (FitConfig)")
    p.add_argument("--seconds", type=float, default=None,
                   help="also stop training after this many wall-clock seconds (benchmarks; not reproducible)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None,
                   help="folder for the model, metrics and pictures (default runs/fit_<object>_s<seed>)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object on the last line")


def run(args: argparse.Namespace) -> dict:
    from actnerf_lite.nerf.metrics import density_mesh, evaluate_psnr, fscore
    from actnerf_lite.nerf.training import FAR_DEG, NEAR_DEG, fit_object, nearest_view_angle_deg
    from actnerf_lite.objects import check_mesh_units

    views, config = config_from_args(args, FitObjectConfig), config_from_args(args, FitConfig)
    if views.members < 1:
        raise ValueError("--members must be at least 1")
    if config.steps < 1:
        raise ValueError("--steps must be at least 1")
    if args.seconds is not None and not args.seconds > 0:
        raise ValueError("--seconds must be positive")
    if args.size is None:
        check_mesh_units(args.object, args.up_axis)
    t0 = time.perf_counter()
    fit = fit_object(args.object, view_set=views.view_set, n_views=views.n_views, image_size=views.image_size,
                     members=views.members, steps=config.steps, seconds=args.seconds, seed=args.seed, size=args.size,
                     n_validation=views.n_validation, config=config, up_axis=args.up_axis, progress=not args.json)
    t_fit = fit.report.seconds
    t1 = time.perf_counter()
    quality = evaluate_psnr(fit.ensemble, fit.validation)
    t_render = time.perf_counter() - t1
    f = fscore(density_mesh(fit.ensemble), fit.obj.mesh)
    var = fit.ensemble.render(fit.validation.poses, fit.intr).rgb_variance.cpu().numpy()
    per_view = var.reshape(len(var), -1).mean(1)
    angle = nearest_view_angle_deg(fit.validation.poses, fit.train.poses)
    near, far = per_view[angle <= NEAR_DEG], per_view[angle >= FAR_DEG]
    result = {
        "object": fit.obj.name,
        "views": len(fit.dataset),
        "image_size": fit.intr.width,
        "members": views.members,
        "steps": fit.report.steps,
        **quality,
        "fscore": f["fscore"],
        "precision": f["precision"],
        "recall": f["recall"],
        "variance_near": float(near.mean()) if len(near) else float("nan"),
        "variance_far": float(far.mean()) if len(far) else float("nan"),
        "variance_far_over_near": float(far.mean() / near.mean()) if len(near) and len(far) else float("nan"),
        "n_near": int(len(near)),
        "n_far": int(len(far)),
        "seconds_fit": t_fit,
        "seconds_render_validation": t_render,
        "seconds_total": time.perf_counter() - t0,
        "load_average": os.getloadavg()[0],
    }
    out = Path(args.out or f"runs/fit_{fit.obj.name}_s{args.seed}")
    out.mkdir(parents=True, exist_ok=True)
    fit.ensemble.save(out / "ensemble.pt")
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    _save_picture(fit, var, out / "validation.png")
    result["out"] = str(out)
    return result


def _save_picture(fit, var: np.ndarray, path: Path) -> None:
    """Ground truth, ensemble mean and variance for 8 validation views, top to bottom; the variance
    row shares one colour scale, its 99th percentile (the maximum would leave it nearly black)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from actnerf_lite.teach.figures import PERCENTILE, heatmap, robust_max

    idx = np.linspace(0, len(fit.validation) - 1, 8).astype(int)
    mean = fit.ensemble.render(fit.validation.poses[idx], fit.intr).mean_rgb.cpu().numpy()
    vmax = robust_max(var[idx])
    fig, ax = plt.subplots(3, 8, figsize=(13, 5.2), layout="constrained")
    for j, i in enumerate(idx):
        ax[0, j].imshow(fit.validation.rgb[i])
        ax[1, j].imshow(np.clip(mean[j], 0, 1))
        art = heatmap(ax[2, j], var[i], vmax=vmax, colorbar=False)
        p = fit.validation.poses[i, :3, 3]
        ax[0, j].set_title(f"elevation {np.degrees(np.arcsin(p[2] / np.linalg.norm(p))):.0f}°", fontsize=8)
    for a in ax.ravel():
        a.set_xticks([])
        a.set_yticks([])
    for r, name in enumerate(["truth", "ensemble mean", "RGB variance"]):
        ax[r, 0].set_ylabel(name, fontsize=9)
    fig.colorbar(art, ax=ax[2, :], shrink=0.9, pad=0.01,
                 label=f"RGB variance, eq. (3)\n(top: {PERCENTILE:.0f}th percentile)")
    fig.suptitle(f"{fit.obj.name}: validation views from above (left) to below (right), "
                 f"{len(fit.dataset)} training views", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)
