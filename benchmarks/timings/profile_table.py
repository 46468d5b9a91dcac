"""Where a run's time goes, from a py-spy profile: the share of each step of the loop, and of the
lines inside the training step.

Record the profile of any command with py-spy (``pip install py-spy``; a sampling profiler, it
does not slow the run down), in its raw (collapsed-stack) format, then read it with this script:

    py-spy record -r 50 --format raw -o prof.txt -- python -m actnerf_lite run --out runs/profiled
    python benchmarks/timings/profile_table.py prof.txt [--lines 15]

Prints a Markdown table: each part of the run (by the function that does it), its share of the
samples and the seconds that share is of the profiled wall time; then the training step's own
lines (the deepest kit frame of each sample), the most expensive first.
"""
from __future__ import annotations

import argparse
import collections
import re
from pathlib import Path

#: Parts of a run, by a function on the stack (the first that matches names the sample).
PARTS: tuple[tuple[str, str], ...] = (
    ("training: space carving", "NerfEnsemble.reset_occupancy"),
    ("training: the steps", "NerfEnsemble.fit"),
    ("collapse guard (render, copy)", "train_guarded"),
    ("evaluation (PSNR, F-score)", "ActiveLearningLoop._psnr"),
    ("final evaluation and files", "ActiveLearningLoop.finish"),
    ("decision (next best view)", "ActiveLearningLoop._decide"),
    ("grasp check", "ActiveLearningLoop._flip_offer"),
    ("flip and pose recovery", "Reorientation.robot_flip"),
    ("moves and captures", "Capturer."),
    ("checkpoints", "Recorder.checkpoint"),
    ("set-up (scene, object, validation views)", "ActiveLearningLoop.__init__"),
)


def read(path: Path) -> list[tuple[list[str], int]]:
    """The samples of a raw py-spy profile: (frames, outermost first; count)."""
    out = []
    for line in path.read_text().splitlines():
        if line.strip():
            stack, n = line.rsplit(" ", 1)
            out.append((stack.split(";"), int(n)))
    return out


def part_table(samples: list[tuple[list[str], int]], wall_s: float | None) -> list[tuple[str, int]]:
    """Samples per part of the run (``PARTS``; the rest is 'other: imports, start-up')."""
    counts: collections.Counter[str] = collections.Counter()
    for frames, n in samples:
        stack = ";".join(frames)
        name = next((label for label, key in PARTS if key in stack), "other (imports, start-up)")
        counts[name] += n
    order = [label for label, _ in PARTS] + ["other (imports, start-up)"]
    return [(label, counts[label]) for label in order if counts[label]]


def step_lines(samples: list[tuple[list[str], int]], key: str = "NerfEnsemble.fit") -> collections.Counter:
    """Samples inside ``key`` by their deepest frame in the kit (function, file and line)."""
    lines: collections.Counter[str] = collections.Counter()
    for frames, n in samples:
        if not any(key in f for f in frames) or any("reset_occupancy" in f for f in frames):
            continue
        kit = [f for f in frames if "actnerf_lite" in f]
        m = re.match(r"(\S+) \(.*?(actnerf_lite/[^:]+):(\d+)\)", kit[-1]) if kit else None
        lines[f"{m.group(1)} ({m.group(2)}:{m.group(3)})" if m else "?"] += n
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("profile", type=Path, help="a py-spy profile in raw format (--format raw)")
    p.add_argument("--wall", type=float, default=None, help="the profiled run's wall seconds (for a seconds column)")
    p.add_argument("--lines", type=int, default=12, help="how many lines of the training step to list")
    args = p.parse_args()
    samples = read(args.profile)
    total = sum(n for _, n in samples)
    print(f"{total} samples" + (f", {args.wall:.1f} s wall" if args.wall else ""))
    print("\n| part of the run | share | seconds |\n|---|---:|---:|")
    for label, n in part_table(samples, args.wall):
        secs = f"{n / total * args.wall:.1f}" if args.wall else ""
        print(f"| {label} | {100 * n / total:.1f} % | {secs} |")
    lines = step_lines(samples)
    step_total = sum(lines.values())
    if step_total:
        print("\n| inside the training step | share of the step |\n|---|---:|")
        for line, n in lines.most_common(args.lines):
            print(f"| `{line}` | {100 * n / step_total:.1f} % |")


if __name__ == "__main__":
    main()
