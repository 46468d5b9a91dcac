"""Shared test set-up: passive OpenMP waiting (see actnerf_lite/__init__.py) before torch loads."""
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MUJOCO_GL", "egl")
