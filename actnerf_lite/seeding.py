"""Every random stream of a run, derived from one ``numpy.random.SeedSequence``.

A run's seed makes one ``SeedSequence``; each consumer gets its own spawned child, named in
:data:`STREAMS`, so no two consumers share a stream and adding draws to one never shifts another.
The order of :data:`STREAMS` is part of the record format: append new names, never reorder.

    >>> from actnerf_lite.seeding import run_streams
    >>> s = run_streams(0)
    >>> s.rng("views").uniform()  # doctest: +SKIP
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
        return int(self.sequence(name).generate_state(1, np.uint32)[0] >> 1)


def run_streams(seed: int) -> RunStreams:
    """Spawn the named streams of a run from ``SeedSequence(seed)``."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"a seed is a non-negative integer, got {seed!r}")
    children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return RunStreams(int(seed), dict(zip(STREAMS, children)))
