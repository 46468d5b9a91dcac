"""Export the five benchmark objects (OBJ + MTL + texture) and a contact sheet of each.

    python data_gen/make_objects.py --out DIR [--objects mug spam] [--image-size 160]

Writes ``DIR/<name>/mesh.obj``, ``material.mtl``, ``texture.png`` and ``views.png`` (the six
canonical views: +x, -x, +y, -y, top, bottom), plus ``DIR/contact_sheet.png`` with one row per
object. Deterministic: the objects are procedural and rendering is flat-lit.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runnable from a checkout

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from actnerf_lite.cameras import Intrinsics  # noqa: E402
from actnerf_lite.objects import OBJECT_NAMES, load_object  # noqa: E402
from actnerf_lite.objects.views import GroundTruthRenderer, canonical_poses  # noqa: E402


def make_objects(out: Path, names: list[str], image_size: int) -> list[Path]:
    """Export ``names`` under ``out``; return the OBJ paths."""
    rows, paths = [], []
    for name in names:
        obj = load_object(name)
        path = obj.export(out / name)
        with GroundTruthRenderer(obj, Intrinsics(image_size, image_size, 45.0)) as gt:
            sheet = gt.render(canonical_poses(obj)).grid(ncols=6)
        Image.fromarray(sheet).save(out / name / "views.png")
        rows.append(sheet)
        paths.append(path)
        print(f"{name:8s} extents {np.round(obj.extents * 100, 1)} cm, mass {obj.mass} kg -> {path}")
    Image.fromarray(np.concatenate(rows, axis=0)).save(out / "contact_sheet.png")
    return paths


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/objects"), help="output folder")
    p.add_argument("--objects", nargs="+", default=list(OBJECT_NAMES), choices=OBJECT_NAMES)
    p.add_argument("--image-size", type=int, default=160, help="contact-sheet view size in pixels")
    a = p.parse_args(argv)
    make_objects(a.out, a.objects, a.image_size)


if __name__ == "__main__":
    main()
