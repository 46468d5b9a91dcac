"""actnerf_lite: active learning of NeRF object models with visual and re-orientation actions, on a CPU.

A stage-by-stage rebuild of ActNeRF (Dasgupta et al.) on MuJoCo. Everything is expressed in the
object's frame; see README.md for the module map.
"""
import os as _os

# OpenMP threads that spin while waiting make torch's small CPU kernels up to ~7x slower when the
# two cores are shared with other processes (measured: 1.29 s vs 0.20 s per training step at load
# 5). Passive waiting removes that penalty and costs nothing on an idle machine. It must be set
# before torch is first imported, so import actnerf_lite before torch.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from actnerf_lite.config import FAST, device, seed_everything  # noqa: E402

__version__ = "0.1.0"
__all__ = ["FAST", "device", "seed_everything", "__version__"]
