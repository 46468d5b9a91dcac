"""Many active-learning runs: every (object, policy, flip, measure, budget, seed) is one run folder.

:func:`run_many` runs the runs that are not finished yet: interrupted ones resume from their
checkpoint, finished ones are read back, so a sweep can be stopped and started again at any time
and a partial sweep gives partial tables. By default the runs go one after another in this
process; ``use_ray=True`` sends them to Ray (an existing distributed engine): ``ray.init(address)``
joins a running cluster, or starts a local one with one worker per core when no address is
given. A user with a cluster spreads a table over it without changing code.

Every run of a sweep uses one torch thread (``LoopConfig.threads = 1``): floating-point sums
depend on how many threads share them, so that is what makes a run give the same numbers in
this process and on a Ray worker.
"""
from __future__ import annotations

import os
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import Callable, Sequence

from actnerf_lite.active.loop import default_run_dir, describe, ensure_run
from actnerf_lite.configs import LoopConfig
from actnerf_lite.runfolder import RunFolder

#: Environment the Ray workers need (the package sets these defaults, but a worker may import
#: torch or MuJoCo before it).
_WORKER_ENV = ("OMP_WAIT_POLICY", "MUJOCO_GL", "ACTNERF_FAST", "ACTNERF_DEVICE", "TQDM_DISABLE")


def sweep_config(cfg: LoopConfig) -> LoopConfig:
    """The configuration a sweep runs: one torch thread per run (see the module docstring)."""
    return replace(cfg, threads=1)


def run_dirs(configs: Sequence[LoopConfig], root: str | Path) -> list[Path]:
    """The run folder of each configuration under ``root``."""
    return [default_run_dir(cfg, root) for cfg in configs]


def _run_one(config: dict, out: str) -> dict:
    """Run (or finish, or read) one run: what a Ray worker executes."""
    return ensure_run(LoopConfig.from_dict(config), out)


def run_many(configs: Sequence[LoopConfig], root: str | Path, use_ray: bool = False, address: str | None = None,
             progress: bool = True, log: Callable[[str], None] | None = None) -> list[dict | None]:
    """Run every configuration into ``root`` (skipping finished runs, resuming interrupted ones)
    and return their final metrics, in order. Serial in this process by default; on Ray with
    ``use_ray`` (``address``: a running cluster, None: a local one).

    A run that raises does not stop the sweep: its error goes to ``error.txt`` in its folder (the
    folder keeps its checkpoint, so the next sweep retries it from there), the log names it, and
    its entry in the returned list is None."""
    configs = [sweep_config(c) for c in configs]
    dirs = run_dirs(configs, root)
    if len(set(dirs)) != len(dirs):
        raise ValueError("two configurations of the sweep map to the same run folder")
    say = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    todo = [i for i, d in enumerate(dirs) if not RunFolder(d).finished]
    say(f"sweep: {len(configs)} runs under {root}, {len(configs) - len(todo)} finished, {len(todo)} to run"
        + (" on Ray" if use_ray and todo else ""))
    failed: dict[int, str] = {}
    if todo and use_ray:
        failed = _run_on_ray([configs[i] for i in todo], [dirs[i] for i in todo], address, say)
        failed = {todo[k]: msg for k, msg in failed.items()}
    else:
        for n, i in enumerate(todo, 1):
            say(f"[{n}/{len(todo)}] {dirs[i].name}")
            total = configs[i].iterations
            report = (lambda rec, total=total: say("  " + describe(rec, total))) if progress else None
            try:
                ensure_run(configs[i], dirs[i], on_iteration=report)
                (dirs[i] / ERROR_FILE).unlink(missing_ok=True)  # an earlier attempt's error
            except Exception as exc:  # noqa: BLE001  (one run's failure is recorded, the sweep goes on)
                failed[i] = _record_failure(dirs[i], exc)
    for i, msg in failed.items():
        say(f"FAILED {dirs[i].name}: {msg} (traceback in {dirs[i] / ERROR_FILE})")
    return [None if i in failed else ensure_run(c, d) for i, (c, d) in enumerate(zip(configs, dirs))]


#: A failed run's error, in its folder.
ERROR_FILE = "error.txt"


def _record_failure(folder: Path, exc: BaseException) -> str:
    """Write the traceback of a failed run into its folder; return its one-line message."""
    import traceback

    folder.mkdir(parents=True, exist_ok=True)
    (folder / ERROR_FILE).write_text("".join(traceback.format_exception(exc)))
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def _run_on_ray(configs: list[LoopConfig], dirs: list[Path], address: str | None, say) -> dict[int, str]:
    """Run on Ray; returns {index: error message} of the runs that failed."""
    failed: dict[int, str] = {}

    def on_end(k: int, exc: BaseException | None) -> None:  # as each run ends, not after the sweep
        if exc is None:
            (dirs[k] / ERROR_FILE).unlink(missing_ok=True)  # an earlier attempt's error
        else:
            failed[k] = _record_failure(dirs[k], exc)

    tasks = [(asdict(c), str(d.resolve())) for c, d in zip(configs, dirs)]
    ray_map(_run_one, tasks, [d.name for d in dirs], address, say, on_end)
    return failed


def ray_map(fn: Callable, tasks: Sequence[tuple], names: Sequence[str], address: str | None,
            say: Callable[[str], None],
            on_end: Callable[[int, BaseException | None], None] | None = None) -> dict[int, BaseException]:
    """Call ``fn(*task)`` for every task on Ray, one CPU each, and say each one that ends.

    ``address``: a running cluster's (``ray.init(address=...)``), or None for a local Ray with one
    worker per core; a Ray this process already runs is used as it is. ``on_end(index, exception
    or None)`` runs as each task ends, e.g. to record a failure at once. Returns {index: the
    exception} of the tasks that raised; the others' results stay where ``fn`` wrote them."""
    try:
        import ray
    except ImportError as exc:
        raise ValueError("--ray needs Ray: pip install -r environment.txt (it pins ray)") from exc
    env = {k: os.environ[k] for k in _WORKER_ENV if k in os.environ}
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    env.setdefault("MUJOCO_GL", "egl")
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=False)
        else:
            ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
                     object_store_memory=200 * 1024**2, runtime_env={"env_vars": env})
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = {remote.remote(*task): k for k, task in enumerate(tasks)}
        done, failed = 0, {}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                k = pending.pop(ref)
                done += 1
                try:
                    ray.get(ref)
                    say(f"[{done}/{len(tasks)}] {names[k]} finished")
                except Exception as exc:  # noqa: BLE001  (a task's error, raised on its worker)
                    failed[k] = getattr(exc, "cause", None) or exc
                    first = (str(failed[k]).splitlines() or [""])[0]
                    say(f"[{done}/{len(tasks)}] {names[k]} failed: {type(failed[k]).__name__}: {first}")
                if on_end is not None:
                    on_end(k, failed.get(k))
        return failed
    finally:
        if started:
            ray.shutdown()
