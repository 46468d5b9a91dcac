"""Render the validation views of each benchmark object (Fibonacci sphere, flat-lit, black background).

    python data_gen/make_validation_views.py --out DIR [--objects mug] [--n 64] [--image-size 64]

Writes ``DIR/<name>.npz`` (``rgb`` uint8 (n, H, W, 3), ``depth`` along the ray in metres (0 off the
object), ``mask``, ``poses`` camera-to-object, ``exposed`` (camera above the centre), ``intr`` =
width, height, fovy) and ``DIR/<name>.png`` (the views in a grid). Read them back with
``actnerf_lite.objects.views.GroundTruthViews.load``. Deterministic.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runnable from a checkout

from PIL import Image  # noqa: E402

from actnerf_lite.cameras import Intrinsics  # noqa: E402
from actnerf_lite.config import fast_or  # noqa: E402
from actnerf_lite.objects import OBJECT_NAMES, load_object  # noqa: E402
from actnerf_lite.objects.views import GroundTruthRenderer, exposed_mask, validation_poses  # noqa: E402


def make_validation_views(out: Path, names: list[str], n: int, image_size: int) -> list[Path]:
    """Render and save ``n`` validation views per object; return the ``.npz`` paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in names:
        obj = load_object(name)
        poses = validation_poses(obj, n)
        with GroundTruthRenderer(obj, Intrinsics(image_size, image_size, 45.0)) as gt:
            views = gt.render(poses)
        paths.append(views.save(out / f"{name}.npz"))
        Image.fromarray(views.grid(ncols=8)).save(out / f"{name}.png")
        n_exposed = int(exposed_mask(poses).sum())
        print(f"{name:8s} {n} views at {image_size}x{image_size} ({n_exposed} exposed) -> {paths[-1]}")
    return paths


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/validation"), help="output folder")
    p.add_argument("--objects", nargs="+", default=list(OBJECT_NAMES), choices=OBJECT_NAMES)
    p.add_argument("--n", type=int, default=64, help="views per object (the paper: 64)")
    p.add_argument("--image-size", type=int, default=fast_or(64, 32), help="image size in pixels")
    a = p.parse_args(argv)
    make_validation_views(a.out, a.objects, a.n, a.image_size)


if __name__ == "__main__":
    main()
