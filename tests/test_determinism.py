"""The same command gives the same records: at full size, through the flip, beside a busy CPU."""
from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import replace

import pytest
import torch

from actnerf_lite.configs import LoopConfig
from actnerf_lite.nerf.pose_refinement import GroupCorrections
from actnerf_lite.seeding import STREAMS, run_streams


def _strip(value):
    """A record without its wall-clock fields (every key naming seconds) and the machine's load."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if "seconds" not in k and k != "load_average"}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _records(folder) -> list[str]:
    """Each record, timings aside, as canonical JSON text (so that NaN equals NaN, as in the bytes)."""
    return [json.dumps(_strip(json.loads(line)), sort_keys=True)
            for line in (folder / "iterations.jsonl").read_text().splitlines()]


def _spin() -> None:
    while True:
        pass


def test_group_correction_gradient_is_bitwise_repeatable():
    """The pose-group correction's gradient sums thousands of rays onto 6 numbers per group; it
    must come out the same every time (a scatter with atomic adds did not)."""
    torch.manual_seed(0)
    corr = GroupCorrections()
    corr.ensure(2)
    with torch.no_grad():
        corr.xi += 0.01 * torch.randn_like(corr.xi)
    group = torch.randint(0, 3, (4096,))
    o, d = torch.randn(4096, 3), torch.randn(4096, 3)
    w = torch.randn(4096, 3)
    grads = []
    for _ in range(20):
        corr.xi.grad = None
        oc, dc = corr.apply(o, d, group)
        ((oc * w).sum() + (dc * w).sum()).backward()
        grads.append(corr.xi.grad.clone())
    assert all(torch.equal(grads[0], g) for g in grads[1:])
    assert grads[0].abs().sum() > 0


def test_run_streams_are_distinct_and_stable():
    a, b = run_streams(3), run_streams(3)
    draws = {name: a.rng(name).integers(0, 2**62, 4).tolist() for name in STREAMS}
    assert draws == {name: b.rng(name).integers(0, 2**62, 4).tolist() for name in STREAMS}
    assert len({tuple(v) for v in draws.values()}) == len(STREAMS)  # no two consumers share a stream
    assert run_streams(4).rng("views").integers(0, 2**62) != a.rng("views").integers(0, 2**62)
    with pytest.raises(ValueError, match="non-negative"):
        run_streams(-1)


def _offer_a_flip_at_once(real_check):
    """The real grasp check (its score stays in the records), offering the default grasp's flip
    when no grasp passes yet, so that a short segment goes through a flip."""
    def check(wc, learner, config):
        from actnerf_lite.robot.flip import default_grasp, intended_flip_pose

        grasp, pose, info = real_check(wc, learner, config)
        if pose is None:
            grasp = default_grasp(wc.obj, wc.believed_object_pose)
            pose = intended_flip_pose(grasp, wc.believed_object_pose, wc.obj, wc.layout)
            info = {**info, "flip_possible": True, "forced": True}
        return grasp, pose, info
    return check


def _run_segment(cfg: LoopConfig, out) -> list[dict]:
    from actnerf_lite.active.loop import ActiveLearningLoop

    loop = ActiveLearningLoop(cfg, out)
    try:
        loop.run()
    finally:
        loop.close()
    return _records(out)


def _beside_burners(fn, n: int = 1):
    burners = [mp.get_context("fork").Process(target=_spin, daemon=True) for _ in range(n)]
    for p in burners:
        p.start()
    try:
        return fn()
    finally:
        for p in burners:
            p.kill()


def test_full_size_run_through_the_flip_is_identical_beside_a_busy_cpu(tmp_path, monkeypatch):
    """Full size (64 px, 5 members, the real steps and candidate counts): the start, the flip at
    iteration 1 and two iterations after it, once alone and once beside a process spinning on a
    core; the records (and the final metrics) must be equal to the bit."""
    from actnerf_lite.active import reorientation

    monkeypatch.delenv("ACTNERF_FAST", raising=False)
    monkeypatch.setattr(reorientation, "grasp_check", _offer_a_flip_at_once(reorientation.grasp_check))
    cfg = replace(LoopConfig(), policy="random", min_views_before_flip=0, iterations=3, eval_every=3, n_validation=8)
    assert cfg.image_size == 64 and cfg.members == 5 and cfg.steps_per_iteration == 40 and cfg.initial_steps == 300
    quiet = _run_segment(cfg, tmp_path / "quiet")
    busy = _beside_burners(lambda: _run_segment(cfg, tmp_path / "busy"))
    recs = [json.loads(r) for r in quiet]
    assert recs[1]["kind"] == "flip" and recs[1]["flip"]["executed"], recs[1]
    assert len(recs) == 4 and recs[1]["flip"]["recovery_trusted"], "two iterations must follow a trusted flip"
    assert recs[-1]["train_steps"] == 300 + 3 * 40
    assert quiet == busy
    metrics = [json.dumps(_strip(json.loads((tmp_path / n / "metrics.json").read_text())), sort_keys=True)
               for n in ("quiet", "busy")]
    assert metrics[0] == metrics[1]


@pytest.mark.parametrize("policy", ["ours", "random", "furthest", "activenerf", "fisherrf"])
def test_every_policy_gives_the_same_records_beside_a_busy_cpu(tmp_path, monkeypatch, policy):
    """Each policy, small sizes, through its flip (the robot's own, or ActiveNeRF's external one)."""
    from actnerf_lite.active import reorientation

    monkeypatch.setattr(reorientation, "grasp_check", _offer_a_flip_at_once(reorientation.grasp_check))
    cfg = LoopConfig(object="rubiks", policy=policy, flip=True, iterations=2, image_size=32, members=3,
                     initial_steps=30, steps_per_iteration=8, eval_every=2, n_validation=8, masks="sim",
                     min_views_before_flip=0)
    quiet = _run_segment(cfg, tmp_path / "quiet")
    busy = _beside_burners(lambda: _run_segment(cfg, tmp_path / "busy"))
    if policy != "ours":  # the others flip at the first offer (ActiveNeRF's external flip: at iteration 1)
        assert any(json.loads(r).get("flip", {}).get("executed") for r in quiet), quiet
    assert quiet == busy
