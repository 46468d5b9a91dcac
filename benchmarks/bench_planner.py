"""Benchmark of the next-best-action planner (issue 4 targets).

    python benchmarks/bench_planner.py [--object cheezit] [--seeds 10] [--grad-seeds 3]

Fits an ensemble on top views only (cached under ~/.cache/actnerf_lite), builds the robot state
from the MuJoCo workcell (real reachability), and measures

1. candidate scoring: seconds per pose and rank agreement (Spearman) with a 48 px / 64-sample
   reference, for several render resolutions and sample counts;
2. one decision at default settings, with and without the flip branch: seconds (target <= 20 s);
3. whether the chosen pose sees the unseen region of the top-only model (camera below the
   object's centre, or the flip branch wins) on each seed (target >= 9/10);
4. the share of local refinements that lower their start's loss, for the derivative-free pattern
   search (default) and the authors' Adam gradient refinement (target >= 90 %).

Prints a table and writes JSON (``--out``), with ``os.getloadavg()`` before and after: on a shared
2-core machine timings depend on the load. ``--threads`` overrides torch's thread count (the kit
waits passively for OpenMP threads, see actnerf_lite/__init__.py, so the default is fine when busy).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr
from tqdm.auto import tqdm

import actnerf_lite  # noqa: F401  (before torch: passive OpenMP waiting)
from actnerf_lite import geometry as geo
from actnerf_lite import planning as pl
from actnerf_lite import uncertainty as unc
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.config import fast_or


def fitted_model(name: str, views: int, steps: int, res: int, seed: int = 0):
    """A top-views-only ensemble of ``name`` and its dataset, cached by settings."""
    from actnerf_lite.training import fit_object

    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "actnerf_lite"
    path = cache / f"bench_planner_{name}_top_v{views}_s{steps}_r{res}_seed{seed}.pt"
    if path.exists():
        d = torch.load(path, weights_only=False)
        return d["ensemble"], d["dataset"], d["fit_seconds"]
    t0 = time.perf_counter()
    run = fit_object(name, kind="top", n_views=views, res=res, steps=steps, seed=seed, n_validation=4)
    fit_s = time.perf_counter() - t0
    cache.mkdir(parents=True, exist_ok=True)
    torch.save({"ensemble": run.ensemble, "dataset": run.dataset, "fit_seconds": fit_s}, path)
    return run.ensemble, run.dataset, fit_s


def scoring_table(ens, r0: float, settings: list[tuple[int, int]], n: int = 48) -> list[dict]:
    """Seconds per pose and Spearman rank correlation against a 48 px / 64-sample reference."""
    P = unc.sphere_poses(n, r0, seed=7)
    ref = unc.pose_uncertainty(ens, P, Intrinsics(48, 48, 45.0), n_samples=64).scores
    rows = []
    for res, ns in settings:
        t0 = time.perf_counter()
        s = unc.pose_uncertainty(ens, P, Intrinsics(res, res, 45.0), n_samples=ns).scores
        dt = time.perf_counter() - t0
        rows.append({"res": res, "samples": ns, "ms_per_pose": 1000 * dt / n,
                     "spearman_vs_48px": float(spearmanr(s, ref)[0])})
    return rows


def state_for_seed(base: pl.RobotState, seed: int, r0: float) -> pl.RobotState:
    """The workcell's state with each arm's camera at a random top view on its own side (where
    it would be after capturing the top-view training images)."""
    rng = np.random.default_rng(1000 + seed)
    c = base.T_world_obj[:3, 3]
    cams = {}
    for arm, _T in base.arm_cameras.items():
        side = np.sign(base.arm_bases[arm][0]) if base.arm_bases else 1.0
        az = np.radians(rng.uniform(-60, 60)) + (0.0 if side > 0 else np.pi)
        el = np.radians(rng.uniform(35, 85))
        eye = c + r0 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        cams[arm] = geo.look_at(eye, c)
    return pl.RobotState(base.T_world_obj, cams, base.reachable, base.arm_bases, base.flip_possible)


def refinement_stats(action: pl.Action) -> tuple[int, int]:
    """(refinements that strictly lowered their start's loss, refinements)."""
    lowered = total = 0
    for b in action.branches.values():
        lowered += int(np.sum(b.refined_losses < b.start_losses - 1e-9))
        total += len(b.start_losses)
    return lowered, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="cheezit")
    ap.add_argument("--seeds", type=int, default=fast_or(10, 3))
    ap.add_argument("--grad-seeds", type=int, default=fast_or(3, 1))
    ap.add_argument("--views", type=int, default=fast_or(20, 10))
    ap.add_argument("--steps", type=int, default=fast_or(300, 120))
    ap.add_argument("--res", type=int, default=fast_or(48, 32))
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", default="benchmarks/results/bench_planner.json")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    from actnerf_lite.sim.workcell import Workcell

    ens, dataset, fit_s = fitted_model(args.object, args.views, args.steps, args.res)
    r0 = pl.shell_radius(dataset)
    wc = Workcell(args.object, seed=0)
    t0 = time.perf_counter()
    wc.reach_map()
    reach_map_s = time.perf_counter() - t0
    base = pl.RobotState.from_workcell(wc, flip_possible=True)
    cfg = pl.PlannerConfig()
    intr = Intrinsics(64, 64, 45.0)

    scoring = scoring_table(ens, r0, [(12, 24), (16, 32), (20, 32), (24, 32), (32, 64)])

    # the first decision pays one-off costs (IK models, allocator warm-up): timed apart
    t0 = time.perf_counter()
    pl.next_action(ens, state_for_seed(base, 997, r0), intr, allow_flip=True, seed=997,
                   dataset=dataset, config=cfg)
    first_decision_s = time.perf_counter() - t0

    rows = []
    lowered = {"pattern": [0, 0], "gradient": [0, 0]}
    for seed in tqdm(range(args.seeds), desc="seeds"):
        state = state_for_seed(base, seed, r0)
        row = {"seed": seed}
        for flip in (False, True):
            a = pl.next_action(ens, state, intr, allow_flip=flip, seed=seed, dataset=dataset, config=cfg)
            tag = "flip" if flip else "noflip"
            row.update({f"{tag}_seconds": a.seconds, f"{tag}_kind": a.kind, f"{tag}_below": a.below_centre,
                        f"{tag}_elev_deg": float(geo.elevation_deg(a.T_obj_cam[None, :3, 3])[0]),
                        f"{tag}_U": a.U, f"{tag}_Gamma": a.Gamma, f"{tag}_L": a.L,
                        f"{tag}_counts": a.counts})
            if flip:
                row["flip_branch_L"] = a.branches["flip"].L if "flip" in a.branches else None
                row["move_branch_L"] = a.branches["move"].L
                lo, tot = refinement_stats(a)
                lowered["pattern"][0] += lo
                lowered["pattern"][1] += tot
        if seed < args.grad_seeds:
            g = pl.PlannerConfig(refine="gradient")
            a = pl.next_action(ens, state, intr, allow_flip=True, seed=seed, dataset=dataset, config=g)
            lo, tot = refinement_stats(a)
            lowered["gradient"][0] += lo
            lowered["gradient"][1] += tot
            row.update({"gradient_seconds": a.seconds, "gradient_kind": a.kind, "gradient_L": a.L})
        rows.append(row)
    wc.close()

    def sees(r, tag):
        return bool(r[f"{tag}_below"] or r[f"{tag}_kind"] == "flip")
    summary = {
        "object": args.object, "fit_seconds": fit_s, "reach_map_seconds": reach_map_s, "r0": r0,
        "config": {k: v for k, v in cfg.__dict__.items()},
        "first_decision_seconds_flip": first_decision_s,
        "decision_seconds_noflip_max": max(r["noflip_seconds"] for r in rows),
        "decision_seconds_flip_max": max(r["flip_seconds"] for r in rows),
        "decision_seconds_flip_mean": float(np.mean([r["flip_seconds"] for r in rows])),
        "sees_unseen_noflip": f"{sum(sees(r, 'noflip') for r in rows)}/{len(rows)}",
        "sees_unseen_flip_allowed": f"{sum(sees(r, 'flip') for r in rows)}/{len(rows)}",
        "flip_chosen": f"{sum(r['flip_kind'] == 'flip' for r in rows)}/{len(rows)}",
        "refinement_lowers_pattern": lowered["pattern"][0] / max(lowered["pattern"][1], 1),
        "refinement_lowers_gradient": lowered["gradient"][0] / max(lowered["gradient"][1], 1),
        "refinements_counted": {k: v[1] for k, v in lowered.items()},
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(), "threads": args.threads,
    }
    print("\ncandidate scoring (48 sphere poses)")
    print(f"{'res':>4} {'samples':>7} {'ms/pose':>8} {'spearman':>9}")
    for s in scoring:
        print(f"{s['res']:>4} {s['samples']:>7} {s['ms_per_pose']:>8.1f} {s['spearman_vs_48px']:>9.3f}")
    print("\nper seed: no flip | flip allowed")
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
