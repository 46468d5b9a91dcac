"""The collapse guard: an iteration whose captures wreck the model is rolled back.

After an iteration's training, the PSNR of fixed guard views (the start's training views) is
compared with its value after the last iteration; a fall of more than ``GUARD_DROP_DB`` rolls the
learner (and the belief it moved) back, sets the iteration's captures aside and trains the same
steps without them.
"""
from __future__ import annotations

import copy
import sys
from typing import Callable

import numpy as np

from actnerf_lite.active.recorder import Recorder
from actnerf_lite.active.state import LoopState

#: The collapse guard rolls an iteration back when the PSNR of its guard views (the start's training
#: views) falls by more than this after training on the iteration's captures ...
GUARD_DROP_DB = 1.5
#: ... a PSNR with this ceiling, -10 log10(MSE + 10^(-ceiling/10)): a model reproduces its own views
#: far above the ceiling, and new views move that by a few dB without anything going wrong; a collapse
#: (the object carved away) takes it well below the ceiling (benchmarks/ablations/occlusion_fixture.py
#: makes one; the figures: benchmarks/ablations/results/README.md).
GUARD_CEILING_DB = 25.0


def guard_psnr(learner, state: LoopState) -> float:
    """The collapse guard's measure: the mean over the guard views (the start's training views)
    of the PSNR, with a ceiling of ``GUARD_CEILING_DB``, of the learner's mean image against the
    segmented capture, on known pixels. Cheap: a handful of the learner's own views, rendered once."""
    floor = 10.0 ** (-GUARD_CEILING_DB / 10.0)
    views = [state.dataset.views[i] for i in state.guard_views if i < len(state.dataset)]
    if not views:
        return float("nan")
    pred = learner.render(np.stack([v.T_obj_cam for v in views]), views[0].intr).rgb.mean(0)
    pred = pred.detach().cpu().numpy()
    values = []
    for v, img in zip(views, pred):
        k = v.known_mask
        target = v.rgb * v.mask[..., None] if v.segmented else v.rgb
        values.append(-10.0 * np.log10(float(np.mean((img[k] - target[k]) ** 2)) + floor))
    return float(np.mean(values))


def train_guarded(train: Callable[[int], None], learner, wc, state: LoopState, recorder: Recorder, steps: int,
                  views_before: int, rec: dict) -> None:
    """``train(steps)``, then guard against collapse: when the guard PSNR falls more than
    ``GUARD_DROP_DB`` below its value after the last iteration, warn (``rec["warning"]`` and a line
    on the terminal), roll the learner and the belief back, set this iteration's captures aside
    (listed under ``rec["set_aside"]`` and in ``captures/set_aside.jsonl``) and train again without them."""
    before = copy.deepcopy(learner.state_dict())
    belief = wc.believed_object_pose.copy()
    train(steps)
    value = guard_psnr(learner, state)
    previous = state.records[-1].get("guard", {}).get("psnr") if state.records else None
    rec["guard"] = {"psnr": value}
    if previous is None or not value < previous - GUARD_DROP_DB or len(state.dataset) == views_before:
        return
    rec["warning"] = (f"collapse guard: the guard views fell from {previous:.2f} to {value:.2f} dB; rolled back "
                      f"and set this iteration's {len(state.dataset) - views_before} capture(s) aside")
    print(f"warning: iteration {rec['iteration']}: {rec['warning']}", file=sys.stderr, flush=True)
    learner.load_state_dict(before)
    wc.set_believed_object_pose(belief)
    recorder.set_aside(views_before, f"the guard views fell {previous - value:.2f} dB after training on them", rec)
    train(steps)
    rec["guard"] = {"psnr": guard_psnr(learner, state), "rolled_back_from": value}
