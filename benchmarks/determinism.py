"""Is the main job deterministic? The default run (or any `run` flags) three times, and a diff.

1. alone;
2. beside a CPU burner (one process per core spinning, so the run's threads are preempted at
   random moments);
3. killed with SIGKILL once its records reach ``--kill-after`` iterations (after the flip, by
   default), then resumed with ``--resume`` to the end.

The three folders' ``iterations.jsonl`` and ``metrics.json`` are compared exactly, leaving out
only the timings and the load (every key naming ``seconds``, and ``load_average``). Prints each run's
PSNR and a verdict; exits 1 when any record differs.

    python benchmarks/determinism.py                      # the default run, full size
    python benchmarks/determinism.py --kill-after 8 -- --object mug --iterations 10
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def strip_timings(value):
    """A record without its timing and load fields (every key naming seconds, the load, the folder)."""
    if isinstance(value, dict):
        return {k: strip_timings(v) for k, v in value.items()
                if "seconds" not in k and k not in ("load_average", "out")}
    if isinstance(value, list):
        return [strip_timings(v) for v in value]
    return value


def read_records(folder: Path) -> tuple[list[dict], dict]:
    """The folder's iteration records and final metrics, timings left out."""
    lines = (folder / "iterations.jsonl").read_text().splitlines()
    records = [strip_timings(json.loads(line)) for line in lines if line.strip()]
    metrics = strip_timings(json.loads((folder / "metrics.json").read_text()))
    return records, metrics


def first_difference(a, b, path: str = "") -> str | None:
    """Where two JSON values first differ (a path and both values), or None when equal."""
    if type(a) is not type(b):
        return f"{path}: {a!r} vs {b!r}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: present in one only"
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            return f"{path}: {len(a)} vs {len(b)} entries"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    same = a == b or (isinstance(a, float) and a != a and b != b)  # NaN is NaN, as in the file's bytes
    return None if same else f"{path}: {a!r} vs {b!r}"


def _spin() -> None:
    while True:
        pass


def run_cli(args: list[str], out: Path, env: dict, resume: bool = False) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "actnerf_lite", "run", *args, "--out", str(out), "--json"]
    if resume:
        cmd.append("--resume")
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kill-after", type=int, default=6, help="SIGKILL the third run once it has this many records")
    ap.add_argument("--out", default=None, help="keep the three run folders here (default: a temporary folder)")
    ap.add_argument("run_args", nargs="*", help="flags for `python -m actnerf_lite run` (after --)")
    a = ap.parse_args()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="determinism_"))
    root.mkdir(parents=True, exist_ok=True)
    folders = {name: root / name for name in ("quiet", "burner", "resumed")}
    t0 = time.perf_counter()
    run_cli(a.run_args, folders["quiet"], env).wait()
    t_quiet = time.perf_counter() - t0
    burners = [mp.Process(target=_spin, daemon=True) for _ in range(os.cpu_count() or 2)]
    for p in burners:
        p.start()
    try:
        t0 = time.perf_counter()
        run_cli(a.run_args, folders["burner"], env).wait()
        t_burner = time.perf_counter() - t0
    finally:
        for p in burners:
            p.kill()
    proc = run_cli(a.run_args, folders["resumed"], env)
    records = folders["resumed"] / "iterations.jsonl"
    while proc.poll() is None:
        if records.exists() and len(records.read_text().splitlines()) >= a.kill_after:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.05)
    proc.wait()
    killed_at = len(records.read_text().splitlines()) if records.exists() else 0
    run_cli(a.run_args, folders["resumed"], env, resume=True).wait()
    ref = read_records(folders["quiet"])
    ok = True
    print(f"runs in {root}: quiet {t_quiet:.0f} s, beside {len(burners)} burners {t_burner:.0f} s, "
          f"the third killed after {killed_at} records and resumed")
    for name, folder in folders.items():
        recs, metrics = read_records(folder)
        diff = first_difference(ref, (recs, metrics))
        ok &= diff is None
        print(f"{name:8s} PSNR {metrics['psnr']:.6f} dB (exposed {metrics['psnr_exposed']:.4f}, unexposed "
              f"{metrics['psnr_unexposed']:.4f}), {len(recs)} records: "
              f"{'identical to quiet' if diff is None else 'DIFFERS at ' + diff}")
    print("deterministic: the three runs' records are identical" if ok else "NOT deterministic")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
