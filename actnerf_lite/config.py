"""Global switches: the fast mode, the torch device, seeding.

``ACTNERF_FAST=1`` shrinks every default size (images, views, steps, candidates) so that the tests
and the notebooks under nbmake run in seconds. Real mode stays the default for people.
``ACTNERF_DEVICE`` (``cpu`` / ``cuda``) overrides the automatic choice.
"""
from __future__ import annotations

import os
import random

import numpy as np
import torch


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in {"1", "true", "yes", "on"}


#: True when ``ACTNERF_FAST`` is set: every default shrinks for tests and nbmake.
FAST: bool = _flag("ACTNERF_FAST")


def fast_or(real, fast):
    """Return ``fast`` in fast mode, ``real`` otherwise (read at call time, so tests can flip it)."""
    return fast if _flag("ACTNERF_FAST") else real


def device() -> torch.device:
    """The torch device: ``ACTNERF_DEVICE`` if set, else CUDA when present, else CPU."""
    name = os.environ.get("ACTNERF_DEVICE")
    if name:
        return torch.device(name)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def seed_everything(seed: int) -> np.random.Generator:
    """Seed python, numpy and torch; return a numpy Generator for explicit use."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


#: The values of MUJOCO_GL that MuJoCo accepts.
MUJOCO_GL_BACKENDS = ("egl", "osmesa", "glfw", "cgl", "wgl", "disable", "disabled", "off", "false", "0")


def ensure_mujoco_gl() -> None:
    """Default ``MUJOCO_GL`` to ``egl`` (headless) unless the user chose a backend; reject a value
    MuJoCo would fail on at import with a message that says what to set."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    value = os.environ["MUJOCO_GL"].strip().lower()
    if value not in MUJOCO_GL_BACKENDS:
        raise ValueError(f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not a MuJoCo rendering backend; "
                         "set MUJOCO_GL=egl for headless rendering (the kit's default)")
