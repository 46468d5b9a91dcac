"""``python -m actnerf_lite plan``: fit an ensemble on given views and run one next-best-action decision."""
from __future__ import annotations

import argparse
import time

import numpy as np

HELP = "fit an ensemble on training views and choose the next-best action (move or flip) once"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--object", default="cheezit", help="basket, cheezit, mug, rubiks or spam")
    p.add_argument("--train-views", default="top", choices=["top", "hemisphere", "sphere"],
                   help="where the training cameras are (default: top, the bottom never seen)")
    p.add_argument("--views", type=int, default=None, help="number of training views (default 30, fast 12)")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the fit's time budget)")
    p.add_argument("--seconds", type=float, default=None, help="training seconds")
    p.add_argument("--allow-flip", action="store_true", help="consider the Flip branch")
    p.add_argument("--no-grasp", action="store_true",
                   help="pretend no grasp passes the threshold (flip impossible)")
    p.add_argument("--lam", type=float, default=1.0, help="lambda of L = lambda Gamma - U")
    p.add_argument("--flip-cost", type=float, default=None, help="alpha_3 (default 1.0)")
    p.add_argument("--candidates", type=int, default=None, help="n candidate poses (default 300, fast 64)")
    p.add_argument("--k", type=int, default=None, help="diverse candidates refined (default 10, fast 4)")
    p.add_argument("--refine", default="pattern", choices=["pattern", "gradient", "none"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads (default: torch's own choice; the kit waits passively, "
                        "see actnerf_lite/__init__.py)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def run(args: argparse.Namespace) -> dict:
    import torch

    from actnerf_lite import planning as pl
    from actnerf_lite.geometry import elevation_deg
    from actnerf_lite.objects import OBJECT_NAMES
    from actnerf_lite.sim.workcell import Workcell
    from actnerf_lite.training import fit_object

    if args.object not in OBJECT_NAMES:
        raise ValueError(f"unknown object {args.object!r}: choose one of {', '.join(OBJECT_NAMES)}")
    if args.views is not None and args.views < 1:
        raise ValueError(f"--views must be >= 1, got {args.views}")
    if args.threads is not None:
        if args.threads < 1:
            raise ValueError("--threads must be >= 1")
        torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    fit = fit_object(args.object, kind=args.train_views, n_views=args.views, steps=args.steps,
                     seconds=args.seconds, seed=args.seed, n_validation=4, progress=not args.json)
    fit_s = time.perf_counter() - t0
    wc = Workcell(args.object, seed=args.seed)
    try:
        t1 = time.perf_counter()
        wc.reach_map()  # computed once per object and cached; not part of a decision
        reach_s = time.perf_counter() - t1
        state = pl.RobotState.from_workcell(wc, flip_possible=not args.no_grasp)
        cfg = pl.PlannerConfig(refine=args.refine)
        action = pl.next_action(fit.ensemble, state, wc.intr, allow_flip=args.allow_flip,
                                flip_possible=not args.no_grasp, lam=args.lam, n_candidates=args.candidates,
                                k=args.k, seed=args.seed, dataset=fit.dataset, config=cfg,
                                flip_cost=pl.FLIP_COST if args.flip_cost is None else args.flip_cost)
    finally:
        wc.close()
    out = {"object": args.object, "train_views": args.train_views, "views": len(fit.dataset),
           "fit_steps": fit.report.steps, "fit_seconds": round(fit_s, 2),
           "reach_map_seconds": round(reach_s, 2)}
    out.update(action.summary())
    out["elevation_deg"] = float(elevation_deg(action.T_obj_cam[None, :3, 3])[0])
    out["seconds_per_decision"] = out.pop("seconds")
    if action.notes:
        out["notes"] = "; ".join(action.notes)
    out["pose_obj"] = np.round(action.T_obj_cam, 4).tolist() if args.json else None
    if out["pose_obj"] is None:
        out.pop("pose_obj")
    return out
