"""View-selection policies with one harness signature (paper V, the baselines):

    policy = make_policy("ours")            # or "random", "furthest"
    action = policy.choose(learner, dataset, robot_state, intr, rng)

* :class:`OursPolicy`: the uncertainty planner, :func:`actnerf_lite.active.planning.next_action`; it flips
  when its Flip branch wins (``PlannerConfig.allow_flip``; off: "ours without flip").
* :class:`RandomPolicy`: the first reachable pose of a random shell sample.
* :class:`FurthestPolicy`: of ~500 reachable shell samples, the one with the largest mean angle
  (seen from the object) to the views already in the dataset.

Policies hold no state about flips: the loop offers a flip through ``robot_state.flip_pose`` (the
believed post-flip object pose of the grasp it would flip) only while one is still allowed, and a
baseline flips whenever it is offered (the paper's baselines flip at the first iteration whose
grasp passes the threshold). A policy touches the learner only through ``render`` /
``render_rays`` (the baselines not at all), so any learner fits the harness.

Every policy returns a :class:`~actnerf_lite.active.planning.Action` (with best-first fallbacks in
``alternatives_obj``); the baselines leave ``U`` and ``L`` as NaN (they do not look at the
model's uncertainty).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, fields, replace
from typing import Protocol

import numpy as np

from actnerf_lite.active import planning as pl
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.configs import LoopConfig, PlannerConfig
from actnerf_lite.geometry import angle_between_deg, invert


class Policy(Protocol):
    """Anything that picks the next action from the learner, the data and the robot."""

    name: str

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        ...


@dataclass
class OursPolicy:
    """ActNeRF's planner: minimise ``lam Gamma - U`` over Move and (when allowed and offered) Flip."""

    config: PlannerConfig = field(default_factory=PlannerConfig)
    name: str = "ours"

    @classmethod
    def for_loop(cls, cfg: LoopConfig) -> "OursPolicy":
        """The policy of a loop run: its planner, flipping when the run allows flips."""
        return cls(config=replace(cfg.planner, allow_flip=cfg.flip))

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        return pl.next_action(ensemble, robot_state, intr, self.config, seed=int(rng.integers(2**31)),
                              dataset=dataset)


@dataclass
class _Baseline:
    """Shared parts of the model-free baselines: shell samples, reachability, the flip when offered."""

    n_samples: int = 500
    flip_cost: float = pl.FLIP_COST  # alpha_3, for the action's Gamma
    shell: tuple[float, float] = PlannerConfig.shell

    @classmethod
    def for_loop(cls, cfg: LoopConfig):
        """The policy of a loop run: a flip charged the run's alpha_3."""
        return cls(flip_cost=cfg.planner.flip_cost)

    def _object_pose(self, state: pl.RobotState) -> tuple[np.ndarray, bool]:
        """The object pose the new view will be seen through, and whether the action flips."""
        flip = state.flip_pose is not None
        return (state.flip_pose if flip else state.T_world_obj), flip

    def _candidates(self, dataset, state: pl.RobotState, rng: np.random.Generator,
                    T_world_obj: np.ndarray) -> np.ndarray:
        """The reachable shell samples around the object at ``T_world_obj``, in sample order."""
        r0 = pl.shell_radius(dataset)
        T = pl.sample_candidates(state, r0, self.n_samples, rng, self.shell, centre=T_world_obj[:3, 3])
        ok = state.check_reachable(T)
        if not ok.any():
            raise ValueError(f"none of the {len(T)} sampled candidate poses is reachable by any arm")
        return T[ok]

    def _action(self, state: pl.RobotState, T_world: np.ndarray, T_world_obj: np.ndarray, flip: bool,
                t0: float, counts: dict[str, int]) -> pl.Action:
        """The action for ranked camera poses (K, 4, 4): the first one, the others as fallbacks."""
        T_obj = invert(T_world_obj)[None] @ T_world
        arm = state.arm_for(T_world[:1])[0]
        gamma = pl.move_cost(state.arm_cameras[arm], T_world[0]) + (self.flip_cost if flip else 0.0)
        return pl.Action(kind="flip" if flip else "move", arm=arm, T_obj_cam=T_obj[0], T_world_cam=T_world[0],
                         U=float("nan"), Gamma=gamma, L=float("nan"), below_centre=bool(T_obj[0, 2, 3] < 0),
                         counts=counts, seconds=time.perf_counter() - t0,
                         T_world_obj_after=T_world_obj.copy() if flip else None, alternatives_obj=T_obj[1:])


