"""Global switches: the fast mode, the torch device, seeding, the MuJoCo rendering backend.

``ACTNERF_FAST=1`` shrinks every default size (images, views, steps, candidates) so that the tests
and the notebooks under nbmake run in seconds. Real mode stays the default for people.
``ACTNERF_DEVICE`` (``cpu`` / ``cuda``) overrides the automatic choice of torch device.

This module imports neither torch nor MuJoCo at import time (the command line's ``--help`` reads
it), only inside the functions that need them.
"""
from __future__ import annotations

import os
import random
from contextlib import contextmanager


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in {"1", "true", "yes", "on"}


#: True when ``ACTNERF_FAST`` was set at import: every default shrinks for tests and nbmake.
FAST: bool = _flag("ACTNERF_FAST")


def is_fast() -> bool:
    """Whether the fast mode is on now (``ACTNERF_FAST``, read at call time so tests can flip it)."""
    return _flag("ACTNERF_FAST")


def fast_or(real, fast):
    """Return ``fast`` in fast mode, ``real`` otherwise (read at call time, so tests can flip it)."""
    return fast if is_fast() else real


def device():
    """The torch device: ``ACTNERF_DEVICE`` if set, else CUDA when present, else CPU."""
    import torch

    name = os.environ.get("ACTNERF_DEVICE")
    if name:
        return torch.device(name)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def seed_everything(seed: int):
    """Seed python, numpy and torch; return a numpy Generator for explicit use."""
    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


@contextmanager
def torch_threads(n: int | None):
    """Temporarily set torch's intra-op thread count (None: leave it as it is)."""
    import torch

    old = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


#: The values of MUJOCO_GL that MuJoCo accepts.
MUJOCO_GL_BACKENDS = ("egl", "osmesa", "glfw", "cgl", "wgl", "disable", "disabled", "off", "false", "0")


class GLBackendError(RuntimeError):
    """No OpenGL backend can render offscreen; the message says what to install or set."""


def check_mujoco_gl() -> str:
    """The ``MUJOCO_GL`` backend in use (the package defaults it to ``egl``); raise
    :class:`GLBackendError` with what to set when MuJoCo would fail on the value."""
    value = os.environ.get("MUJOCO_GL", "egl").strip().lower()
    if value not in MUJOCO_GL_BACKENDS:
        raise GLBackendError(f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not a MuJoCo rendering backend; "
                             "set MUJOCO_GL=egl for headless rendering (the kit's default)")
    return value
