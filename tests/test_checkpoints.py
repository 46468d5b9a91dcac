"""Checkpoints: written beside the previous one and renamed into place, a half-written one ignored
and cleaned, a damaged one refused by name with nothing changed, and a real kill -9 in the middle
of a checkpoint write that resumes to the records of an uninterrupted run (fast mode)."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from actnerf_lite.runfolder import KILL_HOOK_ENV, MANIFEST, RunFolder, append_jsonl


def save(folder: RunFolder, k: int) -> Path:
    """A small checkpoint ``iteration_<k>`` whose every part holds ``k``."""
    return folder.save_checkpoint(f"iteration_{k:03d}", {"w": torch.full((64,), float(k))},
                                  {"a": np.full(32, k)}, {"iteration": k})


def loaded_iteration(folder: RunFolder) -> int:
    learner, arrays, state = folder.load_checkpoint()
    assert learner["w"][0].item() == arrays["a"][0] == state["iteration"]
    return state["iteration"]


def snapshot(path: Path) -> dict[str, str]:
    """Every file under ``path`` and the SHA-256 of its bytes."""
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}


def test_a_checkpoint_is_renamed_into_place_and_then_replaces_the_older_one(tmp_path):
    folder = RunFolder(tmp_path)
    save(folder, 0)
    final = save(folder, 1)
    assert sorted(p.name for p in final.parent.iterdir()) == ["iteration_001"]
    assert sorted(p.name for p in final.iterdir()) == ["arrays.npz", "learner.pt", MANIFEST, "state.json"]
    files = json.loads((final / MANIFEST).read_text())["files"]
    assert {name: entry["bytes"] for name, entry in files.items()} == {
        p.name: p.stat().st_size for p in final.iterdir() if p.name != MANIFEST}
    assert loaded_iteration(folder) == 1


def test_the_newest_complete_checkpoint_is_taken_and_a_half_written_one_is_ignored_and_cleaned(tmp_path):
    folder = RunFolder(tmp_path)
    root = save(folder, 9).parent
    shutil.copytree(root / "iteration_009", root / "iteration_010")
    (root / "iteration_010" / MANIFEST).unlink()  # no manifest: not a complete checkpoint of this kit
    assert folder.latest_checkpoint() == root / "iteration_009"
    save(folder, 10)
    shutil.copytree(root / "iteration_010", root / "iteration_008")  # a kill after the rename, before the cleaning
    assert folder.latest_checkpoint() == root / "iteration_010"
    shutil.rmtree(root / "iteration_008")
    shutil.copytree(root / "iteration_010", root / "iteration_011.tmp")  # a kill in the middle of a write
    (root / "iteration_011.tmp" / "learner.pt").write_bytes(b"half")
    assert folder.latest_checkpoint() == root / "iteration_010"
    assert loaded_iteration(folder) == 10
    assert sorted(p.name for p in root.iterdir()) == ["iteration_010"]  # the temporary is gone
    shutil.copytree(root / "iteration_010", root / "iteration_999")
    shutil.copytree(root / "iteration_010", root / "iteration_1000")
    assert folder.latest_checkpoint() == root / "iteration_1000"  # by number, not by spelling


def _truncate(p: Path) -> None:
    os.truncate(p, p.stat().st_size // 2)


def _flip_a_byte(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))


@pytest.mark.parametrize("name,damage,why", [
    ("learner.pt", _truncate, "is truncated or damaged"),
    ("arrays.npz", _flip_a_byte, "its SHA-256 differs"),
    ("state.json", _truncate, "is truncated or damaged"),
    (MANIFEST, _truncate, "not a valid manifest"),
])
def test_a_damaged_checkpoint_is_refused_by_name_and_nothing_is_changed(tmp_path, name, damage, why):
    folder = RunFolder(tmp_path)
    append_jsonl(folder.iterations_path, {"iteration": 0})
    final = save(folder, 0)
    (final.parent / "iteration_001.tmp").mkdir()  # a half-written one stays too: nothing is touched
    damage(final / name)
    before = snapshot(tmp_path)
    with pytest.raises(ValueError) as e:
        folder.load_checkpoint()
    msg = str(e.value)
    assert msg.startswith(f"cannot resume from {final / name}: ") and why in msg and "\n" not in msg
    assert msg.endswith(f"nothing in {tmp_path} was changed (start the run again with another --out)")
    assert snapshot(tmp_path) == before and (final.parent / "iteration_001.tmp").is_dir()


def test_recorded_iterations_without_a_checkpoint_are_refused(tmp_path):
    folder = RunFolder(tmp_path)
    assert folder.load_checkpoint() is None  # killed before its first checkpoint: the run starts over
    append_jsonl(folder.iterations_path, {"iteration": 0})
    with pytest.raises(ValueError, match="holds no complete checkpoint, though .* records 1 finished iterations"):
        folder.load_checkpoint()


def test_a_checkpoint_of_an_earlier_version_still_resumes(tmp_path):
    folder = RunFolder(tmp_path)
    root = save(folder, 3).parent
    (root / "iteration_003" / MANIFEST).unlink()  # the earlier layout: no manifest, LATEST names it
    (root / "LATEST").write_text("iteration_003\n")
    assert loaded_iteration(folder) == 3
    _truncate(root / "iteration_003" / "learner.pt")  # no manifest to tell: the reader does
    with pytest.raises(ValueError, match=r"iteration_003/learner.pt: it is damaged \(not a readable torch file"):
        folder.load_checkpoint()
    save(folder, 4)
    assert sorted(p.name for p in root.iterdir()) == ["iteration_004"]



def test_the_loop_state_is_checkpointed_whole_and_an_older_layout_is_refused(tmp_path):
    """Every LoopState field comes back from its checkpoint as it was (arrays, views, streams,
    records); a checkpoint whose loop state has no layout tag (the loop before LoopState) is refused
    on resume with what to do, before anything is loaded."""
    from dataclasses import fields

    from actnerf_lite.active.state import LoopState
    from actnerf_lite.cameras import Intrinsics
    from actnerf_lite.nerf.dataset import ViewDataset

    intr = Intrinsics(8, 8, 45.0)
    dataset = ViewDataset()
    rng = np.random.default_rng(0)
    for g in (0, 1):
        dataset.add(rng.integers(0, 256, (8, 8, 3)).astype(np.uint8), rng.random((8, 8)) > 0.5, np.eye(4), intr,
                    True, g, known=rng.random((8, 8)) > 0.2)
    views, policy = np.random.default_rng(1), np.random.default_rng(2)
    views.random(3)
    state = LoopState(dataset, views, policy, np.eye(4), iteration=2, cost=1.25, flips_done=1, pose_group=1,
                      group_pose=np.eye(4) * 2, stop_reason="", guard_views=np.arange(2), records=[{"iteration": 0}],
                      seconds={"train": 1.5}, replay_frames=[np.zeros(3), np.ones(3)], replay_labels=["0:", "1:move"],
                      next_frame_time=0.4)
    arrays, plain = state.to_checkpoint()
    folder = RunFolder(tmp_path)
    folder.save_checkpoint("iteration_002", {"w": torch.zeros(1)}, arrays, plain)
    _, arrays, plain = folder.load_checkpoint()
    back = LoopState.from_checkpoint(arrays, plain, intr, tmp_path)
    for f in fields(LoopState):
        a, b = getattr(state, f.name), getattr(back, f.name)
        if f.name == "dataset":
            for va, vb in zip(a.views, b.views, strict=True):
                assert np.array_equal(np.round(va.rgb * 255), np.round(vb.rgb * 255)) and va.group == vb.group
                assert np.array_equal(va.mask, vb.mask) and np.array_equal(va.known_mask, vb.known_mask)
        elif f.name.endswith("_rng"):
            assert a.random() == b.random(), f.name
        else:
            assert np.array_equal(np.asarray(a), np.asarray(b)) if f.name in ("group_pose", "truth_ref", "guard_views",
                                                                              "replay_frames") else a == b, f.name
    old = {k: v for k, v in plain.items() if k != "layout"}
    with pytest.raises(ValueError, match="written by an older kit.*Finish it with the kit that started it"):
        LoopState.from_checkpoint(arrays, old, intr, tmp_path)

# ---------------------------------------------------------------------------------------- a real kill -9
CHILD = """
import sys
from actnerf_lite.config import torch_threads
from actnerf_lite.configs import LoopConfig
from actnerf_lite.active.loop import ActiveLearningLoop
cfg = LoopConfig(object="rubiks", policy="random", flip=False, iterations=3, image_size=32, members=3,
                 initial_steps=30, steps_per_iteration=8, eval_every=0, n_validation=6, masks="sim", threads=1)
