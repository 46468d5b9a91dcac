"""Benchmark of the flip grasp and pose re-acquisition.

    python benchmarks/timings/bench_pose_recovery.py [--cases 6] [--placements 10] [--objects cheezit rubiks spam]
                                                     [--skip-grasp] [--skip-recovery] [--out bench_pose_recovery.json]

1. **Re-acquisition, full protocol vs the loop's preset** (targets: full <= 60 s, loop <= ~10 s):
   ``RecoveryConfig()`` (4 captures at 64 px, Nelder-Mead, COBYLA and Powell each from the nominal
   pose and 5 perturbed starts, then the Adam polish) and ``RecoveryConfig.loop()`` (Powell from
   the nominal pose and one perturbed start, then the polish) on the same ``--cases`` post-flip
   errors of the cheezit box (Table III's cases) and a model fitted on views over the whole sphere;
   prints seconds, evaluations, the errors and the tight / loose success of each.
2. **Grasp success** (target >= 8/10 per box-like object): for each object, a partial model
   (hemisphere views only, as before a flip), :func:`actnerf_lite.perception.grasping.best_grasp`, then on
   each of ``--placements`` seeded placements (yaw +-15 deg, offset +-1 cm) the highest-scored
   grasp the flip planner can execute there (``choose_feasible``; ``--no-feasibility``: the
   best-scored one regardless) executed as a flip in the MuJoCo workcell.

Writes JSON with ``os.getloadavg()`` before and after: on a shared 2-core machine timings depend on
the load.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.configs import GraspConfig, RecoveryConfig
from actnerf_lite.experiments.table3 import CAPTURE_INTR, LOOSE, TIGHT, post_flip_cases, render_captures, within
from actnerf_lite.nerf.ensemble import FitConfig
from actnerf_lite.nerf.training import fit_object
from actnerf_lite.objects.views import GroundTruthRenderer
from actnerf_lite.perception.grasping import best_grasp, choose_feasible
from actnerf_lite.perception.pose_recovery import reacquire
from actnerf_lite.robot.flip import workcell_check

PRESETS = {"full": RecoveryConfig, "loop": RecoveryConfig.loop}


def _fit(name: str, view_set: str, steps: int, seed: int = 0):
    run = fit_object(name, view_set=view_set, n_views=20, image_size=32, members=5, steps=steps, seed=seed,
                     progress=False, n_validation=1,
                     config=FitConfig(batch_rays=2048, n_samples=32, lr_decay_steps=400))
    run.renderer.close()
    return run


def bench_recovery(cases: int, steps: int) -> dict:
    run = _fit("cheezit", "sphere", steps)
    rows = []
    with GroundTruthRenderer(run.obj, CAPTURE_INTR) as renderer:
        for i, case in enumerate(post_flip_cases(run.obj, cases, seed=11)):
            caps = render_captures(renderer, case.T_true, case.T_world_cams)
            for preset, make in PRESETS.items():  # the two presets alternate, so they share the load
                rec = reacquire(run.ensemble, caps, CAPTURE_INTR, case.T_nominal, make())
                rot, trans = geo.pose_error(rec.T_world_obj, case.T_true)
                rows.append({"case": i, "preset": preset, "seconds": rec.seconds, "n_runs": len(rec.runs),
                             "n_evals": rec.n_evals, "start_error": case.error, "rot_err_deg": rot,
                             "trans_err_m": trans, "loss_per_image": rec.loss_per_image, "ok": rec.ok,
                             "tight": within(rec.T_world_obj, case.T_true, TIGHT),
                             "loose": within(rec.T_world_obj, case.T_true, LOOSE), "load": os.getloadavg()[0]})
                print(f"{preset:4s} recovery: {rec.seconds:5.1f} s, {rec.n_evals} evals, error {case.error[0]:.1f} deg"
                      f" / {case.error[1] * 1000:.1f} mm -> {rot:.2f} deg / {trans * 1000:.1f} mm", flush=True)
    out = {"cases": rows, "fit_steps": run.report.steps}
    for preset in PRESETS:
        mine = [r for r in rows if r["preset"] == preset]
        out[preset] = {"seconds_mean": float(np.mean([r["seconds"] for r in mine])),
                       "seconds_max": float(np.max([r["seconds"] for r in mine])),
                       "tight": f"{sum(r['tight'] for r in mine)}/{len(mine)}",
                       "loose": f"{sum(r['loose'] for r in mine)}/{len(mine)}"}
    out["loop_over_full_seconds"] = out["loop"]["seconds_mean"] / out["full"]["seconds_mean"]
    return out



def bench_grasp(objects: list[str], placements: int, steps: int, feasible: bool = True) -> dict:
    from actnerf_lite.robot.workcell import Workcell

    out = {}
    for name in objects:
        run = _fit(name, "hemisphere", steps)
        g = best_grasp(run.ensemble, GraspConfig())
        if g.best is None:
            out[name] = {"successes": 0, "placements": placements, "reason": "no grasp survived pruning"}
            continue
        wc = Workcell(name, seed=0)
        check = workcell_check(wc) if feasible else None
        rng = np.random.default_rng(0)
        results = []
        for _ in range(placements):
            yaw, off = rng.uniform(-15, 15), rng.uniform(-0.01, 0.01, 2)
            wc.reset(yaw_deg=yaw, offset_xy=(float(off[0]), float(off[1])))
            choice = choose_feasible(g, check) if check else g
            if choice.best is None:
                results.append({"yaw_deg": yaw, "success": False, "reason": "no executable grasp"})
                continue
            r = wc.flip(choice.best.to_sim_grasp())
            results.append({"yaw_deg": yaw, "success": r.ok, "reason": r.reason, "score": choice.best.score,
                            "closing_axis": choice.best.closing_axis.tolist(),
                            "rot_err_deg": r.rot_err_deg, "pos_err_m": r.pos_err_m})
        wc.close()
        n_ok = sum(r["success"] for r in results)
        b = g.best
        out[name] = {"successes": n_ok, "placements": placements, "score": b.score, "theta": b.theta,
                     "u_d": b.u_d, "opacity": b.opacity, "width_m": b.width, "center": b.center.tolist(),
                     "closing_axis": b.closing_axis.tolist(), "flip_possible": g.flip_possible,
                     "kept": len(g.candidates), "pruned": g.prune_counts, "runs": results}
        print(f"grasp {name}: {n_ok}/{placements} flips, G_s {b.score:.0f}, width {b.width * 100:.1f} cm, "
              f"reasons {sorted({r['reason'] for r in results})}", flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=6)
    p.add_argument("--placements", type=int, default=10)
    p.add_argument("--objects", nargs="+", default=["cheezit", "rubiks", "spam"])
    p.add_argument("--steps", type=int, default=300, help="fit steps per model")
    p.add_argument("--skip-grasp", action="store_true")
    p.add_argument("--skip-recovery", action="store_true")
    p.add_argument("--no-feasibility", action="store_true",
                   help="flip the best-scored grasp even if the planner cannot execute it")
    p.add_argument("--out", default="bench_pose_recovery.json")
    a = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    report: dict = {"loadavg_before": os.getloadavg()}
    t0 = time.perf_counter()
    if not a.skip_recovery:
        report["recovery"] = bench_recovery(a.cases, a.steps)
    if not a.skip_grasp:
        report["grasp"] = bench_grasp(a.objects, a.placements, a.steps, not a.no_feasibility)
    report["seconds"] = time.perf_counter() - t0
    report["loadavg_after"] = os.getloadavg()
    with open(a.out, "w") as fh:
        json.dump(report, fh, indent=1, default=float)
    print(json.dumps({k: v for k, v in report.items() if k.startswith(("load", "seconds"))}, default=float))
    if "recovery" in report:
        r = report["recovery"]
        for preset, target in (("full", 60), ("loop", 10)):
            x = r[preset]
            print(f"re-acquisition {preset}: {x['seconds_mean']:.1f} s mean, {x['seconds_max']:.1f} s max "
                  f"(target <= {target} s); tight {x['tight']}, loose {x['loose']}")
        print(f"loop / full seconds: {r['loop_over_full_seconds']:.2f}")
    for name, g in report.get("grasp", {}).items():
        print(f"grasp flip {name}: {g['successes']}/{g['placements']} (target >= 8)")


if __name__ == "__main__":
    main()
