"""Every random stream of a run, derived from one ``numpy.random.SeedSequence``.

A run's seed makes one ``SeedSequence``; each consumer gets its own spawned child, named in
:data:`STREAMS`, so no two consumers share a stream and adding draws to one never shifts another.
The order of :data:`STREAMS` is part of the record format: append new names, never reorder.

    >>> from actnerf_lite.seeding import run_streams
    >>> s = run_streams(0)
    >>> s.rng("views").uniform()  # doctest: +SKIP

The experiments that are no loop run (Table III's fits and cases, the grasp success rate's
placements) draw the same way from their own root, ``SeedSequence((seed, number))`` with the
experiment's number in :data:`EXPERIMENTS`, so none of their streams is one of a loop run's:
:func:`experiment_sequence` names a stream by its spawn path under that root (the object's
index, the consumer's, the case's), so any stream is made alone, in any order, on any worker.
Records made this way carry :data:`SEEDING`; records without it were made with the earlier
seeds (offsets of the config's seed) and are tabulated as they are, never extended.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The consumers of a loop run, in spawn order: the initial and perturbed camera poses, the
#: policy's candidate samples, the learner's initialisation and ray sampling, the workcell's
#: image-pose noise, the pose re-acquisition's starts and pixel subsets.
STREAMS: tuple[str, ...] = ("views", "policy", "learner", "workcell", "recovery")


@dataclass(frozen=True)
class RunStreams:
    """The named children of one run's ``SeedSequence``."""

    seed: int
    children: dict[str, np.random.SeedSequence]

    def sequence(self, name: str) -> np.random.SeedSequence:
        """The child ``SeedSequence`` of consumer ``name`` (one of :data:`STREAMS`)."""
        if name not in self.children:
            raise KeyError(f"no random stream {name!r}: the streams are {', '.join(STREAMS)}")
        return self.children[name]

    def rng(self, name: str) -> np.random.Generator:
        """A fresh numpy ``Generator`` on consumer ``name``'s stream (the same draws every call)."""
        return np.random.default_rng(self.sequence(name))

    def int_seed(self, name: str) -> int:
        """A 31-bit integer seed for consumers that take an int (torch generators, the field's
        per-member initialisation), drawn from consumer ``name``'s stream."""
        return int_seed(self.sequence(name))


def int_seed(sequence: np.random.SeedSequence) -> int:
    """A 31-bit integer seed drawn from ``sequence``, for consumers that take an int."""
    return int(sequence.generate_state(1, np.uint32)[0] >> 1)


def _check_seed(seed: int) -> int:
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"a seed is a non-negative integer, got {seed!r}")
    return int(seed)


def run_streams(seed: int) -> RunStreams:
    """Spawn the named streams of a run from ``SeedSequence(seed)``."""
    children = np.random.SeedSequence(_check_seed(seed)).spawn(len(STREAMS))
    return RunStreams(int(seed), dict(zip(STREAMS, children)))


#: The experiments outside a loop run, each with its fixed number: its streams descend from
#: ``SeedSequence((seed, number))``. Part of the record format: new experiments take new numbers.
EXPERIMENTS: dict[str, int] = {"table3": 1, "gsr": 2}
#: The seeding tag written beside an experiment's records (see the module docstring).
SEEDING = "seedsequence-1"


def experiment_sequence(experiment: str, seed: int, *path: int) -> np.random.SeedSequence:
    """The stream of ``experiment`` at spawn ``path`` under its root (the module docstring):
    ``experiment_sequence("gsr", s, 3)`` is ``SeedSequence((s, 2)).spawn(4)[3]``, and each further
    index spawns one level deeper, without spawning the siblings."""
    if experiment not in EXPERIMENTS:
        raise KeyError(f"no experiment {experiment!r}: the experiments are {', '.join(EXPERIMENTS)}")
    if any(not isinstance(k, (int, np.integer)) or k < 0 for k in path):
        raise ValueError(f"a spawn path is of non-negative integers, got {path!r}")
    return np.random.SeedSequence((_check_seed(seed), EXPERIMENTS[experiment]), spawn_key=tuple(int(k) for k in path))


def child_sequence(sequence: np.random.SeedSequence, index: int) -> np.random.SeedSequence:
    """Child ``index`` of ``sequence``, as ``sequence.spawn(index + 1)[index]`` on a fresh one
    (this neither spawns nor counts: the same child every call)."""
    return np.random.SeedSequence(sequence.entropy, spawn_key=(*sequence.spawn_key, int(index)),
                                  pool_size=sequence.pool_size)
