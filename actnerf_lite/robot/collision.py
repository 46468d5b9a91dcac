"""Clearance of arm configurations (MuJoCo's collision detection with a detection margin) and where
the arms and the object sit in the compiled workcell model.

Every planned move keeps clear of the object at its believed pose and of the table, the floor and
the other arm (:mod:`actnerf_lite.robot.paths`); the touch guard of an execution watches the
distance to the true object (:mod:`actnerf_lite.robot.motion`).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from actnerf_lite.robot.arms import ArmHandles, sweep_radii
from actnerf_lite.robot.scene import ARM_NAMES, OBJECT_BODY, in_subtree


@dataclass
class Clearance:
    """Outcome of a clearance check of a configuration or a joint path: ``slack_m`` is the
    smallest distance beyond the required margins (negative: too close)."""

    ok: bool
    reason: str
    slack_m: float = float("inf")


class CollisionChecker:
    """Clearance of arm configurations, on a copy of the full model in which every geom carries
    the detection margin ``detect_m``: MuJoCo then reports each pair of geoms closer than that,
    with its signed distance (negative: penetration). The live model is left untouched.

    ``arm_of_geom`` (ngeom,) holds each geom's arm index (-1: not an arm's), ``object_geoms`` the
    object's geoms.
    """

    def __init__(self, model: mujoco.MjModel, arm_of_geom: np.ndarray, object_geoms: np.ndarray,
                 detect_m: float, tol: float = 1e-3):
        self.model = copy.deepcopy(model)
        self.model.geom_margin[:] = detect_m
        self.model.geom_gap[:] = 0.0
        self.data = mujoco.MjData(self.model)
        self.arm_of_geom = np.asarray(arm_of_geom, int)
        self.is_object = np.zeros(model.ngeom, bool)
        self.is_object[object_geoms] = True
        self.detect_m = detect_m
        self.tol = tol

    def slack(self, qpos: np.ndarray, arm: int, allow: np.ndarray | None = None, object_margin: float = 0.0,
              env_margin: float = 0.0) -> tuple[float, str]:
        """(smallest slack m, the pair it belongs to) of arm index ``arm`` at ``qpos``.

        A pair's slack is its distance minus the clearance it needs: ``object_margin`` from the
        object, ``env_margin`` from everything else (table, floor, the other arm), and no
        penetration deeper than ``tol`` between two parts of the arm itself. Negative slack is a
        violation; pairs with both geoms in ``allow`` are ignored; (inf, "") when nothing is near.
        """
        if max(object_margin, env_margin) > self.detect_m + 1e-12:
            raise ValueError(f"margins above the detection margin {self.detect_m} m cannot be checked")
        g, dist = self._contacts(qpos)
        if len(g) == 0:
            return np.inf, ""
        owner = self.arm_of_geom[g]
        mine = owner == arm
        other = np.where(mine[:, 0], g[:, 1], g[:, 0])
        need = np.where(self.is_object[other], object_margin, env_margin)
        need = np.where(mine.all(axis=1), -self.tol, need)
        ignore = ~mine.any(axis=1)
        if allow is not None:
            ignore |= np.isin(g, allow).all(axis=1)
        return self._smallest(g, np.where(ignore, np.inf, dist - need))

    def nearest(self, qpos: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, str]:
        """(distance, pair) of the closest pair between geom masks ``a`` and ``b`` (ngeom,) at
        ``qpos``, among pairs within the detection margin; (inf, "") when none is."""
        g, dist = self._contacts(qpos)
        hit = (a[g[:, 0]] & b[g[:, 1]]) | (a[g[:, 1]] & b[g[:, 0]])
        return self._smallest(g, np.where(hit, dist, np.inf))

    def _contacts(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geom pairs (n, 2) within the detection margin at ``qpos`` and their distances (n,)."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        if d.ncon == 0:
            return np.zeros((0, 2), int), np.zeros(0)
        return d.contact.geom.copy(), d.contact.dist.copy()

    def _smallest(self, g: np.ndarray, values: np.ndarray) -> tuple[float, str]:
        """(smallest value, its pair's names), or (inf, "") when there is none (or all are inf)."""
        if len(values) == 0 or not np.isfinite(values.min()):
            return np.inf, ""
        i = int(np.argmin(values))
        return float(values[i]), f"{geom_name(self.model, int(g[i, 0]))} / {geom_name(self.model, int(g[i, 1]))}"


def geom_name(model: mujoco.MjModel, g: int) -> str:
    """A geom's name, or its body's when the geom has none (the Panda's meshes)."""
    return model.geom(g).name or model.body(model.geom_bodyid[g]).name


@dataclass
class CellParts:
    """Where the arms and the object sit in the compiled workcell model: each arm's handles and
    sweep radii, the object's body, geoms and free joint, and per-geom masks."""

    arms: dict[str, ArmHandles]
    radii: dict[str, np.ndarray]  # sweep_radii of each arm
    object_body: int
    object_geoms: np.ndarray
    obj_qpos: int  # first qpos address of the object's free joint (7 values)
    obj_dof: int  # first dof address of it (6 values)
    arm_index: dict[str, int]
    arm_of_geom: np.ndarray  # (ngeom,) arm index of each geom, -1: not an arm's
    is_arm_geom: np.ndarray  # (ngeom,) bool
    is_object_geom: np.ndarray  # (ngeom,) bool

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "CellParts":
        """Read the parts of a model composed by :func:`actnerf_lite.robot.scene.compose_spec`."""
        arms = {a: ArmHandles.from_model(model, a) for a in ARM_NAMES}
        body = model.body(OBJECT_BODY).id
        object_geoms = np.array([g for g in range(model.ngeom)
                                 if in_subtree(model, int(model.geom_bodyid[g]), body)])
        jnt = model.body_jntadr[body]
        arm_of_geom = np.full(model.ngeom, -1)
        for i, a in enumerate(ARM_NAMES):
            arm_of_geom[arms[a].geoms] = i
        is_object = np.zeros(model.ngeom, bool)
        is_object[object_geoms] = True
        return cls(arms=arms, radii={a: sweep_radii(model, arms[a]) for a in ARM_NAMES}, object_body=body,
                   object_geoms=object_geoms, obj_qpos=int(model.jnt_qposadr[jnt]), obj_dof=int(model.jnt_dofadr[jnt]),
                   arm_index={a: i for i, a in enumerate(ARM_NAMES)}, arm_of_geom=arm_of_geom,
                   is_arm_geom=arm_of_geom >= 0, is_object_geom=is_object)

    @property
    def obj_slice(self) -> slice:
        """The object's free joint in ``qpos``."""
        return slice(self.obj_qpos, self.obj_qpos + 7)
