"""View-selection policies with one harness signature (method.md, "Baselines").

    action = policy.choose(ensemble, dataset, robot_state, intr, rng)

* :class:`OursPolicy`: the uncertainty planner, :func:`actnerf_lite.planning.next_action`.
* :class:`RandomPolicy`: the first reachable pose of a random shell sample.
* :class:`FurthestPolicy`: of ~500 reachable shell samples, the one with the largest mean angle
  (seen from the object) to the views already in the dataset.

The baselines flip once, at the first call where ``robot_state.flip_possible`` (a grasp passed
the threshold) when built with ``allow_flip=True``. (ActiveNeRF comes with the loop.)
Every policy returns a :class:`~actnerf_lite.planning.Action`; the baselines leave ``U`` and
``L`` as NaN (they do not look at the model's uncertainty).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from actnerf_lite import planning as pl
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.geometry import angle_between_deg, flip_transform, invert


class Policy(Protocol):
    """Anything that picks the next action from the model, the data and the robot."""

    name: str

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        ...


@dataclass
class OursPolicy:
    """ActNeRF's planner: minimise ``lam Gamma - U`` (flip branch when allowed and possible)."""

    lam: float = 1.0
    allow_flip: bool = False
    flip_cost: float = pl.FLIP_COST
    config: pl.PlannerConfig | None = None
    name: str = "ours"

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        return pl.next_action(ensemble, robot_state, intr, allow_flip=self.allow_flip,
                              flip_possible=robot_state.flip_possible, lam=self.lam,
                              seed=int(rng.integers(2**31)), dataset=dataset, flip_cost=self.flip_cost,
                              config=self.config)


@dataclass
class _Baseline:
    """Shared parts of the model-free baselines: shell samples, reachability, the one flip."""

    allow_flip: bool = False
    n_samples: int = 500
    flip_axis: str = "x"
    flipped: bool = field(default=False, init=False)

    def _candidates(self, dataset, state: pl.RobotState, rng: np.random.Generator) -> np.ndarray:
        r0 = pl.shell_radius(dataset)
        T = pl.sample_candidates(state, r0, self.n_samples, rng)
        ok = state.check_reachable(T)
        if not ok.any():
            raise ValueError(f"none of the {len(T)} sampled candidate poses is reachable by any arm")
        return T[ok]

    def _flip_now(self, state: pl.RobotState) -> bool:
        if self.allow_flip and state.flip_possible and not self.flipped:
            self.flipped = True
            return True
        return False

    def _object_pose(self, state: pl.RobotState, flip: bool) -> np.ndarray:
        """``T_world_obj`` the new view will be seen through (after the flip, for a flip)."""
        return state.T_world_obj @ flip_transform(self.flip_axis) if flip else state.T_world_obj

    def _action(self, state: pl.RobotState, T_world: np.ndarray, flip: bool, t0: float,
                counts: dict[str, int]) -> pl.Action:
        T_after = self._object_pose(state, flip)
        T_obj = invert(T_after) @ T_world
        arm = state.arm_for(T_world)[0]
        gamma = pl.move_cost(state.arm_cameras[arm], T_world) + (pl.FLIP_COST if flip else 0.0)
        return pl.Action(kind="flip" if flip else "move", arm=arm, T_obj_cam=T_obj, T_world_cam=T_world,
                         U=float("nan"), Gamma=gamma, L=float("nan"), below_centre=bool(T_obj[2, 3] < 0),
                         counts=counts, seconds=time.perf_counter() - t0,
                         T_world_obj_after=T_after if flip else None)


@dataclass
class RandomPolicy(_Baseline):
    """The first reachable pose of a random sample of the view shell."""

    name: str = "random"

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        t0 = time.perf_counter()
        T = self._candidates(dataset, robot_state, rng)
        flip = self._flip_now(robot_state)
        return self._action(robot_state, T[0], flip, t0, {"sampled": self.n_samples, "reachable": len(T)})


@dataclass
class FurthestPolicy(_Baseline):
    """The reachable pose whose direction from the object is, on average, furthest (in angle)
    from the dataset's camera directions."""

    name: str = "furthest"

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        t0 = time.perf_counter()
        if dataset is None or len(dataset) == 0:
            raise ValueError("the dataset is empty: the furthest-view policy needs previous views")
        T = self._candidates(dataset, robot_state, rng)
        flip = self._flip_now(robot_state)
        dirs = (invert(self._object_pose(robot_state, flip))[None] @ T)[:, :3, 3]
        seen = dataset.poses[:, :3, 3]
        mean_angle = angle_between_deg(dirs[:, None, :], seen[None, :, :]).mean(1)
        best = int(np.argmax(mean_angle))
        return self._action(robot_state, T[best], flip, t0, {"sampled": self.n_samples, "reachable": len(T)})
