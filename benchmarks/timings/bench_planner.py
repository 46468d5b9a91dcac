"""Benchmark of the next-best-action planner and the grasp check at the loop's real-mode defaults.

    python benchmarks/timings/bench_planner.py [--object cheezit] [--seeds 10] [--grad-seeds 3]

Fits an ensemble on top views only (``fit_object(view_set="top")`` at its defaults, cached under
~/.cache/actnerf_lite as tensors and arrays), builds the robot state from the MuJoCo workcell (real
reachability) with the flip on offer being the real one (the best grasp the flip planner can
execute, and the object pose its flip intends), and measures

1. candidate scoring: seconds per pose and rank agreement (Spearman) with a 48 px / 64-sample
   reference, for several render resolutions and sample counts;
2. the grasp check of an iteration, ``best_grasp(...)`` + ``choose_feasible(workcell_check(wc))``:
   seconds (target <= ~3 s);
3. one decision at default settings, with and without the flip branch: seconds (target <= 4 s);
4. whether the chosen pose sees the unseen region of the top-only model (camera below the
   object's centre, or the flip branch wins) on each seed (target >= 9/10);
5. the share of local refinements that lower their start's loss, for the derivative-free pattern
   search (default) and the authors' Adam gradient refinement (target >= 90 %).

Prints a table and writes JSON (``--out``), with ``os.getloadavg()`` before and after: on a shared
2-core machine timings depend on the load. ``--threads`` overrides torch's thread count.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import actnerf_lite  # noqa: F401  (first: passive OpenMP waiting must be set before torch loads)

# isort: split
import numpy as np
import torch
from scipy.stats import spearmanr

from actnerf_lite import geometry as geo
from actnerf_lite.active import planning as pl
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.config import fast_or
from actnerf_lite.configs import PlannerConfig
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.nerf import uncertainty as unc
from actnerf_lite.progress import track


def fitted_model(name: str, view_set: str = "top", seed: int = 0):
    """A ``fit_object(name, view_set)`` ensemble at its defaults and its dataset, cached by settings
    (the model with ``NerfEnsemble.save``, the views as a plain ``.npz``)."""
    from actnerf_lite.nerf.dataset import ViewDataset
    from actnerf_lite.nerf.ensemble import NerfEnsemble
    from actnerf_lite.nerf.training import fit_object

    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "actnerf_lite"
    stem = cache / f"bench_planner_{name}_{view_set}_seed{seed}{'_fast' if fast_or(False, True) else ''}"
    model, views = stem.with_suffix(".pt"), stem.with_suffix(".npz")
    if model.exists() and views.exists():
        with np.load(views, allow_pickle=False) as d:
            dataset = ViewDataset()
            dataset.extend(d["rgb"], d["mask"], d["poses"], Intrinsics(*d["intr"].tolist()))
            return NerfEnsemble.load(model), dataset, float(d["fit_seconds"])
    t0 = time.perf_counter()
    run = fit_object(name, view_set=view_set, seed=seed, n_validation=4)
    fit_s = time.perf_counter() - t0
    run.renderer.close()
    cache.mkdir(parents=True, exist_ok=True)
    run.ensemble.save(model)
    intr = run.intr
    np.savez(views, rgb=run.train.rgb, mask=run.train.mask, poses=run.train.poses,
             intr=np.array([intr.width, intr.height, intr.fovy_deg]), fit_seconds=fit_s)
    return run.ensemble, run.dataset, fit_s


def scoring_table(ens, r0: float, settings: list[tuple[int, int]], n: int = 48) -> list[dict]:
    """Seconds per pose and Spearman rank correlation against a 48 px / 64-sample reference."""
    P = unc.sphere_poses(n, r0, seed=7)
    ref = unc.pose_uncertainty(ens, P, Intrinsics(48, 48, CAMERA_FOVY_DEG), n_samples=64).scores
    rows = []
    for size, ns in settings:
        t0 = time.perf_counter()
        s = unc.pose_uncertainty(ens, P, Intrinsics(size, size, CAMERA_FOVY_DEG), n_samples=ns).scores
        dt = time.perf_counter() - t0
        rows.append({"image_size": size, "samples": ns, "ms_per_pose": 1000 * dt / n,
                     "spearman_vs_48px": float(spearmanr(s, ref)[0])})
    return rows


def state_for_seed(base: pl.RobotState, seed: int, r0: float) -> pl.RobotState:
    """The workcell's state with each arm's camera at a random top view on its own side (where
    it would be after capturing the top-view training images)."""
    rng = np.random.default_rng(1000 + seed)
    c = base.T_world_obj[:3, 3]
    cams = {}
    for arm in base.arm_cameras:
        side = np.sign(base.arm_bases[arm][0]) if base.arm_bases else 1.0
        az = np.radians(rng.uniform(-60, 60)) + (0.0 if side > 0 else np.pi)
        el = np.radians(rng.uniform(35, 85))
        eye = c + r0 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        cams[arm] = geo.look_at(eye, c)
    return replace(base, arm_cameras=cams)


def refinement_stats(action: pl.Action) -> tuple[int, int]:
    """(refinements that strictly lowered their start's loss, refinements)."""
    lowered = total = 0
    for b in action.branches.values():
        lowered += int(np.sum(b.refined_losses < b.start_losses - 1e-9))
        total += len(b.start_losses)
    return lowered, total


def grasp_check(ens, wc, repeats: int = 3) -> tuple[object, list[float]]:
    """The loop's grasp check (best grasp the flip planner can execute), timed ``repeats`` times."""
    from actnerf_lite.perception.grasping import best_grasp
    from actnerf_lite.robot.flip import workcell_check

    secs, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = best_grasp(ens, feasible=workcell_check(wc))
        secs.append(time.perf_counter() - t0)
    return result, secs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="cheezit")
    ap.add_argument("--seeds", type=int, default=fast_or(10, 3))
    ap.add_argument("--grad-seeds", type=int, default=fast_or(3, 1))
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--skip-scoring", action="store_true")
    ap.add_argument("--out", default="benchmarks/timings/results/bench_planner.json")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    from actnerf_lite.robot.workcell import Workcell

    ens, dataset, fit_s = fitted_model(args.object)
    r0 = pl.shell_radius(dataset)
    wc = Workcell(args.object, seed=0)
    t0 = time.perf_counter()
    wc.reach_map()
    reach_map_s = time.perf_counter() - t0
    grasp, grasp_s = grasp_check(ens, wc)
    flip_pose = grasp.plan.T_world_obj_intended if grasp.plan is not None else None
    base = pl.RobotState.from_workcell(wc, flip_pose=flip_pose)
    cfg = PlannerConfig()
    intr = Intrinsics(64, 64, CAMERA_FOVY_DEG)

    scoring = [] if args.skip_scoring else scoring_table(ens, r0, [(12, 24), (16, 32), (20, 32), (24, 32), (32, 64)])

    # the first decision pays one-off costs (IK models, allocator warm-up): timed apart
    t0 = time.perf_counter()
    pl.next_action(ens, state_for_seed(base, 997, r0), intr, cfg, seed=997, dataset=dataset)
    first_decision_s = time.perf_counter() - t0

    rows = []
    lowered = {"pattern": [0, 0], "gradient": [0, 0]}
    for seed in track(range(args.seeds), desc="seeds"):
        state = state_for_seed(base, seed, r0)
        row = {"seed": seed}
        for flip in (False, True):
            a = pl.next_action(ens, state if flip else replace(state, flip_pose=None), intr, cfg, seed=seed,
                               dataset=dataset)
            tag = "flip" if flip else "noflip"
            row.update({f"{tag}_seconds": a.seconds, f"{tag}_kind": a.kind, f"{tag}_below": a.below_centre,
                        f"{tag}_elev_deg": float(geo.elevation_deg(a.T_obj_cam[None, :3, 3])[0]),
                        f"{tag}_U": a.U, f"{tag}_Gamma": a.Gamma, f"{tag}_L": a.L,
                        f"{tag}_counts": a.counts, f"{tag}_alternatives": len(a.alternatives_obj)})
            if flip:
                row["flip_branch_L"] = a.branches["flip"].L if "flip" in a.branches else None
                row["move_branch_L"] = a.branches["move"].L
                lo, tot = refinement_stats(a)
                lowered["pattern"][0] += lo
                lowered["pattern"][1] += tot
        if seed < args.grad_seeds:
            a = pl.next_action(ens, state, intr, replace(cfg, refine="gradient"), seed=seed, dataset=dataset)
            lo, tot = refinement_stats(a)
            lowered["gradient"][0] += lo
            lowered["gradient"][1] += tot
            row.update({"gradient_seconds": a.seconds, "gradient_kind": a.kind, "gradient_L": a.L})
        rows.append(row)
    wc.close()

    def sees(r, tag):
        return bool(r[f"{tag}_below"] or r[f"{tag}_kind"] == "flip")
    summary = {
        "object": args.object, "fit_seconds": fit_s, "fit_steps": ens.total_steps, "reach_map_seconds": reach_map_s,
        "r0": r0, "config": dict(cfg.__dict__),
        "grasp_check_seconds": grasp_s, "grasp_score": grasp.best.score if grasp.best is not None else None,
        "flip_possible": grasp.flip_possible, "flip_offered": flip_pose is not None,
        "first_decision_seconds_flip": first_decision_s,
        "decision_seconds_noflip_max": max(r["noflip_seconds"] for r in rows),
        "decision_seconds_noflip_mean": float(np.mean([r["noflip_seconds"] for r in rows])),
        "decision_seconds_flip_max": max(r["flip_seconds"] for r in rows),
        "decision_seconds_flip_mean": float(np.mean([r["flip_seconds"] for r in rows])),
        "sees_unseen_noflip": f"{sum(sees(r, 'noflip') for r in rows)}/{len(rows)}",
        "sees_unseen_flip_offered": f"{sum(sees(r, 'flip') for r in rows)}/{len(rows)}",
        "flip_chosen": f"{sum(r['flip_kind'] == 'flip' for r in rows)}/{len(rows)}",
        "refinement_lowers_pattern": lowered["pattern"][0] / max(lowered["pattern"][1], 1),
        "refinement_lowers_gradient": lowered["gradient"][0] / max(lowered["gradient"][1], 1),
        "refinements_counted": {k: v[1] for k, v in lowered.items()},
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(), "threads": torch.get_num_threads(),
    }
    if scoring:
        print("\ncandidate scoring (48 sphere poses)")
        print(f"{'px':>4} {'samples':>7} {'ms/pose':>8} {'spearman':>9}")
        for s in scoring:
            print(f"{s['image_size']:>4} {s['samples']:>7} {s['ms_per_pose']:>8.1f} {s['spearman_vs_48px']:>9.3f}")
    print("\nper seed: no flip | flip offered")
    print(f"{'seed':>4} {'s':>6} {'elev':>6} {'below':>5} | "
          f"{'s':>6} {'kind':>5} {'elev':>6} {'L_move':>7} {'L_flip':>7}")
    for r in rows:
        print(f"{r['seed']:>4} {r['noflip_seconds']:>6.1f} {r['noflip_elev_deg']:>6.1f} {str(r['noflip_below']):>5} | "
              f"{r['flip_seconds']:>6.1f} {r['flip_kind']:>5} {r['flip_elev_deg']:>6.1f} "
              f"{r['move_branch_L']:>7.3f} "
              f"{r['flip_branch_L'] if r['flip_branch_L'] is not None else float('nan'):>7.3f}")
    print()
    for k, v in summary.items():
        if k != "config":
            print(f"{k:>30}: {v}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"summary": summary, "scoring": scoring, "seeds": rows}, indent=1, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
