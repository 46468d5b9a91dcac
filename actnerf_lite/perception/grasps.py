"""The grasp the robot executes: a lateral grasp in the object frame (the flip and the lift take
it; :mod:`actnerf_lite.perception.grasping` proposes and scores them on the model)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Grasp:
    """A lateral grasp in the object frame: the point between the finger pads, the horizontal
    direction the fingers close along, and the object's width there (must be < 8 cm).

    "Horizontal" is with respect to ``up_obj``, the world's up direction in the object frame at
    the pose the grasp is meant for: +z (the default) for an object standing upright or upside
    down, another axis for one lying on its side (the closing axis must then be perpendicular to
    it). The planner checks it against the believed object pose."""

    center_obj: np.ndarray
    closing_axis_obj: np.ndarray
    width_m: float
    score: float = 0.0
    up_obj: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        self.center_obj = np.asarray(self.center_obj, float).reshape(3)
        axis = np.asarray(self.closing_axis_obj, float).reshape(3)
        up = np.asarray(self.up_obj, float).reshape(3)
        if not (np.all(np.isfinite(self.center_obj)) and np.all(np.isfinite(axis)) and np.isfinite(self.width_m)
                and np.all(np.isfinite(up))):
            raise ValueError("grasp contains NaN or inf")
        if np.linalg.norm(up) < 1e-9:
            raise ValueError("up_obj must be a direction (the world's up in the object frame), got zeros")
        up = up / np.linalg.norm(up)
        n = np.linalg.norm(axis)
        if n < 1e-6 or abs(axis @ up) > np.sin(np.radians(20)) * n:
            raise ValueError("closing_axis_obj must be (nearly) horizontal: perpendicular to up_obj "
                             f"{np.round(up, 3).tolist()} (default +z, the object upright), got {axis.tolist()}; "
                             "lateral grasps close along the table's plane")
        self.closing_axis_obj = axis / n
        self.up_obj = up
