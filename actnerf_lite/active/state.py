"""What an active-learning run has done so far: one dataclass, checkpointed whole.

A checkpoint (:meth:`actnerf_lite.runfolder.RunFolder.save_checkpoint`) holds the learner's
state, the workcell's (``workcell`` and ``wc_*``) and :class:`LoopState`: every field goes to
the checkpoint by its type (numpy arrays and the training views to ``arrays.npz``, the random
streams as their bit generators' states, the rest to ``state.json``), so a field added here is
saved and restored with no other line to change.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from actnerf_lite.nerf.dataset import ViewDataset

#: The layout tag of a checkpoint's loop state; one written before it (a loop with its state in
#: hand-listed keys) is refused on resume.
LAYOUT = "actnerf_lite.LoopState/1"
_VIEW_ARRAYS = ("view_rgb", "view_mask", "view_T_obj_cam", "view_segmented", "view_group", "view_known")


@dataclass
class LoopState:
    """The run's progress: iteration, belief bookkeeping, spending, random streams, views, records."""

    dataset: ViewDataset  # the training views, stored through their pose group's belief
    views_rng: np.random.Generator  # the initial poses and the perturbed twins
    policy_rng: np.random.Generator  # what the policy draws (candidates, random choices)
    truth_ref: np.ndarray  # the object's true pose that no move may change (evaluation side)
    iteration: int = -1  # the last finished iteration (0: the start)
    cost: float = 0.0  # cumulative Gamma (eq. 8, alpha_3 per flip)
    flips_done: int = 0
    # views are stored through the belief of their pose group (0 until a re-acquired flip): the
    # group's trained correction then moves the belief (actnerf_lite.nerf.pose_refinement)
    pose_group: int = 0
    group_pose: np.ndarray | None = None  # the belief group pose_group's views are stored through
    stop_reason: str = ""
    guard_views: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # the collapse guard's (the start's)
    records: list[dict] = field(default_factory=list)  # the finished iterations' records
    seconds: dict[str, float] = field(default_factory=dict)  # time per phase over the run
    replay_frames: list[np.ndarray] = field(default_factory=list)  # workcell qpos (actnerf_lite.active.recorder)
    replay_labels: list[str] = field(default_factory=list)
    next_frame_time: float = 0.0  # simulated time of the next replay frame

    def to_checkpoint(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays for the npz, JSON-able values) of every field, with the layout tag."""
        arrays: dict[str, np.ndarray] = {}
        plain: dict = {"layout": LAYOUT}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, ViewDataset):
                arrays.update(_view_arrays(value))
            elif isinstance(value, np.random.Generator):
                plain[f.name] = value.bit_generator.state
            elif f.name == "replay_frames":
                arrays[f.name] = np.stack(value) if value else np.zeros((0, 0))
            elif isinstance(value, np.ndarray):
                arrays[f.name] = value
            else:
                plain[f.name] = value
        return arrays, plain

    @classmethod
    def from_checkpoint(cls, arrays: dict[str, np.ndarray], plain: dict, intr, where: str | Path) -> "LoopState":
        """The state :meth:`to_checkpoint` wrote (``intr``: the training views' camera); a
        checkpoint of another layout is refused with what to do (``where``: its run folder)."""
        if plain.get("layout") != LAYOUT:
            raise ValueError(f"the checkpoint in {where} was written by an older kit, whose loop kept its state in "
                             "another layout; this kit cannot continue it. Finish it with the kit that started it, "
                             "or start the run again in another --out")
        values = {}
        for f in fields(cls):
            if f.name == "dataset":
                values[f.name] = _dataset(arrays, intr)
            elif f.name.endswith("_rng"):
                values[f.name] = _generator(plain[f.name])
            elif f.name == "replay_frames":
                values[f.name] = list(arrays[f.name])
            elif f.name in arrays:
                values[f.name] = np.asarray(arrays[f.name])
            elif f.name in plain:
                values[f.name] = plain[f.name]
        return cls(**values)


def _view_arrays(dataset: ViewDataset) -> dict[str, np.ndarray]:
    views = dataset.views
    return dict(zip(_VIEW_ARRAYS, (
        np.stack([np.round(v.rgb * 255).astype(np.uint8) for v in views]),
        np.stack([v.mask for v in views]),
        np.stack([v.T_obj_cam for v in views]),
        np.array([v.segmented for v in views]),
        dataset.groups,
        np.stack([v.known_mask for v in views]))))


def _dataset(arrays: dict[str, np.ndarray], intr) -> ViewDataset:
    dataset = ViewDataset()
    for rgb, mask, T, seg, g, known in zip(*(arrays[k] for k in _VIEW_ARRAYS)):
        dataset.add(rgb, mask, T, intr, bool(seg), int(g), known=known)
    return dataset


def _generator(state: dict) -> np.random.Generator:
    bit_generator = getattr(np.random, state["bit_generator"])()
    bit_generator.state = state
    return np.random.Generator(bit_generator)
