"""The experiments' random streams (:mod:`actnerf_lite.seeding`): spawned children of one
``SeedSequence`` per experiment and seed, made alone by their spawn path, apart from a loop run's."""
from __future__ import annotations

import numpy as np
import pytest

from actnerf_lite.seeding import EXPERIMENTS, child_sequence, experiment_sequence, int_seed, run_streams


def state(seq: np.random.SeedSequence) -> list[int]:
    return seq.generate_state(4).tolist()


def test_an_experiment_stream_is_the_spawned_child_at_its_path():
    def root() -> np.random.SeedSequence:  # a fresh one: spawn() counts its children
        return np.random.SeedSequence((7, EXPERIMENTS["table3"]))

    assert state(experiment_sequence("table3", 7, 3)) == state(root().spawn(4)[3])
    assert state(experiment_sequence("table3", 7, 3, 1, 5)) == state(root().spawn(4)[3].spawn(2)[1].spawn(6)[5])
    seq = experiment_sequence("gsr", 0, 2)
    assert state(child_sequence(seq, 1)) == state(child_sequence(seq, 1)) == state(experiment_sequence("gsr", 0, 2, 1))


def test_experiment_streams_are_none_of_a_loop_runs_and_differ_by_path_seed_and_experiment():
    loop = {tuple(state(s)) for s in run_streams(0).children.values()}
    ours = [experiment_sequence(e, s, *p) for e in EXPERIMENTS for s in (0, 1) for p in ((0,), (1,), (0, 0), (0, 1))]
    states = [tuple(state(s)) for s in ours]
    assert len(set(states)) == len(states) and not loop & set(states)
    assert run_streams(0).int_seed("learner") == int_seed(run_streams(0).sequence("learner")) < 2 ** 31


def test_bad_names_seeds_and_paths_are_refused():
    with pytest.raises(KeyError, match="table3"):
        experiment_sequence("table4", 0)
    with pytest.raises(ValueError, match="non-negative"):
        experiment_sequence("gsr", -1)
    with pytest.raises(ValueError, match="spawn path"):
        experiment_sequence("gsr", 0, -2)
