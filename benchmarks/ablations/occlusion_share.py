"""How often does the robot hide the object? The occlusion labels of finished runs, tabulated.

For every run folder under ROOT it reads ``captures/captures.jsonl`` (the training captures, with
each one's ``unknown_share``, the share of the image that is unknown, and ``hidden_share``, the
share of the object's predicted projection the robot hides) and ``captures/set_aside.jsonl`` (the
captures set aside as occluded, or by the collapse guard), and prints one row per run and a total:
captures, captures with any unknown pixel, captures in which the robot hides part of the object,
captures set aside.

    python benchmarks/ablations/occlusion_share.py ROOT [ROOT ...]
    python benchmarks/ablations/occlusion_share.py --run-table1-flip-seed 0 --ray OUT  # Table I's flip runs, seed 0
    python benchmarks/ablations/occlusion_share.py --replay results/2026-12-18/runs --seed 0  # re-take recorded views

``--replay`` needs no captures: it takes the chosen view of every iteration recorded in the
``iterations.jsonl`` of a folder's ``*_flip_s<seed>`` runs again in the workcell (the object upright
before the run's flip, turned over after it, as the external flip puts it), labels it with
:mod:`actnerf_lite.perception.occlusion` and counts the captures in which the robot hides part of the object
(against the simulator's object mask) and those the loop would now set aside.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def run_counts(folder: Path) -> dict:
    """The occlusion counts of one run folder."""
    caps = _rows(folder / "captures" / "captures.jsonl")
    aside = _rows(folder / "captures" / "set_aside.jsonl")
    labelled = [c for c in caps if "unknown_share" in c]
    return {"run": folder.name, "captures": len(caps), "labelled": len(labelled),
            "with_unknown": sum(c["unknown_share"] > 0 for c in labelled),
            "object_hidden": sum(c["hidden_share"] > 0 for c in labelled),
            "max_hidden_share": max((c["hidden_share"] for c in labelled), default=0.0),
            "set_aside_occluded": sum(a.get("reason", "occluded") == "occluded" or "hidden_share" in a for a in aside
                                      if "view" not in a),
            "set_aside_collapse": sum("view" in a for a in aside)}


def replay_counts(folder: Path) -> dict:
    """Re-take the chosen views recorded in a run folder and label them (see the module docstring)."""
    import numpy as np

    from actnerf_lite import geometry as geo
    from actnerf_lite.objects import load_object
    from actnerf_lite.perception.occlusion import MAX_HIDDEN_SHARE, hidden_share, unknown_pixels
    from actnerf_lite.robot.workcell import Workcell

    cfg = json.loads((folder / "config.json").read_text())["loop"]
    obj = load_object(cfg["object"])
    wc = Workcell(obj=obj, image_size=cfg["image_size"])
    n = hidden = aside = unknown_any = 0
    worst = 0.0
    try:
        for rec in _rows(folder / "iterations.jsonl"):
            if rec.get("flip", {}).get("executed") and rec["flip"].get("true_rot_err_deg", 0.0) < 90.0:
                T = wc.believed_object_pose
                R = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])
                low = float((np.asarray(obj.mesh.vertices) @ R.T)[:, 2].min())
                wc.reset()
                wc.place_object(geo.make_pose(R, (T[0, 3], T[1, 3], wc.layout.table_top_z + 0.002 - low)),
                                set_belief=True)
            if "camera_obj" not in rec or rec.get("fallbacks", 0) < 0:
                continue
            T_world = wc.believed_object_pose @ np.asarray(rec["camera_obj"], float)
            try:
                res = wc.move(T_world, arm=rec.get("arm") or None)
            except ValueError:
                continue
            if not res.ok:
                continue
            cap = wc.capture()
            T_obj_cam = geo.invert(wc.believed_object_pose) @ cap.T_world_cam
            unk = unknown_pixels(wc.robot_pixels(cap), cap.depth, T_obj_cam, cap.intr, obj.box_half_size)
            share = hidden_share(unk, cap.object_mask)
            n += 1
            unknown_any += bool(unk.any())
            hidden += share > 0
            aside += share > MAX_HIDDEN_SHARE
            worst = max(worst, share)
    finally:
        wc.close()
    return {"run": folder.name, "captures": n, "labelled": n, "with_unknown": unknown_any, "object_hidden": hidden,
            "max_hidden_share": worst, "set_aside_occluded": aside, "set_aside_collapse": 0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("roots", nargs="*", help="folders holding run folders (or run folders themselves)")
    ap.add_argument("--run-table1-flip-seed", type=int, default=None, metavar="K",
                    help="first run (or finish) seed K of Table I's section with grasping into OUT/runs")
    ap.add_argument("--ray", default=None, metavar="OUT", help="with --run-table1-flip-seed: the output folder, "
                    "runs on a local Ray")
    ap.add_argument("--replay", default=None, metavar="RUNS", help="re-take the recorded views of RUNS/*_flip_s<seed>")
    ap.add_argument("--seed", type=int, default=0, help="with --replay: the seed whose flip runs to re-take")
    a = ap.parse_args()
    roots = [Path(r) for r in a.roots]
    if a.run_table1_flip_seed is not None:
        from actnerf_lite.configs import POLICY_NAMES, LoopConfig
        from actnerf_lite.experiments.sweeps import run_many
        from actnerf_lite.experiments.tables import section_configs
        from actnerf_lite.objects import OBJECT_NAMES

        out = Path(a.ray or "results_occlusion") / "runs"
        cfgs = section_configs("iterations_flip", OBJECT_NAMES, POLICY_NAMES, [a.run_table1_flip_seed],
                               LoopConfig(), "policy")
        run_many(cfgs, out, use_ray=a.ray is not None)
        roots.append(out)
    folders = sorted({f.parent.parent for r in roots for f in r.glob("**/captures/captures.jsonl")})
    counts = [run_counts(f) for f in folders]
    if a.replay:
        replayed = sorted(Path(a.replay).glob(f"*_flip_s{a.seed}"))
        counts += [replay_counts(f) for f in replayed]
        folders += replayed
    total = {"captures": 0, "labelled": 0, "with_unknown": 0, "object_hidden": 0, "set_aside_occluded": 0,
             "set_aside_collapse": 0}
    print("| run | captures | with unknown pixels | object partly hidden | max hidden share | set aside "
          "(occluded / collapse) |\n| --- | --- | --- | --- | --- | --- |")
    for c in counts:
        for k in total:
            total[k] += c[k]
        print(f"| {c['run']} | {c['captures']} | {c['with_unknown']} | {c['object_hidden']} | "
              f"{c['max_hidden_share']:.3f} | {c['set_aside_occluded']} / {c['set_aside_collapse']} |")
    n = max(total["labelled"], 1)
    print(f"| **all {len(folders)} runs** | {total['captures']} | {total['with_unknown']} "
          f"({100 * total['with_unknown'] / n:.1f} %) | {total['object_hidden']} "
          f"({100 * total['object_hidden'] / n:.1f} %) | | {total['set_aside_occluded']} / "
          f"{total['set_aside_collapse']} |")


if __name__ == "__main__":
    main()
