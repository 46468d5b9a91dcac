"""actnerf_lite: active learning of NeRF object models with visual and re-orientation actions, on a CPU.

A stage-by-stage rebuild of ActNeRF (Dasgupta et al.) on MuJoCo. Everything is expressed in the
object's frame; see README.md for the module map.

Importing the package sets two process-wide defaults, once, before torch or MuJoCo load (so
import ``actnerf_lite`` before them); both respect a value the user already set:

* ``OMP_WAIT_POLICY=PASSIVE``: OpenMP threads that spin while waiting made torch's small CPU
  kernels up to ~7x slower when the two cores are shared with other processes (1.29 s vs 0.20 s
  per training step at load 5); passive waiting costs nothing on an idle machine.
* ``MUJOCO_GL=egl``: headless offscreen rendering (the command line checks the value).
"""
import os as _os

_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_os.environ.setdefault("MUJOCO_GL", "egl")

from actnerf_lite.config import FAST, device, seed_everything  # noqa: E402  (after the defaults)

__version__ = "0.1.0"
__all__ = ["FAST", "device", "seed_everything", "__version__"]