@dataclass
class RandomPolicy(_Baseline):
    """The first reachable pose of a random sample of the view shell (the other reachable samples,
    in sample order, are the fallbacks)."""

    name: str = "random"

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        t0 = time.perf_counter()
        T_world_obj, flip = self._object_pose(robot_state)
        T = self._candidates(dataset, robot_state, rng, T_world_obj)
        return self._action(robot_state, T, T_world_obj, flip, t0, {"sampled": self.n_samples, "reachable": len(T)})


@dataclass
class FurthestPolicy(_Baseline):
    """The reachable pose whose direction from the object is, on average, furthest (in angle)
    from the dataset's camera directions (fallbacks: the others by that mean angle)."""

    name: str = "furthest"

    def choose(self, ensemble, dataset, robot_state: pl.RobotState, intr: Intrinsics,
               rng: np.random.Generator) -> pl.Action:
        t0 = time.perf_counter()
        if dataset is None or len(dataset) == 0:
            raise ValueError("the dataset is empty: the furthest-view policy needs previous views")
        T_world_obj, flip = self._object_pose(robot_state)
        T = self._candidates(dataset, robot_state, rng, T_world_obj)
        order = furthest_order((invert(T_world_obj)[None] @ T)[:, :3, 3], dataset.poses[:, :3, 3])
        return self._action(robot_state, T[order], T_world_obj, flip, t0,
                            {"sampled": self.n_samples, "reachable": len(T)})


def furthest_order(dirs: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The furthest-view rule: indices of the candidate directions ``dirs`` (M, 3), seen from the
    object, by decreasing mean angle to the seen directions ``seen`` (N, 3) (ties in sample order).
    Neither needs unit length. (M,) int."""
    mean_angle = angle_between_deg(np.asarray(dirs, float)[:, None, :], np.asarray(seen, float)[None, :, :]).mean(1)
    return np.argsort(-mean_angle, kind="stable")


#: The policies :func:`make_policy` builds, by name (ActiveNeRF and FisherRF, in their own
#: modules, are imported when asked for: :data:`actnerf_lite.configs.POLICY_NAMES` lists all).
POLICIES: dict[str, type] = {"ours": OursPolicy, "random": RandomPolicy, "furthest": FurthestPolicy}
_ELSEWHERE = {"activenerf": ("actnerf_lite.active.activenerf", "ActiveNeRFPolicy"),
              "fisherrf": ("actnerf_lite.active.fisherrf", "FisherRFPolicy")}


def policy_class(name: str) -> type:
    """The class of the policy called ``name`` (one of :data:`actnerf_lite.configs.POLICY_NAMES`)."""
    if name in POLICIES:
        return POLICIES[name]
    if name in _ELSEWHERE:
        import importlib

        module, cls = _ELSEWHERE[name]
        return getattr(importlib.import_module(module), cls)
    raise ValueError(f"unknown policy {name!r}: choose one of {', '.join([*POLICIES, *_ELSEWHERE])}")


def make_policy(name: str, **options) -> Policy:
    """The policy called ``name`` (see :func:`policy_class`), built with ``options`` (its dataclass
    fields, e.g. ``make_policy("ours", config=PlannerConfig(allow_flip=False))`` or
    ``make_policy("furthest", n_samples=200)``)."""
    cls = policy_class(name)
    allowed = {f.name for f in fields(cls) if f.init and f.name not in ("name", "learner")}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(f"policy {name!r} has no option {', '.join(unknown)}: it takes {', '.join(sorted(allowed))}")
    return cls(**options)
