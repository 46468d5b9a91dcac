"""Where the time of an active-learning run goes, on this machine.

Runs one loop (default: the README's main job, Cheez-It, ours with flip, 20 iterations) into a
scratch folder and prints, per phase (train, decide, grasp check, move + capture, flip + recovery,
evaluate), the mean and the largest seconds per iteration and the run's share of the total, then
the total wall time and the load average before and after (the machine is shared: compare
figures of one run with each other). Writes the table as JSON.

    python benchmarks/timings/bench_loop.py [--object cheezit] [--policy ours] [--no-flip] [--iterations 20]

``--compare REF`` times the command-line run (``python -m actnerf_lite run``, same object and
seed) of REF, a checkout of another commit (``git worktree add /tmp/ref <commit>``), and of this
tree, one after the other on the same machine (``--repeats`` alternates them), and prints both
wall times, their ratio, the final PSNRs and the load:

    python benchmarks/timings/bench_loop.py --compare /tmp/ref [--repeats 2] [--seeds 0 1 2]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import actnerf_lite  # noqa: F401  (sets the thread and GL defaults before torch / MuJoCo load)
from actnerf_lite.active.loop import PHASES, ActiveLearningLoop
from actnerf_lite.configs import LoopConfig


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    d = LoopConfig()
    p.add_argument("--object", default=d.object)
    p.add_argument("--policy", default=d.policy)
    p.add_argument("--flip", action=argparse.BooleanOptionalAction, default=d.flip)
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/bench_loop", help="folder for bench_loop.json")
    p.add_argument("--compare", metavar="REF", default=None,
                   help="a checkout of another commit: time its run and this tree's, one after the other")
    p.add_argument("--repeats", type=int, default=1, help="with --compare: alternate REF and this tree this often")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="with --compare: the seeds to run")
    p.add_argument("--no-warmup", dest="warmup", action="store_false",
                   help="with --compare: skip the untimed start-only run of each tree that fills the caches "
                        "(reach maps, compiled loops) first")
    args = p.parse_args()
    if args.compare:
        compare(Path(args.compare), args)
        return
    cfg = replace(d, object=args.object, policy=args.policy, flip=args.flip, iterations=args.iterations, seed=args.seed)
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        loop = ActiveLearningLoop(cfg, Path(tmp) / "run")
        t_build = time.perf_counter() - t0
        try:
            metrics = loop.run()
        finally:
            loop.close()
        records = loop.records
    wall = time.perf_counter() - t0
    iters = [r for r in records if r["iteration"] > 0]
    table = {}
    for phase in PHASES:
        per = [r["seconds"][phase] for r in iters]
        table[phase] = {"mean_s": sum(per) / max(1, len(per)), "max_s": max(per, default=0.0),
                        "start_s": records[0]["seconds"][phase], "total_s": metrics["seconds"][phase]}
    result = {"object": cfg.object, "policy": cfg.policy, "flip": cfg.flip, "iterations": metrics["iterations"],
              "wall_s": wall, "setup_s": t_build, "phases": table, "flips": metrics["flips"],
              "psnr": metrics["psnr"], "psnr_exposed": metrics["psnr_exposed"],
              "psnr_unexposed": metrics["psnr_unexposed"], "fscore": metrics["fscore"],
              "load_before": load_before, "load_after": os.getloadavg()[0]}
    print(f"{cfg.object}, {cfg.policy}{' with flip' if cfg.flip else ''}, {metrics['iterations']} iterations, "
          f"{metrics['flips']} flip(s)")
    print(f"{'phase':<14} {'mean s/it':>10} {'max s/it':>9} {'start s':>8} {'total s':>8} {'share':>6}")
    total = sum(t["total_s"] for t in table.values())
    for phase, t in table.items():
        print(f"{phase:<14} {t['mean_s']:>10.2f} {t['max_s']:>9.2f} {t['start_s']:>8.2f} {t['total_s']:>8.1f} "
              f"{t['total_s'] / max(total, 1e-9):>6.0%}")
    print(f"set-up (workcell, validation views) {t_build:.1f} s; wall time {wall:.1f} s "
          f"({wall / 60:.1f} min); load {load_before:.1f} -> {result['load_after']:.1f}")
    print(f"final PSNR {metrics['psnr']:.2f} dB (exposed {metrics['psnr_exposed']:.2f}, "
          f"unexposed {metrics['psnr_unexposed']:.2f}), F-score {metrics['fscore']:.3f}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_loop.json").write_text(json.dumps(result, indent=2))


HERE = Path(__file__).resolve().parents[2]


def _timed_run(tree: Path, args: argparse.Namespace, seed: int, out: Path, iterations: int | None = None) -> dict:
    """Run ``python -m actnerf_lite run`` of the checkout ``tree`` into ``out``; wall time, PSNR, load."""
    iterations = args.iterations if iterations is None else iterations
    cmd = [sys.executable, "-m", "actnerf_lite", "run", "--object", args.object, "--policy", args.policy,
           "--iterations", str(iterations), "--seed", str(seed), "--out", str(out)]
    if not args.flip:
        cmd.append("--no-flip")
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("ACTNERF_FAST", None)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    metrics = json.loads((out / "metrics.json").read_text())
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True,
                            text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=tree,
                           capture_output=True, text=True).stdout.strip()
    return {"tree": str(tree), "commit": commit + ("+changes" if dirty else ""), "seed": seed, "wall_s": wall,
            "psnr": metrics["psnr"], "fscore": metrics["fscore"], "flips": metrics["flips"],
            "load_before": load, "load_after": os.getloadavg()[0]}


def compare(ref: Path, args: argparse.Namespace) -> None:
    """Time REF's run and this tree's one after the other; print both, the ratio and the load."""
    ref = ref.resolve()
    if not (ref / "actnerf_lite" / "__init__.py").is_file():
        raise SystemExit(f"{ref} is not a checkout of the kit (no actnerf_lite/__init__.py); make one with "
                         f"`git worktree add {ref} <commit>`")
    seeds = args.seeds or [args.seed]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if args.warmup:  # the first run on a machine computes and caches the reach map: keep it out of the times
            for name, tree in (("ref", ref), ("this", HERE)):
                _timed_run(tree, args, seeds[0], Path(tmp) / f"warmup_{name}", iterations=0)
        for rep in range(args.repeats):
            for seed in seeds:
                for name, tree in (("ref", ref), ("this", HERE)):
                    row = _timed_run(tree, args, seed, Path(tmp) / f"{name}_{rep}_{seed}")
                    row["name"] = name
                    rows.append(row)
                    print(f"{name:<5} {row['commit']:<16} seed {seed}  {row['wall_s']:7.1f} s  PSNR "
                          f"{row['psnr']:.2f} dB  F {row['fscore']:.3f}  flips {row['flips']}  load "
                          f"{row['load_before']:.1f} -> {row['load_after']:.1f}", flush=True)
    walls = {n: sum(r["wall_s"] for r in rows if r["name"] == n) for n in ("ref", "this")}
    result = {"object": args.object, "policy": args.policy, "flip": args.flip, "iterations": args.iterations,
              "runs": rows, "ref_wall_s": walls["ref"], "this_wall_s": walls["this"],
              "speedup": walls["ref"] / walls["this"]}
    print(f"REF {walls['ref']:.1f} s, this tree {walls['this']:.1f} s: {result['speedup']:.2f}x faster")
    for seed in seeds:
        d = [r["psnr"] for r in rows if r["seed"] == seed and r["name"] == "this"][0] - \
            [r["psnr"] for r in rows if r["seed"] == seed and r["name"] == "ref"][0]
        print(f"seed {seed}: PSNR this - REF {d:+.2f} dB")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_loop_compare.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
