"""How precise is the loop's pose re-acquisition after a flip, and what limits it?

    python benchmarks/ablations/probe_loop_recovery.py RUN_FOLDER [--starts 3] [--out probe_loop_recovery.json]

RUN_FOLDER is a finished ``python -m actnerf_lite run`` folder with a flip (it needs the full folder:
``before_flip.pt``, ``captures/recovery.jsonl`` and ``episode.npz``). Takes the model as it was at
the flip and the four recovery captures the run re-acquired from, reads the true post-flip pose
from the replay, and re-runs :func:`actnerf_lite.perception.pose_recovery.reacquire` from ``--starts`` seeded
starts 8 deg / 15 mm off the truth with the loop's preset, the full Table III protocol and larger
pixel budgets. Prints the loss at the true pose (with the loop's preset) and, for each setting,
the true rotation / position errors and the loss per image reached. A loss below the truth's says
that the partial model, not the optimiser, limits the re-acquisition (paper IV-D).
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--out", default="probe_loop_recovery.json")
    args = ap.parse_args()

    import mujoco
    from PIL import Image
    from scipy.spatial.transform import Rotation

    from actnerf_lite.configs import RecoveryConfig
    from actnerf_lite.nerf.ensemble import NerfEnsemble
    from actnerf_lite.perception.pose_recovery import pose_loss, reacquire
    from actnerf_lite.robot.truth import Truth
    from actnerf_lite.robot.workcell import Workcell

    run = args.run
    for f in ("config.json", "before_flip.pt", "episode.npz", "captures/recovery.jsonl"):
        if not (run / f).is_file():
            raise SystemExit(f"{run / f} is missing: give a full run folder of a run that flipped")
    cfg = json.loads((run / "config.json").read_text())["loop"]
    wc = Workcell(cfg["object"], seed=0, image_size=cfg["image_size"])
    intr = wc.intr
    episode = np.load(run / "episode.npz")
    labels = [str(x) for x in episode["labels"]]
    k_flip = next(i for i, x in enumerate(labels) if x.endswith(":flip"))
    k_cap = next(i for i, x in enumerate(labels) if i > k_flip and x.endswith(":capture"))
    wc.data.qpos[:] = episode["qpos"][k_cap]  # the first recovery capture: the object at rest after the flip
    mujoco.mj_forward(wc.model, wc.data)
    T_true = Truth(wc).object_pose()
    wc.close()

    model = NerfEnsemble.load(run / "before_flip.pt")
    captures = []
    for line in (run / "captures" / "recovery.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["tag"].startswith("recovery") and str(r["iteration"]) == labels[k_flip].split(":")[0]:
            rgb = np.asarray(Image.open(run / "captures" / r["file"]), float)[..., :3] / 255.0
            mask = np.asarray(Image.open(run / "captures" / r["file"].replace(".png", "_mask.png"))) > 127
            captures.append((rgb, mask, np.array(r["T_world_cam"])))
    if not captures:
        raise SystemExit(f"no recovery capture of the flip in {run / 'captures' / 'recovery.jsonl'}")

    def error(T: np.ndarray) -> tuple[float, float]:
        cos = (np.trace(T[:3, :3].T @ T_true[:3, :3]) - 1.0) / 2.0
        rot = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        return rot, float(1000 * np.linalg.norm(T[:3, 3] - T_true[:3, 3]))

    rng = np.random.default_rng(0)
    starts = []
    for _ in range(args.starts):
        axis = rng.normal(size=3)
        T = T_true.copy()
        T[:3, :3] = Rotation.from_rotvec(np.radians(8.0) * axis / np.linalg.norm(axis)).as_matrix() @ T[:3, :3]
        d = rng.normal(size=2)
        T[:2, 3] += 0.015 * d / np.linalg.norm(d)
        starts.append(T)
    loop = RecoveryConfig.loop()
    settings = {
        "loop preset": loop,
        "loop preset, 512/1024 px, polish 100": replace(loop, max_pixels=512, polish_pixels=1024, polish_steps=100),
        "full protocol (Table III)": RecoveryConfig(),
    }
    out = {"run": str(run), "captures": len(captures),
           "loss_at_truth": float(pose_loss(model, captures, intr, T_true, loop)), "settings": {}}
    print(f"{run.name}: {len(captures)} captures; loss per image at the true pose {out['loss_at_truth']:.4f}")
    for name, c in settings.items():
        t0, rows = time.perf_counter(), []
        for T0 in starts:
            rec = reacquire(model, captures, intr, T0, config=c)
            rows.append((*error(rec.T_world_obj), rec.loss / max(rec.n_images, 1)))
        rows = np.array(rows)
        out["settings"][name] = {"rot_err_deg": rows[:, 0].tolist(), "pos_err_mm": rows[:, 1].tolist(),
                                 "loss_per_image": rows[:, 2].tolist(), "seconds": time.perf_counter() - t0}
        print(f"  {name:40s} rot {np.round(rows[:, 0], 2)} deg, pos {np.round(rows[:, 1], 1)} mm, "
              f"loss/image {np.round(rows[:, 2], 4)} ({time.perf_counter() - t0:.0f} s)")
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
