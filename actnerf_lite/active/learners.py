"""The learners the loop can train, one registry (paper V-B: ours and the baselines' models).

Each kind names its class, how the loop builds one for a run, and the tag its saved state carries
(``model.pt``, ``before_flip.pt`` and the checkpoints' ``learner.pt`` say which kind they hold):

* ``"ensemble"``: :class:`~actnerf_lite.nerf.ensemble.NerfEnsemble`, the learner of ours, the
  random and furthest baselines and FisherRF (which scores one member);
* ``"activenerf"``: :class:`~actnerf_lite.active.activenerf.ActiveNeRF`, one field with a variance
  head, the learner ActiveNeRF's policy asks for.

A policy names its learner with a ``learner`` attribute (absent: the ensemble); :func:`load_learner`
is the one loader of a saved learner.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

from actnerf_lite.configs import LoopConfig


class Learner(Protocol):
    """What the loop trains, evaluates and hands to the policy (e.g. a ``NerfEnsemble``)."""

    half_size: float
    total_steps: int

    def fit(self, dataset, steps: int | None = None, seconds: float | None = None, progress: bool = True): ...

    def render(self, poses, intr, n_samples: int | None = None, with_weights: bool = False): ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


@dataclass(frozen=True)
class LearnerKind:
    """One registered learner: its class (``module:Class``), how a run builds it and whether a
    saved state is one of it."""

    name: str
    path: str
    build: Callable[[type, LoopConfig, float, int], Learner]  # (class, config, half size, seed)
    holds: Callable[[dict], bool]  # whether a saved state dict is this kind's

    @property
    def cls(self) -> type:
        module, name = self.path.split(":")
        return getattr(importlib.import_module(module), name)


def _ensemble_state(state: dict) -> bool:
    from actnerf_lite.nerf.ensemble import STATE_FORMAT

    return state.get("format") == STATE_FORMAT


LEARNERS: dict[str, LearnerKind] = {
    "ensemble": LearnerKind(
        "ensemble", "actnerf_lite.nerf.ensemble:NerfEnsemble",
        lambda cls, cfg, half, seed: cls(half, cfg.members, seed=seed, config=cfg.fit), _ensemble_state),
    "activenerf": LearnerKind(
        "activenerf", "actnerf_lite.active.activenerf:ActiveNeRF",
        lambda cls, cfg, half, seed: cls(half, config=cfg.activenerf, seed=seed),
        lambda state: state.get("kind") == "activenerf"),
}


def learner_kind(policy) -> LearnerKind:
    """The learner a policy (an object, or a policy name) trains: its ``learner`` attribute, else the ensemble."""
    if isinstance(policy, str):
        from actnerf_lite.active.policies import policy_class

        policy = policy_class(policy)
    name = getattr(policy, "learner", "ensemble")
    if name not in LEARNERS:
        raise ValueError(f"unknown learner {name!r}: choose one of {', '.join(LEARNERS)}")
    return LEARNERS[name]


def build_learner(policy, cfg: LoopConfig, half_size: float, seed: int) -> Learner:
    """A fresh learner of the kind ``policy`` trains, for a run with ``cfg``."""
    kind = learner_kind(policy)
    return kind.build(kind.cls, cfg, half_size, seed)


def learner_from_state(state: dict) -> Learner:
    """A learner rebuilt from a saved state dict, of the kind its tag names."""
    for kind in LEARNERS.values():
        if isinstance(state, dict) and kind.holds(state):
            return kind.cls.from_state_dict(state)
    from actnerf_lite.nerf.ensemble import NerfEnsemble

    return NerfEnsemble.from_state_dict(state)  # no kind's tag: the ensemble's check says what is wrong


def load_learner(path: str | Path) -> Learner:
    """The learner saved at ``path`` (``model.pt``, ``before_flip.pt``), of the kind its state names."""
    import torch

    from actnerf_lite.nerf.ensemble import NerfEnsemble

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001  (missing, refused or foreign: the ensemble's loader says which)
        return NerfEnsemble.load(path)
    return learner_from_state(state)
