"""``python -m actnerf_lite run``: one active-learning run in the workcell (the kit's main job)."""
from __future__ import annotations

import argparse
import sys
import time

from actnerf_lite.configs import POLICY_NAMES, LoopConfig

HELP = "run the active-learning loop in the workcell: learn an object's NeRF by choosing views (and flipping it)"

_DEFAULTS = LoopConfig()


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = _DEFAULTS
    p.add_argument("--object", default=d.object,
                   help=f"basket, cheezit, mug, rubiks, spam or a textured .obj (default {d.object})")
    p.add_argument("--size", type=float, default=d.object_size, metavar="M",
                   help="rescale the object so that its largest extent is M metres (default: its real size; "
                        "a mesh file's own units are read as metres)")
    p.add_argument("--up-axis", default=d.up_axis, choices=["z", "y"],
                   help=f"the mesh file's up direction; y (the usual export) is turned z-up (default {d.up_axis})")
    p.add_argument("--policy", default=d.policy, choices=POLICY_NAMES,
                   help=f"how the next view is chosen (default {d.policy})")
    p.add_argument("--flip", action=argparse.BooleanOptionalAction, default=d.flip,
                   help="allow the robot to flip the object once (default: yes)")
    p.add_argument("--iterations", type=int, default=d.iterations,
                   help=f"iterations after the start (default {d.iterations})")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--budget", type=float, default=d.budget,
                   help="stop before the action that would take the cumulative cost Γ past this "
                        "(paper: 2 without flip, 3 with)")
    p.add_argument("--masks", default=d.masks, choices=["classical", "sim"],
                   help="segment captures with the classical segmenter or take the simulator's ids")
    p.add_argument("--measure", default=d.measure, choices=["rgb", "entropy", "epistemic", "total"],
                   help="uncertainty measure of the 'ours' policy (Table II)")
    p.add_argument("--steps-per-iteration", type=int, default=d.steps_per_iteration,
                   help=f"training steps after each iteration (default {d.steps_per_iteration}; "
                        f"start: {d.initial_steps})")
    p.add_argument("--oracle-pose", action="store_true",
                   help="ablation: after the flip, take the simulator's true pose instead of re-acquiring it "
                        "(what ActiveNeRF's protocol is given)")
    p.add_argument("--no-refine-pose", dest="refine_pose", action="store_false",
                   help="ablation: keep the re-acquired pose after the flip instead of refining it with the "
                        "model (as the paper does); the folder ends in _norefine")
    p.add_argument("--min-views-before-flip", type=int, default=d.min_views_before_flip,
                   help="the robot's own flip waits until the model holds this many views (default "
                        f"{d.min_views_before_flip}; 0: flip as soon as a grasp passes, as the paper's protocol "
                        "does); another value adds _minviews<N> to the folder")
    p.add_argument("--out", default=None, help="run folder (default runs/<object>_<policy>[_flip]_s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    p.add_argument("--json", action="store_true", help="print the final metrics as one JSON object on the last line")


def run(args: argparse.Namespace) -> dict:
    from dataclasses import replace

    from actnerf_lite.active.loop import ActiveLearningLoop, default_run_dir, describe
    from actnerf_lite.objects import check_mesh_units
    from actnerf_lite.progress import progress

    if not args.resume and args.size is None:
        check_mesh_units(args.object, args.up_axis)
    cfg = replace(_DEFAULTS, object=args.object, object_size=args.size, up_axis=args.up_axis, policy=args.policy,
                  flip=args.flip, iterations=args.iterations, seed=args.seed, budget=args.budget, masks=args.masks,
                  measure=args.measure, steps_per_iteration=args.steps_per_iteration, oracle_pose=args.oracle_pose,
                  refine_pose=args.refine_pose, min_views_before_flip=args.min_views_before_flip)
    out = args.out or default_run_dir(cfg)
    terminal = sys.stderr.isatty() and not args.json
    bar = progress(cfg.iterations + 1, "run", enabled=terminal)

    def report(rec: dict) -> None:
        bar.update(1)
        line = describe(rec, loop.cfg.iterations)
        if terminal:
            bar.set_postfix(last=line[:60])
        print(line, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    loop = ActiveLearningLoop(cfg, out, resume=args.resume, on_iteration=report)
    try:
        if loop.folder.finished:
            raise ValueError(f"the run in {loop.folder.path} is finished: see its metrics.json")
        metrics = loop.run()
    except KeyboardInterrupt:
        print(f"\ninterrupted during iteration {loop.iteration + 1}; {loop.folder.path} keeps every finished "
              f"iteration: continue with `python -m actnerf_lite run --resume --out {loop.folder.path}`",
              file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        bar.close()
        loop.close()
    metrics["out"] = str(loop.folder.path)
    metrics["seconds_wall"] = time.perf_counter() - t0
    if not args.json:
        print(f"\nwrote {loop.folder.path}/: metrics.json, curves.png, replay.html, iterations.jsonl, captures/",
              file=sys.stderr)
    return metrics