loop = ActiveLearningLoop(cfg, sys.argv[1])
with torch_threads(1):  # every iteration and its record; not the run's end (metrics, pictures, replay)
    loop.start()
    while not loop.done:
        loop.step()
"""
REPO = Path(__file__).resolve().parents[1]


def start(argv: list[str], **env: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *argv], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "ACTNERF_FAST": "1", "MUJOCO_GL": "egl",
                                            "OMP_WAIT_POLICY": "PASSIVE", **env})


def finish(p: subprocess.Popen) -> tuple[int, str]:
    _, err = p.communicate(timeout=300)
    return p.returncode, err


def without_timings(value):
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in ("seconds", "load_average")}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def test_a_kill_9_in_the_middle_of_a_checkpoint_write_resumes_to_the_uninterrupted_records(tmp_path, capsys):
    from actnerf_lite.__main__ import main

    whole, killed, damaged = tmp_path / "whole", tmp_path / "killed", tmp_path / "damaged"
    runs = [start(["-c", CHILD, str(whole)]),
            start(["-c", CHILD, str(killed)], **{KILL_HOOK_ENV: "iteration_002"})]
    (rc_whole, err_whole), (rc_killed, _) = finish(runs[0]), finish(runs[1])
    assert rc_whole == 0, err_whole
    assert rc_killed == -signal.SIGKILL  # died by kill -9, halfway through arrays.npz of iteration 2
    root = killed / "checkpoint"
    assert sorted(p.name for p in root.iterdir()) == ["iteration_001", "iteration_002.tmp"]
    assert not (root / "iteration_002.tmp" / MANIFEST).exists()
    assert [r["iteration"] for r in RunFolder(killed).records()] == [0, 1]
    shutil.copytree(killed, damaged)

    resume = start(["-m", "actnerf_lite", "run", "--resume", "--json", "--out", str(killed)])  # as a user does
    # meanwhile: the same folder with a truncated checkpoint is refused in one line, and kept as it was
    _truncate(damaged / "checkpoint" / "iteration_001" / "learner.pt")
    before = snapshot(damaged)
    assert main(["run", "--resume", "--out", str(damaged)]) == 2
    assert capsys.readouterr().err.startswith(
        f"error: cannot resume from {damaged / 'checkpoint' / 'iteration_001' / 'learner.pt'}: it is truncated")
    assert snapshot(damaged) == before

    rc_resumed, err_resumed = finish(resume)
    assert rc_resumed == 0, err_resumed
    folder = RunFolder(killed)
    assert folder.finished and not root.exists()  # a finished run drops its checkpoints
    assert [r["iteration"] for r in folder.records()] == [0, 1, 2, 3]
    assert without_timings(folder.records()) == without_timings(RunFolder(whole).records())
