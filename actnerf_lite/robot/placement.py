"""The object on the table: its resting faces and poses on them, and the object's free joint in
the simulation (the true pose, putting it down and letting it settle). Only
:class:`actnerf_lite.robot.truth.Truth` and the workcell read the true pose.
"""
from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.robot.collision import CellParts, CollisionChecker
from actnerf_lite.robot.motion import Servos
from actnerf_lite.robot.scene import DEFAULT_LAYOUT, Layout, free_joint_qpos, object_rest_position

#: The faces an object can rest on, named by the side of its canonical frame that touches the
#: table: (rotation that puts that face down, the object axis that then points down).
RESTING_FACES: dict[str, tuple[tuple[str, float], tuple[float, float, float]]] = {
    "upright": (("z", 0.0), (0.0, 0.0, -1.0)),
    "upside_down": (("x", 180.0), (0.0, 0.0, 1.0)),
    "side_+x": (("y", 90.0), (1.0, 0.0, 0.0)),
    "side_-x": (("y", -90.0), (-1.0, 0.0, 0.0)),
    "side_+y": (("x", -90.0), (0.0, 1.0, 0.0)),
    "side_-y": (("x", 90.0), (0.0, -1.0, 0.0)),
}
SIDE_FACES: tuple[str, ...] = ("side_+x", "side_-x", "side_+y", "side_-y")
#: Objects are put down this far above the table (then dropped onto it by the physics).
PLACE_DROP_M = 0.002
#: At rest: linear (m/s) and angular (rad/s) speed of the object below these.
REST_SPEED = (0.005, 0.05)


def face_rotation(face: str) -> np.ndarray:
    """Rotation (3, 3) of the object frame that puts ``face`` (a key of :data:`RESTING_FACES`)
    on the table, before any yaw."""
    if face not in RESTING_FACES:
        raise ValueError(f"unknown resting face {face!r}: choose from {', '.join(RESTING_FACES)}")
    axis, deg = RESTING_FACES[face][0]
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


def resting_face(T_world_obj: np.ndarray) -> str:
    """The face (key of :data:`RESTING_FACES`) an object at ``T_world_obj`` rests on: the one
    whose down axis is nearest the world's down direction."""
    down_obj = geo.check_finite_pose(T_world_obj, "T_world_obj")[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    return max(RESTING_FACES, key=lambda f: float(np.dot(RESTING_FACES[f][1], down_obj)))


def resting_pose(obj, face: str = "upright", yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0),
                 layout: Layout = DEFAULT_LAYOUT, drop_m: float = PLACE_DROP_M) -> np.ndarray:
    """``T_world_obj`` (4, 4) of the object put down on ``face``, turned by ``yaw_deg`` about the
    vertical and shifted by ``offset_xy`` from the table centre, its lowest mesh point ``drop_m``
    above the table top (pure numpy; :meth:`Workcell.place_object` lets it settle)."""
    R = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix() @ face_rotation(face)
    low = float((np.asarray(obj.mesh.vertices) @ R.T)[:, 2].min())
    return geo.make_pose(R, (offset_xy[0], offset_xy[1], layout.table_top_z + drop_m - low))


class TableObject:
    """The object's free joint in the live simulation: its true pose, its default placement
    (upright at the table centre, turned by ``placement_yaw_deg``), putting it down and waiting
    for it to come to rest (the physics stepped by ``servos``)."""

    def __init__(self, obj, layout: Layout, model: mujoco.MjModel, data: mujoco.MjData, parts: CellParts,
                 checker: CollisionChecker, servos: Servos):
        self.obj, self.layout, self.model, self.data = obj, layout, model, data
        self.parts, self.checker, self.servos = parts, checker, servos
        ext = np.asarray(obj.extents, float)
        #: Yaw of the default placement: the object's narrower horizontal side faces the arms (x).
        self.placement_yaw_deg = 90.0 if ext[1] < ext[0] else 0.0

    def placement_pose(self, yaw_deg: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """``T_world_obj`` of the object standing upright at the table centre (before settling)."""
        R = Rotation.from_euler("z", self.placement_yaw_deg + yaw_deg, degrees=True).as_matrix()
        return geo.make_pose(R, object_rest_position(self.obj, self.layout) + np.array([*offset_xy, 0.0]))

    def true_pose(self) -> np.ndarray:
        """The object's true ``T_world_obj`` in the simulation."""
        q = self.data.qpos[self.parts.obj_slice]
        return geo.make_pose(geo.matrix_from_quat_wxyz(q[3:]), q[:3])

    def set_qpos(self, T_world_obj: np.ndarray) -> None:
        """Put the object's free joint at ``T_world_obj`` (no forward pass, velocities untouched)."""
        self.data.qpos[self.parts.obj_slice] = free_joint_qpos(T_world_obj)

    def at_rest(self) -> bool:
        """Whether the object moves slower than :data:`REST_SPEED`."""
        d = self.parts.obj_dof
        v = self.data.qvel[d:d + 6]
        return bool(np.linalg.norm(v[:3]) < REST_SPEED[0] and np.linalg.norm(v[3:]) < REST_SPEED[1])

    def settle(self, max_settle_s: float, waited: float = 0.0) -> None:
        """Step the physics in quarter seconds while the object moves, up to ``max_settle_s`` in
        all (``waited`` of them already spent)."""
        while waited < max_settle_s - 1e-9 and not self.at_rest():
            self.servos.step(min(0.25, max_settle_s - waited))
            waited += 0.25

    def place(self, T_world_obj: np.ndarray, settle_s: float = 1.0, max_settle_s: float = 4.0) -> np.ndarray:
        """Put the object at ``T_world_obj`` (at rest), let it settle for ``settle_s`` simulated
        seconds (longer, up to ``max_settle_s``, while it still moves) and return its true resting
        pose. Raises ``ValueError`` for a pose inside the table, off the table or overlapping an arm."""
        T = geo.check_finite_pose(T_world_obj, "T_world_obj")
        R = T[:3, :3] if T.shape == (4, 4) else None
        if R is None or not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise ValueError("T_world_obj must be one rigid 4x4 pose; build it with robot.placement.resting_pose")
        if not (settle_s >= 0 and max_settle_s >= settle_s):
            raise ValueError(f"need 0 <= settle_s <= max_settle_s, got {settle_s} and {max_settle_s}")
        pts = np.asarray(self.obj.mesh.vertices) @ R.T + T[:3, 3]
        low = float(pts[:, 2].min()) - self.layout.table_top_z
        if low < -0.002:
            raise ValueError(f"that pose puts the object {-low * 1000:.0f} mm into the table: raise it so that its "
                             "lowest point is on the table top (robot.placement.resting_pose does)")
        hx, hy = self.layout.table_half_size
        if np.any(np.abs(pts[:, 0]) > hx) or np.any(np.abs(pts[:, 1]) > hy):
            raise ValueError(f"that pose puts the object over the table's edge (table +-{hx} x +-{hy} m)")
        qpos = self.data.qpos.copy()
        qpos[self.parts.obj_slice] = free_joint_qpos(T)
        dist, pair = self.checker.nearest(qpos, self.parts.is_arm_geom, self.parts.is_object_geom)
        if dist < 0.002:
            raise ValueError(f"that pose puts the object into an arm ({pair}): park the arms first (reset()) "
                             "or place it elsewhere")
        self.data.qpos[:] = qpos
        d = self.parts.obj_dof
        self.data.qvel[d:d + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.servos.step(settle_s)
        self.settle(max_settle_s, waited=settle_s)
        mujoco.mj_forward(self.model, self.data)
        return self.true_pose()
