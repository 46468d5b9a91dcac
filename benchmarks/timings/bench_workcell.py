"""Benchmark of the workcell (2 CPU cores).

    python benchmarks/timings/bench_workcell.py [--trials 10] [--views 20] [--moves 100] [--max-ik 30]
                                                [--objects cheezit mug ...] [--out runs/bench_workcell.json]

Measures: Move + Capture seconds per view (target <= 0.5 s); reachability query seconds for 300
candidate poses with the IK-count budget ``--max-ik`` and with the map alone (<= 1 s), and their
agreement with full IK; reachable share of the view shell at r = 0.3/0.4/0.5 m per arm and for
either (>= 85 % at 0.4 m); flip success over random placements (yaw +-15 deg, offsets +-1 cm)
per object (>= 9/10 for cheezit, rubiks, spam; reported for mug and basket) and seconds per flip
(<= 5 s); the disturbance of ``--moves`` seeded moves over the view shell per object (the largest
true displacement of the object; target: within 1 mm and 0.5 deg). Records the machine load
(``os.getloadavg``) before and after: compare timings only within one run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.objects import OBJECT_NAMES
from actnerf_lite.robot.reach import reachable_share
from actnerf_lite.robot.scene import ARM_NAMES
from actnerf_lite.robot.trials import flip_trials, move_trials
from actnerf_lite.robot.workcell import Workcell


def bench_move_capture(wc: Workcell, views: int, seed: int) -> dict:
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(seed)
    poses = geo.look_at(geo.sample_shell(4 * views, 0.3, 0.45, rng, 15, 85, center=c), c)
    poses = poses[wc.reachable(poses)][:views]
    wc.capture("left")  # create the GL context outside the timing
    times, sim, failed = [], [], 0
    for T in poses:
        t0 = time.perf_counter()
        mr = wc.move(T)
        if mr.ok:
            wc.capture(mr.arm)
            times.append(time.perf_counter() - t0)
            sim.append(mr.seconds_sim)
        else:
            failed += 1
    return {"views": len(times), "move_failed": failed, "image_px": wc.intr.width,
            "seconds_per_view_mean": float(np.mean(times)), "seconds_per_view_median": float(np.median(times)),
            "seconds_per_view_max": float(np.max(times)), "sim_seconds_per_move_mean": float(np.mean(sim))}


def bench_reachability(wc: Workcell, seed: int, max_ik: int) -> dict:
    t0 = time.perf_counter()
    wc.reach_map()
    t_map = time.perf_counter() - t0
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(seed)
    r0 = 0.35  # the planner's shell: 0.8 r0 .. 1.2 r0, all directions (below-table ones are filtered)
    poses = geo.look_at(geo.sample_shell(300, 0.8 * r0, 1.2 * r0, rng, center=c), c)
    t0 = time.perf_counter()
    budgeted = wc.reachable(poses, max_ik=max_ik)
    t_budget = time.perf_counter() - t0
    t0 = time.perf_counter()
    map_only = wc.reachable(poses, max_ik=0)
    t_map_only = time.perf_counter() - t0
    above = wc.layout.above_table(poses[:, :3, 3])
    exact = np.array([ok and any(wc.solve_ik(a, T).ok for a in ARM_NAMES) for T, ok in zip(poses, above)])
    shares = {str(r): {"ik": reachable_share(wc, r, 300, method="ik"), "map": reachable_share(wc, r, 300, method="map")}
              for r in (0.3, 0.4, 0.5)}
    return {"map_seconds_first_call": t_map, "max_ik": max_ik, "query_seconds_300": t_budget,
            "query_seconds_300_map_only": t_map_only,
            "agreement_with_ik": float(np.mean(budgeted == exact)),
            "agreement_with_ik_map_only": float(np.mean(map_only == exact)),
            "query_reachable": float(budgeted.mean()), "shell_share": shares}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10, help="flips per object")
    ap.add_argument("--views", type=int, default=20, help="timed Move + Capture views")
    ap.add_argument("--moves", type=int, default=100, help="seeded moves per object for the disturbance figure")
    ap.add_argument("--max-ik", type=int, default=30, help="IK-count budget of the timed reachability query")
    ap.add_argument("--objects", nargs="+", default=list(OBJECT_NAMES), choices=list(OBJECT_NAMES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench_workcell.json")
    args = ap.parse_args()
    out = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_before": os.getloadavg()}}
    t0 = time.perf_counter()
    wc = Workcell("cheezit", seed=args.seed)
    out["workcell_build_seconds"] = time.perf_counter() - t0
    out["reachability"] = bench_reachability(wc, args.seed, args.max_ik)
    out["move_capture"] = bench_move_capture(wc, args.views, args.seed)
    out["disturbance"], out["flip"] = {}, {}
    for name in args.objects:
        res = move_trials(name, args.moves, seed=args.seed)
        out["disturbance"][name] = {k: v for k, v in res.items() if k != "per_move"}
        out["flip"][name] = flip_trials(name, args.trials, seed=args.seed)
    out["machine"]["load_after"] = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))

    mc, rc = out["move_capture"], out["reachability"]
    print(f"load average before {out['machine']['load_before']}, after {out['machine']['load_after']}")
    print(f"{'measure':<48}{'value':>12}  target")
    print(f"{'Move+Capture s/view (mean, %d px)' % mc['image_px']:<48}{mc['seconds_per_view_mean']:>12.3f}  <= 0.5")
    print(f"{'Move+Capture s/view (max)':<48}{mc['seconds_per_view_max']:>12.3f}")
    print(f"{'reachable() s / 300 poses (max_ik=%d)' % rc['max_ik']:<48}{rc['query_seconds_300']:>12.3f}  <= 1")
    print(f"{'reachable() s / 300 poses (map only)':<48}{rc['query_seconds_300_map_only']:>12.3f}")
    print(f"{'reachable() agreement with full IK (max_ik / map)':<48}"
          f"{rc['agreement_with_ik']:>6.3f}/{rc['agreement_with_ik_map_only']:.3f}")
    print(f"{'reach map build s (first call; cached after)':<48}{rc['map_seconds_first_call']:>12.1f}")
    for r, s in rc["shell_share"].items():
        ik = s["ik"]
        print(f"{'shell share r=%s m left/right/either (IK)' % r:<48}"
              f"{ik['left']:.3f}/{ik['right']:.3f}/{ik['either']:.3f}" + ("  either >= 0.85" if r == "0.4" else ""))
    for name, d in out["disturbance"].items():
        print(f"{'%d moves %s: max shift mm / deg, ok rate' % (d['moves'], name):<48}"
              f"{d['max_object_shift_mm']:>7.3f} / {d['max_object_turn_deg']:.3f}, {d['ok_rate']:.2f}  <= 1 / 0.5")
    for name, res in out["flip"].items():
        target = ">= 0.9" if name in ("cheezit", "rubiks", "spam") else "report"
        print(f"{'flip %s success / s wall per flip' % name:<48}{res['success_rate']:>6.2f} /"
              f"{res['seconds_wall_per_flip']:>5.2f}  {target}, <= 5 s")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
