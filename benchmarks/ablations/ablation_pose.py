"""What the post-flip pose costs: ours with flip, with and without pose refinement, with the paper's flip rule,
beside ActiveNeRF.

    python benchmarks/ablations/ablation_pose.py [RUNS_ROOT] [--seed 0] [--out ablation_pose.md]

Reads the finished run folders under RUNS_ROOT (default ``results/2026-12-18/runs``; only ``metrics.json`` and
``iterations.jsonl`` are needed) made by::

    python -m actnerf_lite run --object OBJ --policy ours                      # refined (the default)
    python -m actnerf_lite run --object OBJ --policy ours --no-refine-pose     # the re-acquired pose kept
    python -m actnerf_lite run --object OBJ --policy ours --min-views-before-flip 0  # flip from the first offer
    python -m actnerf_lite run --object OBJ --policy ours --oracle-pose        # given the true pose
    python -m actnerf_lite run --object OBJ --policy activenerf                # given the true pose (its protocol)

and writes one markdown row per object: total PSNR / F-score x10 (exposed / unexposed PSNR) of each,
and the believed pose's true error right after the re-acquisition and at the end, for ours and for ours
with the paper's flip rule. A cell is "—" when its run has not finished.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from actnerf_lite.objects import OBJECT_NAMES
from actnerf_lite.runfolder import RunFolder

VARIANTS = (("ours, refined", "ours_flip_s{seed}"), ("ours, re-acquired pose kept", "ours_flip_s{seed}_norefine"),
            ("ours, flip from the first offer", "ours_flip_s{seed}_minviews0"),
            ("ours, true pose", "ours_flip_s{seed}_oracle"), ("ActiveNeRF, true pose", "activenerf_flip_s{seed}"))
POSE_ERRORS = (("ours", "ours_flip_s{seed}"), ("first offer", "ours_flip_s{seed}_minviews0"))


def _cell(folder: Path) -> str:
    if not RunFolder(folder).finished:
        return "—"
    m = json.loads((folder / "metrics.json").read_text())
    return f"{m['psnr']:.1f} / {10 * m['fscore']:.1f} ({m['psnr_exposed']:.1f} / {m['psnr_unexposed']:.1f})"


def _pose_errors(folder: Path) -> str:
    """'iteration k: recovery -> end' errors of the belief, or why there are none."""
    if not RunFolder(folder).finished:
        return "—"
    records = RunFolder(folder).records()
    flips = [r for r in records if r.get("flip", {}).get("executed")]
    if not flips:
        return "no flip"
    f, end = flips[0]["flip"], records[-1]["believed_object_error"]
    return (f"it {flips[0]['iteration']}: {f['true_rot_err_deg']:.1f} deg / {1000 * f['true_pos_err_m']:.1f} mm -> "
            f"{end['rot_deg']:.1f} deg / {1000 * end['pos_m']:.1f} mm")


def table(root: Path, seed: int = 0) -> str:
    """The markdown table (a header line, then one row per object)."""
    head = ("| object | " + " | ".join(v for v, _ in VARIANTS) + " | "
            + " | ".join(f"pose error, {v}: flip iteration, re-acquired -> end" for v, _ in POSE_ERRORS) + " |")
    lines = [head, "|" + " --- |" * (len(VARIANTS) + len(POSE_ERRORS) + 1)]
    for obj in OBJECT_NAMES:
        cells = [_cell(root / f"{obj}_{pattern.format(seed=seed)}") for _, pattern in VARIANTS]
        cells += [_pose_errors(root / f"{obj}_{pattern.format(seed=seed)}") for _, pattern in POSE_ERRORS]
        lines.append(f"| {obj} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs_root", nargs="?", type=Path, default=Path("results/2026-12-18/runs"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    args = ap.parse_args()
    if not args.runs_root.is_dir():
        raise SystemExit(f"no run folders at {args.runs_root}: give the folder that holds them")
    text = ("Total PSNR / F-score x10 (exposed / unexposed PSNR), seed "
            f"{args.seed}, from {args.runs_root}\n\n" + table(args.runs_root, args.seed))
    print(text)
    if args.out is not None:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
