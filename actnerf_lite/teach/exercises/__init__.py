"""Checks for the notebooks' exercises: a student's function against the kit's own, on seeded inputs.

Every notebook ends with ``## Exercises``. Each exercise asks for one function (a stage's key idea
rebuilt from scratch); its check cell calls ``check_<name>(my_function)``, which

* runs the function on a few seeded inputs and compares it with the kit's implementation;
* prints one line starting with a tick when it agrees;
* raises :class:`CheckFailed` saying *what* is wrong otherwise: a shape, a sign, a missing
  transmittance term, a factor of M, the first pruning rule that should have fired, ...;
* lets ``NotImplementedError`` through unchanged (the student has not written it yet: the
  generated student notebooks' stubs raise it, see :mod:`actnerf_lite.teach`).

Each notebook's checks live in the module named for its stage (:data:`NOTEBOOK_MODULES`), and its
check cells import from there, e.g. ``from actnerf_lite.teach.exercises.rendering import
check_compositing_weights``; :mod:`~actnerf_lite.teach.exercises._common` holds what they share.
Every check runs in well under a second once the kit's modules are imported. :data:`EXERCISES`
indexes them all (notebook, title, the hint the student stub shows, the check and the kit's
reference answer, which every check accepts: ``tests/test_exercises.py``); each module lists its
own in its ``EXERCISES`` tuple.

Importing this package imports only numpy; each check imports the kit module it compares with.
"""
from __future__ import annotations

from types import ModuleType

from actnerf_lite.teach.exercises import (
    grasping,
    loop,
    planning,
    pose_recovery,
    rendering,
    segmentation,
    tables,
    uncertainty,
    workcell,
)
from actnerf_lite.teach.exercises._common import CheckFailed, Exercise

#: The module of each notebook's checks, by the notebook's number.
NOTEBOOK_MODULES: dict[str, ModuleType] = {
    "01": rendering, "02": uncertainty, "03": segmentation, "04": planning, "05": grasping,
    "06": pose_recovery, "07": workcell, "08": loop, "09": tables,
}

#: Every exercise by name, in notebook order.
EXERCISES: dict[str, Exercise] = {e.name: e for module in NOTEBOOK_MODULES.values() for e in module.EXERCISES}

__all__ = ["EXERCISES", "NOTEBOOK_MODULES", "CheckFailed", "Exercise"]
