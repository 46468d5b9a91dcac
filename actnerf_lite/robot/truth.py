"""Ground truth of the simulation, for evaluation and tests only.

The learner must never use this module: it sees only what a real robot would know (camera poses
from its joints, :attr:`Workcell.believed_object_pose`, images). Keeping every true quantity behind
:class:`Truth` makes that rule easy to check: ``grep -r "robot.truth"`` lists every reader.
"""
from __future__ import annotations

import numpy as np

from actnerf_lite import geometry as geo


class Truth:
    """Read-only access to the true state of a :class:`~actnerf_lite.robot.workcell.Workcell`."""

    def __init__(self, workcell) -> None:
        self._wc = workcell

    def object_pose(self) -> np.ndarray:
        """True ``T_world_obj`` of the object body (origin at its bounding-box centre)."""
        return self._wc.object.true_pose()

    def object_velocity(self) -> np.ndarray:
        """True linear and angular velocity of the object's free joint, (6,)."""
        d = self._wc.parts.obj_dof
        return self._wc.data.qvel[d:d + 6].copy()

    def object_up_axis(self) -> np.ndarray:
        """The object's +z axis in the world (its canonical 'up')."""
        return self.object_pose()[:3, 2].copy()

    def object_pose_error(self, T_world_obj: np.ndarray) -> tuple[float, float]:
        """(rotation error deg, translation error m) of an estimate against the true pose."""
        return geo.pose_error(T_world_obj, self.object_pose())

    def last_camera_pose(self, arm: str) -> np.ndarray | None:
        """The camera pose the last capture of ``arm`` was rendered from (the reached pose, or
        with ``pose_noise=True`` its perturbation), or None."""
        T = self._wc.cameras.last_true_cam.get(arm)
        return None if T is None else T.copy()

    def object_geom_ids(self) -> np.ndarray:
        """Geom ids of the object (for checking segmentation)."""
        return self._wc.object_geoms.copy()
