"""actnerf_lite: active learning of NeRF object models with visual and re-orientation actions, on a CPU.

A stage-by-stage rebuild of ActNeRF (Dasgupta et al.) on MuJoCo. Everything is expressed in the
object's frame; see README.md for the module map.
"""
from actnerf_lite.config import FAST, device, seed_everything

__version__ = "0.1.0"
__all__ = ["FAST", "device", "seed_everything", "__version__"]
