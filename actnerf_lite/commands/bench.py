"""``python -m actnerf_lite bench``: speed of the NeRF ensemble on this machine.

Measures, in one run (so the figures are comparable under the same load):
  * training steps and seconds for a 5-member ensemble to reach the target held-out PSNR
    (validation views above the object, the trained hemisphere) on the Cheez-It box at 64x64 from
    30 views, evaluated every ``--eval-every`` steps (evaluation time excluded), and the seconds
    per step;
  * milliseconds to render one 64x64 view per member;
  * seconds to score the RGB uncertainty of 300 candidate poses at 32x32 with all members, with
    the planner's scoring function and samples per ray;
  * the training-step time of the channel-stacked ensemble against a loop over single members.
The machine's load average is recorded with the figures: on a busy 2-core machine everything is
slower, so compare ratios within one run. The workcell, planner and pose-recovery benchmarks
are scripts under ``benchmarks/timings/``.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from actnerf_lite.configs import FitConfig, FitObjectConfig, PlannerConfig

HELP = "Benchmark the NeRF ensemble: steps and time to a PSNR target, render time, candidate scoring time."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--object", default="cheezit")
    p.add_argument("--target-psnr", type=float, default=27.0)
    p.add_argument("--max-steps", type=int, default=None,
                   help=f"give up after this many training steps (default {2 * FitConfig().steps}: "
                        "twice FitConfig.steps)")
    p.add_argument("--eval-every", type=int, default=25, help="steps between evaluations of the PSNR (default 25)")
    p.add_argument("--max-seconds", type=float, default=None, help="also give up after this much training time")
    p.add_argument("--out", default="runs/bench", help="folder for bench.json")
    p.add_argument("--json", action="store_true")


def _train_to_target(args, image_size: int, views: int) -> dict:
    from actnerf_lite.nerf.metrics import evaluate_psnr
    from actnerf_lite.nerf.training import fit_object

    cap = args.max_steps if args.max_steps is not None else 2 * FitConfig().steps
    if cap < 1 or args.eval_every < 1:
        raise ValueError("--max-steps and --eval-every must be at least 1")
    run = fit_object(args.object, view_set="hemisphere", n_views=views, image_size=image_size, steps=0,
                     progress=False)
    ens = run.ensemble
    trained, history, reached = 0.0, [], None
    while ens.total_steps < cap and (args.max_seconds is None or trained < args.max_seconds):
        trained += ens.fit(run.dataset, steps=min(args.eval_every, cap - ens.total_steps), progress=False).seconds
        p = evaluate_psnr(ens, run.validation)
        history.append((ens.total_steps, round(trained, 2), round(p["psnr_exposed"], 2)))
        if p["psnr_exposed"] >= args.target_psnr:
            reached = (ens.total_steps, trained)
            break
    return {"run": run, "steps_to_target": reached[0] if reached else None,
            "seconds_to_target": reached[1] if reached else None, "history": history,
            "final_psnr_exposed": history[-1][2] if history else float("nan"),
            "steps": ens.total_steps, "seconds_per_step": trained / max(ens.total_steps, 1)}


def _time(fn, repeat: int = 3) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _stacked_vs_loop(run, steps: int = 5) -> dict:
    """Seconds per training step: one channel-stacked 5-member field vs five 1-member fields."""
    from actnerf_lite.nerf.ensemble import NerfEnsemble

    stacked = NerfEnsemble(run.obj.box_half_size, 5, run.ensemble.resolution, seed=1)
    singles = [NerfEnsemble(run.obj.box_half_size, 1, run.ensemble.resolution, seed=10 + k) for k in range(5)]
    t_stacked = _time(lambda: stacked.fit(run.dataset, steps=steps, progress=False), 2) / steps
    t_loop = _time(lambda: [s.fit(run.dataset, steps=steps, progress=False) for s in singles], 2) / steps
    return {"seconds_per_step_stacked": t_stacked, "seconds_per_step_loop": t_loop,
            "loop_over_stacked": t_loop / t_stacked}


def run(args: argparse.Namespace) -> dict:
    import numpy as np
    import torch

    from actnerf_lite.cameras import Intrinsics
    from actnerf_lite.geometry import look_at, sample_shell
    from actnerf_lite.nerf.uncertainty import pose_uncertainty

    load_before = os.getloadavg()[0]
    defaults = FitObjectConfig()
    image_size, views = defaults.image_size, defaults.n_views
    tr = _train_to_target(args, image_size, views)
    ens, run_ = tr["run"].ensemble, tr["run"]
    M = ens.members
    view_ms = _time(lambda: ens.render(run_.validation.poses[:8], run_.intr)) / (8 * M) * 1000
    rng = np.random.default_rng(0)
    r0 = run_.obj.view_radius
    cands = look_at(sample_shell(300, 0.8 * r0, 1.2 * r0, rng))
    small = Intrinsics(32, 32, run_.intr.fovy_deg)
    score_s = _time(lambda: pose_uncertainty(ens, cands, small, "rgb", n_samples=PlannerConfig().score_samples), 1)
    result = {
        "object": run_.obj.name,
        "image_size": image_size,
        "views": views,
        "members": M,
        "target_psnr_exposed": args.target_psnr,
        "steps_to_target": tr["steps_to_target"],
        "seconds_to_target": tr["seconds_to_target"],
        "final_psnr_exposed": tr["final_psnr_exposed"],
        "train_steps": tr["steps"],
        "seconds_per_step": tr["seconds_per_step"],
        "psnr_history": tr["history"],  # (steps, training seconds, PSNR exposed)
        "ms_per_view_per_member": view_ms,
        "seconds_score_300_candidates_32px": score_s,
        **_stacked_vs_loop(run_),
        "torch_threads": torch.get_num_threads(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg()[0],
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(result, indent=2))
    if not args.json:
        _print_table(result)
        return {"written": str(out / "bench.json")}
    return result


def _print_table(r: dict) -> None:
    reached = r["seconds_to_target"]
    rows = [
        (f"seconds to {r['target_psnr_exposed']:.0f} dB (exposed, {r['image_size']}px, {r['views']} views)",
         f"{reached:.1f} ({r['steps_to_target']} steps)" if reached is not None
         else f"not reached: {r['final_psnr_exposed']:.2f} dB after {r['train_steps']} steps"),
        ("seconds per training step", f"{r['seconds_per_step']:.3f}"),
        ("ms per view per member", f"{r['ms_per_view_per_member']:.1f}"),
        ("seconds to score 300 candidates at 32px", f"{r['seconds_score_300_candidates_32px']:.2f}"),
        ("step time, loop / channel-stacked", f"{r['loop_over_stacked']:.2f}x"),
        ("load average before / after", f"{r['load_average_before']:.1f} / {r['load_average_after']:.1f}"),
    ]
    w = max(len(a) for a, _ in rows)
    for a, b in rows:
        print(f"{a:<{w}}  {b}")
