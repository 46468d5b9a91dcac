"""actnerf_lite: active learning of NeRF object models with visual and re-orientation actions, on a CPU.

A stage-by-stage rebuild of ActNeRF (Dasgupta et al.) on MuJoCo. Everything is expressed in the
object's frame; see README.md for the module map.

Importing the package sets two process-wide defaults, once, before torch or MuJoCo load (so
import ``actnerf_lite`` before them); both respect a value the user already set:

* ``OMP_WAIT_POLICY=PASSIVE``: OpenMP threads that spin while waiting made torch's small CPU
  kernels several times slower when the cores are shared with other processes (``python -m
  actnerf_lite bench`` measures the training step; ``benchmarks/timings/results/README.md`` has the
  figure); passive waiting costs nothing on an idle machine.
* ``MUJOCO_GL=egl``: headless offscreen rendering (the command line checks the value).
"""
import os as _os

_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_os.environ.setdefault("MUJOCO_GL", "egl")

from actnerf_lite.config import FAST, device, seed_everything  # noqa: E402  (after the defaults)

__version__ = "0.1.0"

#: The public API a script needs, by stage: ``from actnerf_lite import ActiveLearningLoop, LoopConfig``.
#: Each name is imported when first used, so ``import actnerf_lite`` stays light (no torch, no MuJoCo).
PUBLIC_API: dict[str, str] = {
    # core
    "LoopConfig": "actnerf_lite.configs", "FitConfig": "actnerf_lite.configs",
    "PlannerConfig": "actnerf_lite.configs", "GraspConfig": "actnerf_lite.configs",
    "RecoveryConfig": "actnerf_lite.configs", "SweepConfig": "actnerf_lite.configs",
    "Intrinsics": "actnerf_lite.cameras", "run_streams": "actnerf_lite.seeding",
    # objects
    "load_object": "actnerf_lite.objects", "ObjectModel": "actnerf_lite.objects",
    "OBJECT_NAMES": "actnerf_lite.objects",
    "GroundTruthRenderer": "actnerf_lite.objects.views", "validation_poses": "actnerf_lite.objects.views",
    # nerf
    "NerfEnsemble": "actnerf_lite.nerf.ensemble", "ViewDataset": "actnerf_lite.nerf.dataset",
    "fit_object": "actnerf_lite.nerf.training", "evaluate_psnr": "actnerf_lite.nerf.metrics",
    "fscore": "actnerf_lite.nerf.metrics",
    # perception
    "segment": "actnerf_lite.perception.segmentation", "best_grasp": "actnerf_lite.perception.grasping",
    "Grasp": "actnerf_lite.perception.grasps", "reacquire": "actnerf_lite.perception.pose_recovery",
    # robot
    "Workcell": "actnerf_lite.robot.workcell",
    # active
    "ActiveLearningLoop": "actnerf_lite.active.loop", "make_policy": "actnerf_lite.active.policies",
    # experiments
    "run_many": "actnerf_lite.experiments.sweeps",
}


def __getattr__(name: str):
    """Import a public name on first use (see :data:`PUBLIC_API`)."""
    module = PUBLIC_API.get(name)
    if module is None:
        raise AttributeError(f"module 'actnerf_lite' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(PUBLIC_API))


__all__ = ["FAST", "device", "seed_everything", "__version__", *PUBLIC_API]
