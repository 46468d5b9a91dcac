"""``python -m actnerf_lite run``: one active-learning run in the workcell (the kit's main job)."""
from __future__ import annotations

import argparse
import sys
import time

from actnerf_lite.cli_flags import add_config_flags, config_from_args
from actnerf_lite.configs import MEASURES, POLICY_NAMES, PROTOCOLS, LoopConfig, with_protocol

HELP = "run the active-learning loop in the workcell: learn an object's NeRF by choosing views (and flipping it)"

#: The flags whose spelling, choices or help is not the generated one (every other LoopConfig field,
#: nested ones too, has its generated flag: ``--initial-views``, ``--planner.k``, ``--recovery.loss``).
FLAGS: dict[str, dict] = {
    "object": {"help": "basket, cheezit, mug, rubiks, spam, a marked variant (cheezit_marked, ...: the bottom a "
                      "chequerboard), a YCB scan (ycb_cracker_box, ... from ACTNERF_YCB_DIR) or a textured .obj"},
    "object_size": {"option_strings": ["--size", "--object-size"], "metavar": "M",
                    "help": "rescale the object so that its largest extent is M metres (default: its real size; "
                            "a mesh file's own units are read as metres)"},
    "up_axis": {"choices": ["z", "y"],
                "help": "the mesh file's up direction; y (the usual export) is turned z-up"},
    "policy": {"choices": POLICY_NAMES, "help": "how the next view is chosen"},
    "masks": {"choices": ["classical", "sim", "none"],
              "help": "segment captures with the classical segmenter, take the simulator's ids, or train on the "
                      "whole captures (none: Fig. 6's 'without S')"},
    "planner.measure": {"option_strings": ["--measure", "--planner.measure"],
                        "choices": [m for m in MEASURES if m != "depth"],
                        "help": "uncertainty measure of the 'ours' policy (Table II)"},
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_flags(p, LoopConfig, flags=FLAGS)
    p.add_argument("--protocol", choices=PROTOCOLS, default="kit",
                   help="kit (default): the flip waits for --min-views-before-flip views, the re-acquired pose is "
                        "refined while the model trains, ActiveNeRF trains on the stable loss; paper: the method as "
                        "the paper states it (flip as soon as a grasp passes, the re-acquired pose kept, "
                        "ActiveNeRF's own loss). Flags given beside it win")
    p.add_argument("--out", default=None, help="run folder (default runs/<object>_<policy>[_flip]_s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    p.add_argument("--json", action="store_true", help="print the final metrics as one JSON object on the last line")


def run(args: argparse.Namespace) -> dict:
    from actnerf_lite.active.loop import ActiveLearningLoop, default_run_dir, describe
    from actnerf_lite.objects import check_mesh_units
    from actnerf_lite.progress import progress

    cfg = config_from_args(args, LoopConfig, base=with_protocol(LoopConfig(), args.protocol))
    if not args.resume and cfg.object_size is None:
        check_mesh_units(cfg.object, cfg.up_axis)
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
