"""Benchmark of the model-based baselines: ActiveNeRF and FisherRF next to ours, random and furthest.

    python benchmarks/ablations/bench_baselines.py [--object cheezit] [--views 25] [--steps 150] [--seeds 3]

Fits the kit's ensemble and the ActiveNeRF learner on the same top-only views (real-mode sizes:
64 px images, 64^3 voxels), then on each seed times one decision of every policy at its
real-mode defaults (300 candidates) from the same robot state (object at the origin, every pose
reachable, so every candidate is scored), and records whether the chosen camera is below the
object's centre (it looks at the side the top views never saw). Reports seconds per fit step and
per decision, and their ratios to the ensemble's step and to ours' decision (ratios within one
run are what to compare on a shared machine), with ``os.getloadavg()`` before and after.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import actnerf_lite  # noqa: F401  (before torch: passive OpenMP waiting)
from actnerf_lite import geometry as geo
from actnerf_lite.active import planning as pl
from actnerf_lite.active.activenerf import ActiveNeRF, ActiveNeRFPolicy
from actnerf_lite.active.fisherrf import FisherRFPolicy
from actnerf_lite.active.policies import FurthestPolicy, OursPolicy, RandomPolicy
from actnerf_lite.nerf.training import fit_object


def robot_state() -> pl.RobotState:
    """Object at the origin, an arm on each side, every pose reachable."""
    bases = {"left": np.array([-0.5, 0.0, 0.0]), "right": np.array([0.5, 0.0, 0.0])}
    cams = {a: geo.look_at(np.array([np.sign(b[0]) * 0.3, 0.0, 0.25])) for a, b in bases.items()}
    return pl.RobotState(np.eye(4), cams, lambda P: np.ones(len(P), bool), bases)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--object", default="cheezit")
    ap.add_argument("--views", type=int, default=25)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default="bench_baselines.json")
    args = ap.parse_args()
    out: dict = {"args": vars(args), "load_before": os.getloadavg()}

    t0 = time.perf_counter()
    run = fit_object(args.object, view_set="top", n_views=args.views, image_size=64, steps=args.steps, n_validation=1,
                     progress=False)
    ens_step = (time.perf_counter() - t0) / args.steps  # includes rendering the views: an upper bound
    model = ActiveNeRF(run.obj.box_half_size)
    t0 = time.perf_counter()
    model.fit(run.dataset, steps=args.steps, progress=False)
    an_step = (time.perf_counter() - t0) / args.steps
    out["fit_seconds_per_step"] = {"ensemble (5 members)": ens_step, "activenerf": an_step,
                                   "ratio activenerf / ensemble": an_step / ens_step}

    policies = {"ours": (OursPolicy(), run.ensemble), "random": (RandomPolicy(n_samples=300), run.ensemble),
                "furthest": (FurthestPolicy(), run.ensemble), "activenerf": (ActiveNeRFPolicy(), model),
                "fisherrf": (FisherRFPolicy(), run.ensemble)}
    rows = {}
    for name, (policy, learner) in policies.items():
        secs, below = [], []
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            a = policy.choose(learner, run.dataset, robot_state(), run.intr, np.random.default_rng(seed))
            secs.append(time.perf_counter() - t0)
            below.append(bool(a.below_centre))
        rows[name] = {"median_seconds": float(np.median(secs)), "seconds": secs, "below_centre": below}
    for r in rows.values():
        r["ratio_to_ours"] = r["median_seconds"] / rows["ours"]["median_seconds"]
    out["decisions"] = rows
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
