"""Which learner makes the tighter surface on the same views: the ensemble (ours, random, furthest,
FisherRF) or ActiveNeRF's field with and without its mean-density term.

    python benchmarks/ablations/bench_learner_fscore.py cheezit mug

Table I's F-score separates the learners more than the policies: ActiveNeRF's surfaces are more
precise and less complete than the ensemble's. This takes the views away as a cause: for each
object, the same ``--views`` ground-truth views from the whole sphere (the loop's 64 px, true
masks), the loop's learners at their defaults and the loop's number of training steps
(``initial_steps + iterations x steps_per_iteration`` of :class:`~actnerf_lite.configs.LoopConfig`,
in one fit), one thread. Prints, per learner, F-score x10, precision and recall of the
marching-cubes surface that Table I scores (member 0 for the ensemble) and the total PSNR on 64
validation views.
"""
from __future__ import annotations

import argparse
import os
from dataclasses import replace

import torch

import actnerf_lite  # noqa: F401  (before torch: passive OpenMP waiting)
from actnerf_lite.active.activenerf import ActiveNeRF
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import ActiveNeRFConfig, LoopConfig
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.nerf.ensemble import NerfEnsemble
from actnerf_lite.nerf.metrics import density_mesh, evaluate_psnr, fscore
from actnerf_lite.objects import load_object
from actnerf_lite.objects.views import GroundTruthRenderer, training_poses, validation_poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("objects", nargs="*", default=["cheezit", "mug"])
    ap.add_argument("--views", type=int, default=45, help="training views (a 20-iteration run holds 45)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    loop = LoopConfig()
    steps = loop.initial_steps + loop.iterations * loop.steps_per_iteration
    print(f"load before {os.getloadavg()[0]:.1f}; {args.views} views, {steps} steps", flush=True)
    for name in args.objects:
        obj = load_object(name)
        intr = Intrinsics(loop.image_size, loop.image_size, CAMERA_FOVY_DEG)
        renderer = GroundTruthRenderer(obj, intr)
        train = renderer.render(training_poses(obj, "sphere", args.views, args.seed))
        validation = renderer.render(validation_poses(obj, loop.n_validation))
        renderer.close()
        ds = ViewDataset()
        ds.extend(train.rgb, train.mask, train.poses, intr)
        learners = {
            "ensemble (member 0)": NerfEnsemble(obj.box_half_size, loop.members, seed=args.seed),
            "ActiveNeRF, density term 0.01": ActiveNeRF(obj.box_half_size, seed=args.seed),
            "ActiveNeRF, density term 0": ActiveNeRF(obj.box_half_size, replace(ActiveNeRFConfig(), density_weight=0.0),
                                                     seed=args.seed),
        }
        for label, learner in learners.items():
            learner.fit(ds, steps=steps, progress=False)
            f = fscore(density_mesh(learner), obj.mesh)
            psnr = evaluate_psnr(learner, validation)["psnr"]
            print(f"{name:8s} {label:30s} F*x10 {10 * f['fscore']:.2f}  precision {f['precision']:.3f}  "
                  f"recall {f['recall']:.3f}  PSNR {psnr:.1f} dB", flush=True)
    print(f"load after {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
