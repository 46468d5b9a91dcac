"""The occlusion fixture: a run whose captures, from one iteration on, are taken with the other arm
placed between the camera and the object (``actnerf_lite.robot.trials.occluding_captures``).

Three runs of the same seed: no occluder; the occluder with the kit's occlusion handling (unknown
pixels, captures set aside, the collapse guard); the occluder with that handling switched off (every
pixel labelled object or background, as the kit did before). Prints the validation PSNR after each
iteration and what the records say.

    python benchmarks/ablations/occlusion_fixture.py [--iterations 6] [--from-iteration 2] [--frac 0.55]
"""
from __future__ import annotations

import argparse
import json
import tempfile
from contextlib import nullcontext
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np

from actnerf_lite.active import guard
from actnerf_lite.active.loop import ActiveLearningLoop
from actnerf_lite.configs import LoopConfig
from actnerf_lite.robot.trials import occluding_captures


def run_variant(cfg: LoopConfig, out: Path, occluder: bool, handling: bool, from_iteration: int,
                frac: float) -> list[dict]:
    """Run one variant and return its records."""
    loop = ActiveLearningLoop(cfg, out)
    occ = (occluding_captures(loop.wc, lambda: loop.iteration + 1 >= from_iteration, frac) if occluder
           else nullcontext())
    off = [mock.patch.object(type(loop.wc), "robot_pixels", lambda self, cap: np.zeros(cap.seg.shape, bool)),
           mock.patch.object(guard, "GUARD_DROP_DB", float("inf"))] if not handling else []
    try:
        with occ:
            for p in off:
                p.start()
            try:
                loop.run()
            finally:
                for p in off:
                    p.stop()
    finally:
        loop.close()
    return loop.records


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--from-iteration", type=int, default=2)
    ap.add_argument("--frac", type=float, default=0.55, help="where the occluding camera stands, 0..1 of the way")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = replace(LoopConfig(), flip=False, iterations=args.iterations, eval_every=1, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        for name, occluder, handling in (("no occluder", False, True), ("occluder, handled", True, True),
                                         ("occluder, handling off", True, False)):
            recs = run_variant(cfg, Path(tmp) / name.replace(" ", "_").replace(",", ""), occluder, handling,
                               args.from_iteration, args.frac)
            psnr = [round(r["psnr"]["psnr"], 2) for r in recs if "psnr" in r]
            aside = sum(len(r.get("set_aside", [])) for r in recs)
            warnings = [r["warning"] for r in recs if "warning" in r]
            print(json.dumps({"variant": name, "psnr_by_iteration": psnr, "set_aside": aside, "warnings": warnings}))


if __name__ == "__main__":
    main()
