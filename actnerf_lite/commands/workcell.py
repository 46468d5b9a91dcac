"""``python -m actnerf_lite workcell {reach,flip,show}``: the dual-Franka workcell from the shell.

* ``reach --radius R [--method ik|map]``: reachable share of the view shell (300 poses, elevation
  10-90 degrees) per arm and for either arm, by IK for every pose or from the cached map.
* ``flip --object NAME --trials N [--seed K]``: flip success rate over random placements, the
  orientation/position error of each trial against the intended flip, seconds per flip.
* ``show --object NAME --html FILE``: a standalone Meshcat page of the workcell.
"""
from __future__ import annotations

import argparse
import time

HELP = "dual-Franka MuJoCo workcell: reachability, flip trials, Meshcat page"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    reach = sub.add_parser("reach", help="reachable share of the view shell at a radius")
    reach.add_argument("--radius", type=float, default=0.4, help="shell radius around the object centre, m")
    reach.add_argument("--object", default="cheezit", help="object on the table (sets the centre height)")
    reach.add_argument("--poses", type=int, default=300, help="number of shell poses")
    reach.add_argument("--method", choices=("ik", "map"), default="ik",
                       help="ik: solve IK (+ clearance check) for every pose; map: ask the cached reachability map")
    flip = sub.add_parser("flip", help="flip success rate over random placements")
    flip.add_argument("--object", default="cheezit")
    flip.add_argument("--trials", type=int, default=10)
    flip.add_argument("--seed", type=int, default=0)
    flip.add_argument("--max-yaw", type=float, default=15.0, help="placement yaw range +-, degrees")
    show = sub.add_parser("show", help="write a standalone Meshcat HTML page of the workcell")
    show.add_argument("--object", default="cheezit")
    show.add_argument("--html", required=True, help="output file")
    for p in (reach, flip, show):
        p.add_argument("--json", action="store_true", help="print the result as one JSON object (last line)")


def run(args: argparse.Namespace) -> dict:
    from actnerf_lite.robot.workcell import Workcell

    if args.action == "reach":
        from actnerf_lite.robot.reach import reachable_share

        if not 0.05 <= args.radius <= 2.0:
            raise ValueError(f"--radius must be between 0.05 and 2 m, got {args.radius}")
        if args.poses < 1:
            raise ValueError(f"--poses must be at least 1, got {args.poses}")
        wc = Workcell(args.object)
        t0 = time.perf_counter()
        share = reachable_share(wc, args.radius, args.poses, method=args.method)
        return {"radius_m": args.radius, "object": wc.object_name, "poses": args.poses,
                "method": args.method, **{f"share_{k}": v for k, v in share.items()},
                "seconds": time.perf_counter() - t0}
    if args.action == "flip":
        from actnerf_lite.robot.trials import flip_trials

        if args.trials < 1:
            raise ValueError("--trials must be at least 1")
        out = flip_trials(args.object, args.trials, args.seed, max_yaw_deg=args.max_yaw)
        if not args.json:
            for r in out["per_trial"]:
                print(f"trial {r['trial']:2d} yaw {r['yaw_deg']:+6.1f}  {'ok  ' if r['ok'] else 'FAIL'} "
                      f"rot {r['rot_err_deg']:6.2f} deg  pos {1000 * r['pos_err_m']:6.1f} mm  "
                      f"{r['seconds_wall']:.2f} s  {r['reason'] if not r['ok'] else ''}")
            out = {k: v for k, v in out.items() if k != "per_trial"}
        return out
    if args.action == "show":
        try:
            from actnerf_lite import viz
        except ImportError as exc:
            raise ValueError(f"the Meshcat viewer is unavailable ({exc}); install meshcat") from exc
        wc = Workcell(args.object)
        path = viz.static_html(wc, args.html)
        return {"html": str(path), "object": wc.object_name}
    raise ValueError(f"unknown action {args.action!r}")
