"""Benchmark of the workcell against the targets of issue 3 (2 CPU cores).

    python benchmarks/bench_workcell.py [--trials 10] [--views 20] [--out runs/bench_workcell.json]

Measures: Move + Capture seconds per view (target <= 0.5 s), reachability query seconds for 300
candidate poses (<= 1 s), reachable share of the view shell at r = 0.3/0.4/0.5 m per arm and for
either (>= 85 % at 0.4 m), flip success over random placements (yaw +-15 deg, offsets +-1 cm) per
object (>= 9/10 for cheezit, rubiks, spam; reported for mug and basket) and seconds per flip
(<= 5 s). Records the machine load (os.getloadavg) before and after.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np  # noqa: E402

from actnerf_lite import geometry as geo  # noqa: E402
from actnerf_lite.objects import OBJECT_NAMES  # noqa: E402
from actnerf_lite.sim.flip import flip_trials  # noqa: E402
from actnerf_lite.sim.workcell import Workcell, reachable_share  # noqa: E402


def bench_move_capture(wc: Workcell, views: int, seed: int) -> dict:
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(seed)
    poses = geo.look_at(geo.sample_shell(4 * views, 0.3, 0.45, rng, 15, 85, center=c), c)
    poses = poses[wc.reachable(poses)][:views]
    wc.capture("left", noise=True)  # create the GL context outside the timing
    times, sim, failed = [], [], 0
    for T in poses:
        t0 = time.perf_counter()
        mr = wc.move(T)
        if mr.ok:
            wc.capture(mr.arm, noise=True)
            times.append(time.perf_counter() - t0)
            sim.append(mr.seconds_sim)
        else:
            failed += 1
    return {"views": len(times), "move_failed": failed, "image_px": wc.intr.width,
            "seconds_per_view_mean": float(np.mean(times)), "seconds_per_view_median": float(np.median(times)),
            "seconds_per_view_max": float(np.max(times)), "sim_seconds_per_move_mean": float(np.mean(sim))}


def bench_reachability(wc: Workcell, seed: int) -> dict:
    t0 = time.perf_counter()
    wc.reach_map()
    t_map = time.perf_counter() - t0
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(seed)
    r0 = 0.35  # the planner's shell: 0.8 r0 .. 1.2 r0, all directions (below-table ones are filtered)
    poses = geo.look_at(geo.sample_shell(300, 0.8 * r0, 1.2 * r0, rng, center=c), c)
    t0 = time.perf_counter()
    fast = wc.reachable(poses)
    t_query = time.perf_counter() - t0
    exact = np.array([any(wc.solve_ik(a, T).ok for a in ("left", "right")) if wc._above_table(T[None, :3, 3])[0]
                      else False for T in poses])
    shares = {}
    for r in (0.3, 0.4, 0.5):
        shares[str(r)] = {"ik": reachable_share(wc, r, 300, exact=True),
                          "map_query": reachable_share(wc, r, 300, exact=False)}
    return {"map_seconds_first_call": t_map, "query_seconds_300": t_query,
            "query_agreement_with_ik": float(np.mean(fast == exact)), "query_reachable": float(fast.mean()),
            "shell_share": shares}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench_workcell.json")
    args = ap.parse_args()
    out = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_before": os.getloadavg()}}
    t0 = time.perf_counter()
    wc = Workcell("cheezit", seed=args.seed)
    out["workcell_build_seconds"] = time.perf_counter() - t0
    out["reachability"] = bench_reachability(wc, args.seed)
    out["move_capture"] = bench_move_capture(wc, args.views, args.seed)
    out["flip"] = {}
    for name in OBJECT_NAMES:
        res = flip_trials(name, args.trials, seed=args.seed)
        out["flip"][name] = res
    out["machine"]["load_after"] = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))

    mc, rc = out["move_capture"], out["reachability"]
    print(f"load average before {out['machine']['load_before']}, after {out['machine']['load_after']}")
    print(f"{'measure':<44}{'value':>12}  target")
    print(f"{'Move+Capture s/view (mean, %d px)' % mc['image_px']:<44}{mc['seconds_per_view_mean']:>12.3f}  <= 0.5")
    print(f"{'Move+Capture s/view (max)':<44}{mc['seconds_per_view_max']:>12.3f}")
    print(f"{'reachable() s / 300 poses (map cached)':<44}{rc['query_seconds_300']:>12.3f}  <= 1")
    print(f"{'reachable() agreement with full IK':<44}{rc['query_agreement_with_ik']:>12.3f}")
    print(f"{'reach map build s (first call; cached after)':<44}{rc['map_seconds_first_call']:>12.1f}")
    for r, s in rc["shell_share"].items():
        ik = s["ik"]
        print(f"{'shell share r=%s m left/right/either (IK)' % r:<44}"
              f"{ik['left']:.3f}/{ik['right']:.3f}/{ik['either']:.3f}" + ("  either >= 0.85" if r == "0.4" else ""))
    for name, res in out["flip"].items():
        target = ">= 0.9" if name in ("cheezit", "rubiks", "spam") else "report"
        print(f"{'flip %s success / s wall per flip' % name:<44}{res['success_rate']:>6.2f} /"
              f"{res['seconds_wall_per_flip']:>5.2f}  {target}, <= 5 s")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
