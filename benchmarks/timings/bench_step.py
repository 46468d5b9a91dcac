"""Time the ensemble's training step with the compiled loops (actnerf_lite.nerf.kernels) on and off.

Fits the Cheez-It box on 20 hemisphere views (64 px, 5 members) for 300 steps, then, from that same
saved state, times ``--steps`` further steps with ``ACTNERF_KERNELS=0`` (tensor operations) and
``=1`` (the compiled loops), alternating ``--repeats`` times on the same machine, and prints the
median milliseconds per step of each, their ratio, the load, and the final losses of both (equal
to float32 rounding). Writes the table as JSON.

    python benchmarks/timings/bench_step.py [--steps 40] [--repeats 3] [--threads 1]
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import time
from pathlib import Path

import torch

from actnerf_lite.nerf import kernels
from actnerf_lite.nerf.training import fit_object


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40, help="steps timed per try")
    p.add_argument("--repeats", type=int, default=3, help="tries of each path, alternating")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    p.add_argument("--out", default="runs/bench_step", help="folder for bench_step.json")
    args = p.parse_args()
    if kernels.numba is None:
        raise SystemExit("numba is not installed, so there is only one path to time: pip install numba")
    if args.threads:
        torch.set_num_threads(args.threads)
    run = fit_object("cheezit", view_set="hemisphere", n_views=20, image_size=64, steps=300, progress=False)
    ens = run.ensemble
    state = copy.deepcopy(ens.state_dict())
    times: dict[str, list[float]] = {"tensors": [], "compiled": []}
    losses: dict[str, float] = {}
    load_before = os.getloadavg()[0]
    for _ in range(args.repeats):
        for name, flag in (("tensors", "0"), ("compiled", "1")):
            os.environ["ACTNERF_KERNELS"] = flag
            ens.load_state_dict(copy.deepcopy(state))  # load_state_dict keeps the optimiser's tensors
            t0 = time.perf_counter()
            report = ens.fit(run.dataset, steps=args.steps, progress=False)
            times[name].append((time.perf_counter() - t0) / args.steps * 1e3)
            losses[name] = report.final_loss
    os.environ.pop("ACTNERF_KERNELS", None)
    med = {k: statistics.median(v) for k, v in times.items()}
    result = {"ms_per_step": med, "tries": times, "ratio": med["tensors"] / med["compiled"],
              "final_loss": losses, "threads": torch.get_num_threads(),
              "load_before": load_before, "load_after": os.getloadavg()[0]}
    print(f"tensor operations {med['tensors']:.1f} ms/step, compiled loops {med['compiled']:.1f} ms/step: "
          f"{result['ratio']:.2f}x (median of {args.repeats}, {result['threads']} torch threads, load "
          f"{load_before:.1f} -> {result['load_after']:.1f}); final loss {losses['tensors']:.6f} vs "
          f"{losses['compiled']:.6f}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_step.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
