"""How deep the fingers go: the grasp success rate (paper V-C, Fig. 7) with other pad depths.

    python benchmarks/ablations/gsr_pad_depth.py --runs-root RUNS --pad-depths 0.025 0.04 [--objects cheezit mug]
        [--placements 12] [--out DIR]

The grasp generator puts the pad centre 2.5 cm inside the face the hand comes from (the workcell's
default grasp, ``GraspConfig.pad_depths_m``). This runs ``reproduce gsr`` on the finished run folders
under RUNS (with ``model.pt``) with candidates at each of ``--pad-depths`` (metres, at most 0.047: the
palm is that far behind the pad centre) instead; the score G_s (eq. 9) picks among them. Compare its
``gsr.md`` in DIR with that of ``python -m actnerf_lite reproduce gsr`` on the same folders: the
placements are the same (seeded per object), and each model's result is deterministic.
"""
from __future__ import annotations

import argparse
from dataclasses import replace

from actnerf_lite.configs import GSRConfig
from actnerf_lite.experiments.gsr import gsr_table
from actnerf_lite.objects import OBJECT_NAMES
from actnerf_lite.perception.grasping import check_pad_depths


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs-root", required=True, help="folder of finished run folders (with model.pt)")
    ap.add_argument("--pad-depths", type=float, nargs="+", required=True, metavar="M",
                    help="pad depths inside the near face, metres (the default grasp: 0.025)")
    ap.add_argument("--objects", nargs="+", choices=OBJECT_NAMES, default=None, help="default: every object found")
    ap.add_argument("--placements", type=int, default=None, help="placements per run folder (default GSRConfig's)")
    ap.add_argument("--out", default="gsr_pad_depth", help="output folder (gsr.md, gsr.csv, gsr_placements.*)")
    args = ap.parse_args(argv)
    depths = check_pad_depths(args.pad_depths)  # before any placement is tried
    base = GSRConfig(runs_root=args.runs_root)
    cfg = replace(base, grasp=replace(base.grasp, pad_depths_m=depths),
                  n_placements=args.placements if args.placements is not None else base.n_placements)
    out = gsr_table(tuple(args.objects) if args.objects else None, cfg, args.out)
    for key, pct in out["per_policy"].items():
        print(f"{key}: {pct:.1f} %")
    return out


if __name__ == "__main__":
    main()
