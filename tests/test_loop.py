"""The active-learning loop on the workcell (fast mode): every policy, resume, budget, fallbacks,
the flip's frame, the underside learned after a flip, the command line."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from actnerf_lite import geometry as geo
from actnerf_lite.active import reorientation
from actnerf_lite.active.loop import ActiveLearningLoop, default_run_dir, ensure_run, run
from actnerf_lite.configs import LoopConfig
from actnerf_lite.runfolder import RunFolder


def tiny(**kw) -> LoopConfig:
    """A small, quick run on the Rubik's cube (32 px, 3 members, few steps)."""
    base = LoopConfig(object="rubiks", policy="random", flip=False, iterations=2, image_size=32, members=3,
                      initial_steps=30, steps_per_iteration=8, eval_every=0, n_validation=12, masks="sim")
    return replace(base, **kw)


def without_timings(value):
    """A record with every wall-clock field removed (the rest must reproduce exactly)."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items()
                if "seconds" not in k and k not in ("load_average", "out")}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


@pytest.mark.parametrize("policy,flip", [("ours", True), ("random", False), ("furthest", False),
                                         ("activenerf", False), ("fisherrf", True)])
def test_each_policy_runs_and_writes_its_folder(tmp_path, policy, flip):
    from actnerf_lite.active.activenerf import ActiveNeRF
    from actnerf_lite.active.replay import load_model

    cfg = tiny(policy=policy, flip=flip)
    metrics = run(cfg, tmp_path / "r")
    folder = RunFolder(tmp_path / "r")
    records = folder.records()
    assert [r["iteration"] for r in records] == [0, 1, 2]
    assert records[0]["views"] == cfg.initial_views
    for r in records[1:]:
        assert r["kind"] in ("move", "flip") and r["fallbacks"] >= 0
        assert r["cumulative_cost"] >= r["cost"] > 0.0
    assert records[-1]["views"] == cfg.initial_views + cfg.iterations * cfg.views_per_iteration
    assert metrics["views"] == records[-1]["views"] and metrics["iterations"] == 2
    # learning went on: the final model renders the validation views better than the first
    assert metrics["psnr"] > records[0]["psnr"]["psnr"]
    assert 0.0 <= metrics["fscore"] <= 1.0
    for name in ("config.json", "metrics.json", "curves.png", "replay.html", "model.pt"):
        assert (tmp_path / "r" / name).stat().st_size > 0, name
    # the training captures (numbered; a flip adds reference and recovery captures beside them)
    assert len(list((tmp_path / "r" / "captures").glob("[0-9][0-9][0-9]_*_mask.png"))) == metrics["views"]
    assert folder.latest_checkpoint() is None  # a finished run keeps the model, not the resumable state
    model = load_model(tmp_path / "r" / "model.pt")
    assert isinstance(model, ActiveNeRF) == (policy == "activenerf")  # ActiveNeRF trains its own learner
    assert model.total_steps == records[-1]["train_steps"]
    page = (tmp_path / "r" / "replay.html").read_text()
    assert "animation" in page.lower()
    # the flip: the grasp check runs on the model while a flip is allowed; a baseline flips at the
    # first grasp it is offered (the planner of "ours" may prefer a move); flips are counted
    executed = [r["iteration"] for r in records[1:] if r.get("flip", {}).get("executed")]
    assert metrics["flips"] == len(executed) == records[-1]["flips_done"] <= cfg.max_flips
    if not flip:
        assert executed == [] and all("grasp" not in r for r in records)
    elif policy != "activenerf":  # ActiveNeRF's flip is external, at a fixed iteration, without a grasp check
        for before, r in zip(records, records[1:]):  # checked in every iteration that may still flip
            assert ("grasp" in r) == (before["flips_done"] < cfg.max_flips), r
        offered = [r["iteration"] for r in records[1:] if r.get("grasp", {}).get("flip_possible")]
        if policy != "ours":
            assert offered and executed == offered[:1], (offered, executed)  # the Rubik's cube is graspable
            assert records[executed[0]]["kind"] == "flip"


def test_a_killed_run_leaves_a_readable_folder_and_resumes_to_the_same_numbers(tmp_path, monkeypatch):
    cfg = tiny(policy="ours", flip=False, iterations=3)
    whole = run(cfg, tmp_path / "whole")

    calls = {"n": 0}
    original = ActiveLearningLoop._train

    def dies_in_iteration_two(self, steps):
        calls["n"] += 1
        if calls["n"] == 3:  # the start, iteration 1, then the kill in iteration 2
            raise KeyboardInterrupt
        return original(self, steps)

    monkeypatch.setattr(ActiveLearningLoop, "_train", dies_in_iteration_two)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, tmp_path / "killed")
    monkeypatch.setattr(ActiveLearningLoop, "_train", original)

    folder = RunFolder(tmp_path / "killed")
    assert folder.read_config()["loop"]["iterations"] == 3
    assert [r["iteration"] for r in folder.records()] == [0, 1]
    assert folder.latest_checkpoint() is not None and folder.load_checkpoint() is not None
    assert not folder.finished
    with pytest.raises(FileExistsError, match="--resume"):  # a new run never overwrites it
        ActiveLearningLoop(cfg, tmp_path / "killed")

    resumed = run(out=tmp_path / "killed", resume=True)
    assert without_timings(folder.records()) == without_timings(RunFolder(tmp_path / "whole").records())
    assert without_timings(resumed) == without_timings(whole)


def test_a_budget_stops_the_run_before_the_action_that_would_exceed_it(tmp_path):
    metrics = run(tiny(iterations=6, budget=0.3), tmp_path / "b")
    assert metrics["stopped"] == "budget"
    assert metrics["iterations"] < 6
    assert metrics["cumulative_cost"] <= 0.3 + 1e-9
    records = RunFolder(tmp_path / "b").records()
    assert records[-1]["cumulative_cost"] == pytest.approx(metrics["cumulative_cost"])


def test_an_unreachable_chosen_pose_falls_back_to_the_next_candidate(tmp_path):
    loop = ActiveLearningLoop(tiny(iterations=1), tmp_path / "f")
    real_choose = loop.policy.choose
    chosen = {}

    def unreachable_first(*args, **kwargs):
        action = real_choose(*args, **kwargs)
        far = action.T_obj_cam.copy()
        far[:3, 3] *= 6.0  # 6x further out than any arm reaches
        chosen["reachable"] = action.T_obj_cam
        action.alternatives_obj = np.concatenate([action.T_obj_cam[None], action.alternatives_obj])
        action.T_obj_cam = far
        return action

    loop.policy.choose = unreachable_first
    try:
        loop.start()
        rec = loop.step()
    finally:
        loop.close()
    assert rec["fallbacks"] == 1
    view = loop.dataset.views[loop.cfg.initial_views]  # the iteration's first image
    rot, pos = geo.pose_error(view.T_obj_cam, chosen["reachable"])
    assert pos < 0.01 and rot < 3.0  # taken at the next candidate (within the IK tolerance)


def test_the_flip_branch_frame_is_the_pose_the_executed_flip_reaches():
    from actnerf_lite.active.planning import RobotState, next_action
    from actnerf_lite.configs import PlannerConfig
    from actnerf_lite.nerf.training import fit_object
    from actnerf_lite.robot.flip import default_grasp, intended_flip_pose
    from actnerf_lite.robot.truth import Truth
    from actnerf_lite.robot.workcell import Workcell

    fit = fit_object("cheezit", view_set="top", n_views=10, image_size=32, members=3, steps=60,
                     n_validation=1, progress=False)
    wc = Workcell("cheezit", seed=2, image_size=32)
    try:
        wc.reset(yaw_deg=6.0)
        grasp = default_grasp(wc.obj, wc.believed_object_pose)
        T_after = intended_flip_pose(grasp, wc.believed_object_pose, wc.obj, wc.layout)
        state = RobotState.from_workcell(wc, flip_pose=T_after)
        action = next_action(fit.ensemble, state, wc.intr, PlannerConfig(allow_flip=True, flip_cost=0.0),
                             dataset=fit.dataset)
        assert action.kind == "flip"  # the bottom was never seen: the flip branch wins at no cost
        np.testing.assert_allclose(action.T_world_obj_after, T_after, atol=1e-9)
        np.testing.assert_allclose(action.T_world_cam, T_after @ action.T_obj_cam, atol=1e-6)
        res = wc.flip(grasp)
        assert res.ok, res.reason
        rot, pos = geo.pose_error(T_after, Truth(wc).object_pose())  # the simulator's answer
        assert rot < 4.0 and pos < 0.01
    finally:
        wc.close()


def test_a_real_flip_of_the_grasp_the_model_scored(tmp_path, monkeypatch):
    """No stand-in grasp check: the grasp is scored on the fitted model (the Rubik's cube, 5.7 cm,
    fits the hand), passes the threshold, and the random policy flips it at the first offer."""
    from actnerf_lite.robot.workcell import Workcell

    flipped, real_flip = [], Workcell.flip

    def recording_flip(self, grasp=None):  # the workcell's own flip, noting the grasp it was given
        flipped.append(grasp)
        return real_flip(self, grasp)

    monkeypatch.setattr(Workcell, "flip", recording_flip)
    loop = ActiveLearningLoop(tiny(policy="random", flip=True, iterations=1), tmp_path / "f")
    try:
        loop.start()
        rec = loop.step()
        T_true = loop.truth.object_pose()
    finally:
        loop.close()
    grasp = rec["grasp"]
    assert grasp["flip_possible"] and grasp["score"] >= grasp["threshold"], grasp
    assert rec["kind"] == "flip" and rec["flip"]["executed"], rec["flip"]
    assert rec["flips_done"] == 1 == loop.state.flips_done
    assert len(flipped) == 1 and flipped[0] is not None  # the model's grasp, not the workcell's default
    assert T_true[2, 2] < -0.9  # the simulator's truth: turned over


def _always_the_default_grasp(wc, learner, config):
    """A grasp check that always offers the flip of the workcell's default grasp."""
    from actnerf_lite.robot.flip import default_grasp, intended_flip_pose

    grasp = default_grasp(wc.obj, wc.believed_object_pose)
    pose = intended_flip_pose(grasp, wc.believed_object_pose, wc.obj, wc.layout)
    return grasp, pose, {"flip_possible": True, "score": float("nan"), "threshold": float("nan")}


def test_the_underside_is_learned_after_a_flip(tmp_path, monkeypatch):
    monkeypatch.setattr(reorientation, "grasp_check", _always_the_default_grasp)
    # the Cheez-It box at 48 px: big enough in the image for a 5 degree turn to show
    cfg = tiny(object="cheezit", policy="random", flip=True, iterations=3, eval_every=1, image_size=48,
               initial_steps=100, steps_per_iteration=20)
    run(cfg, tmp_path / "u")
    records = RunFolder(tmp_path / "u").records()
    flip = records[1]["flip"]  # random flips at the first offer
    assert records[1]["kind"] == "flip" and flip["executed"] and flip["ok"], flip
    assert flip["true_rot_err_deg"] < 5.0 and flip["true_pos_err_m"] < 0.01  # re-acquired
    before = records[0]["psnr"]["psnr_unexposed"]
    after = records[-1]["psnr"]["psnr_unexposed"]
    assert after > before + 1.0, (before, after)
    # the views after the flip form pose group 1, all stored through the one re-acquired pose,
    # and the model carries that group's trained correction
    rows = [json.loads(line) for line in (tmp_path / "u" / "captures" / "captures.jsonl").read_text().splitlines()]
    assert [r["group"] for r in rows] == [int(r["iteration"] >= 1) for r in rows]
    stored = [np.asarray(r["T_world_cam"]) @ geo.invert(np.asarray(r["T_obj_cam"])) for r in rows if r["group"]]
    assert len(stored) >= 2 and all(np.allclose(B, stored[0], atol=1e-4) for B in stored)
    from actnerf_lite.nerf.ensemble import NerfEnsemble

    C = NerfEnsemble.load(tmp_path / "u" / "model.pt").pose_corrections.numpy()
    assert C.shape == (2, 4, 4) and not np.allclose(C[1], np.eye(4), atol=1e-5)


def test_the_flip_waits_until_the_model_has_enough_views_to_reacquire_the_pose(tmp_path, monkeypatch):
    monkeypatch.setattr(reorientation, "grasp_check", _always_the_default_grasp)
    # random flips at the first offer; 5 initial views and 2 per iteration reach 9 at iteration 3
    run(tiny(flip=True, iterations=3, min_views_before_flip=9), tmp_path / "w")
    records = RunFolder(tmp_path / "w").records()
    assert [r["kind"] for r in records[1:]] == ["move", "move", "flip"]
    assert [r["grasp"].get("waiting_for_views", False) for r in records[1:]] == [True, True, False]
    assert records[2]["views"] == 9 and records[3]["flip"]["executed"]
    assert default_run_dir(tiny(flip=True, min_views_before_flip=9), tmp_path).name == "rubiks_random_flip_s0_minviews9"


def test_a_run_of_an_earlier_version_resumes_without_the_settings_added_since(tmp_path):
    ActiveLearningLoop(tiny(flip=True, min_views_before_flip=9), tmp_path / "old").close()
    path = tmp_path / "old" / "config.json"
    saved = json.loads(path.read_text())
    del saved["loop"]["refine_pose"], saved["loop"]["min_views_before_flip"]  # an earlier version's folder
    path.write_text(json.dumps(saved))
    loop = ActiveLearningLoop(out=tmp_path / "old", resume=True)
    try:
        assert loop.cfg.refine_pose is False and loop.cfg.min_views_before_flip == 0
    finally:
        loop.close()


def test_a_folder_that_holds_a_run_with_other_settings_is_refused_and_kept(tmp_path):
    ActiveLearningLoop(tiny(), tmp_path / "r").close()
    before = (tmp_path / "r" / "config.json").read_text()
    with pytest.raises(ValueError, match="iterations 2 there, 3 asked.*move it away"):
        ensure_run(tiny(iterations=3), tmp_path / "r")
    threads = tiny().threads
    with pytest.raises(ValueError, match="threads"):  # another count sums in another order
        ensure_run(tiny(threads=2 if threads != 2 else 1), tmp_path / "r")
    assert (tmp_path / "r" / "config.json").read_text() == before


def test_an_ablation_without_pose_refinement_has_its_own_folder(tmp_path):
    cfg = tiny(flip=True, refine_pose=False)
    assert default_run_dir(cfg, tmp_path).name == "rubiks_random_flip_s0_norefine"
    assert default_run_dir(replace(cfg, flip=False), tmp_path).name == "rubiks_random_s0"


def test_the_run_command_reports_a_line_per_iteration_and_json(tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "actnerf_lite", "run", "--object", "rubiks", "--policy", "random", "--no-flip",
           "--iterations", "1", "--masks", "sim", "--out", str(out), "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    final = json.loads(p.stdout.strip().splitlines()[-1])
    assert final["iterations"] == 1 and set(final["seconds"]) >= {"train", "decide", "move_capture", "evaluate"}
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("it ")]
    assert len(lines) == 2 and "PSNR" in lines[-1]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "--resume" in again.stderr and "Traceback" not in again.stderr
    bad = subprocess.run(cmd[:4] + ["--object", "teapot"], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "unknown object" in bad.stderr


def test_activenerf_gets_the_protocols_external_flip_with_the_true_pose(tmp_path):
    from actnerf_lite.configs import PlannerConfig

    cfg = tiny(policy="activenerf", flip=True, iterations=2)
    loop = ActiveLearningLoop(cfg, tmp_path / "r")
    try:
        loop.start()
        rec = loop.step()  # the middle of min(iterations, 20): iteration 1 here
        assert rec["flip"]["external"] and rec["flip"]["executed"]
        T_true = loop.truth.object_pose()
        assert T_true[2, 2] < -0.99  # upside down: its z axis points at the table
        rot, pos = loop.truth.object_pose_error(loop.wc.believed_object_pose)
        assert rot < 0.01 and pos < 1e-5  # the protocol gives ActiveNeRF the true pose
        assert rec["cost"] >= PlannerConfig().flip_cost  # alpha_3, plus the view's move
        assert "grasp" not in rec  # ActiveNeRF cannot grasp: no grasp check
        assert loop.step().get("flip") is None  # one flip only
    finally:
        loop.close()


def test_the_oracle_pose_ablation_believes_the_true_pose_after_the_flip(tmp_path, monkeypatch):
    monkeypatch.setattr(reorientation, "grasp_check", _always_the_default_grasp)
    cfg = tiny(object="cheezit", policy="random", flip=True, iterations=1, oracle_pose=True)
    assert default_run_dir(cfg, tmp_path).name == "cheezit_random_flip_s0_oracle"
    run(cfg, tmp_path / "o")
    rec = RunFolder(tmp_path / "o").records()[1]  # [0] is the start
    flip = rec["flip"]
    assert rec["kind"] == "flip" and flip["executed"] and flip["oracle"], flip
    # no re-acquisition: no recovery (or reference) captures, and the belief is the truth
    assert flip["true_rot_err_deg"] < 1e-6 and flip["true_pos_err_m"] < 1e-9
    assert rec["believed_object_error"]["rot_deg"] < 0.5 and rec["believed_object_error"]["pos_m"] < 0.001
    assert not list((tmp_path / "o" / "captures").glob("*recovery*"))
    assert not list((tmp_path / "o" / "captures").glob("*reference*"))


def test_a_flip_stopped_by_the_guard_withdraws_the_arm_before_the_recovery(tmp_path, monkeypatch):
    """When the touch guard stops the flip's arm (e.g. against the object falling over), the loop
    parks that arm and lets the object settle before it takes the reference of its move checks."""
    from actnerf_lite.robot.arms import Execution
    from actnerf_lite.robot.flip import FlipResult, intended_flip_pose
    from actnerf_lite.robot.workcell import Workcell

    monkeypatch.setattr(reorientation, "grasp_check", _always_the_default_grasp)
    calls = []

    def stopped_flip(self, grasp=None):  # the guard stopped the retreat; nothing else moved
        T_intended = intended_flip_pose(grasp, self.believed_object_pose, self.obj, self.layout)
        return FlipResult(False, "retreat: touched the object while moving", T_intended, "left", 0.1, 0.5,
                          arm_stopped=True)

    monkeypatch.setattr(Workcell, "flip", stopped_flip)
    monkeypatch.setattr(Workcell, "withdraw", lambda self, arm: calls.append(arm) or Execution(True, "ok", 1.0))
    run(tiny(policy="random", flip=True, iterations=1), tmp_path / "w")
    flip = RunFolder(tmp_path / "w").records()[1]["flip"]
    assert calls == ["left"] and flip["withdrawn"] == "ok" and not flip["ok"]


def test_without_segmentation_the_captures_train_whole_and_without_reacquisition_the_intended_pose_is_kept(
        tmp_path, monkeypatch):
    """Fig. 6's ablations: ``masks="none"`` adds every capture whole (every pixel "object", the
    table and the robots included); ``reacquire_pose=False`` believes the pose the flip intended,
    with no recovery captures, so the believed pose stays off the truth by the flip's own error."""
    monkeypatch.setattr(reorientation, "grasp_check", _always_the_default_grasp)
    cfg = tiny(object="cheezit", flip=True, iterations=1, masks="none", reacquire_pose=False, refine_pose=False,
               min_views_before_flip=0)
    assert default_run_dir(cfg, tmp_path).name == "cheezit_random_flip_s0_norefine_noreacquire_unsegmented"
    loop = ActiveLearningLoop(cfg, tmp_path / "a")
    try:
        loop.run()
        views = loop.state.dataset.views
        assert views and all(not v.segmented and v.mask.all() for v in views)
        flip = loop.records[1]["flip"]
        assert flip["executed"] and flip["reacquired"] is False and "recovery_loss" not in flip
        # the belief is the intended pose: its error is the flip's own landing error, not a recovery's
        assert flip["true_rot_err_deg"] > 0.0 or flip["true_pos_err_m"] > 0.0
    finally:
        loop.close()
    rows = (tmp_path / "a" / "captures" / "captures.jsonl").read_text().splitlines()
    tags = [json.loads(line)["tag"] for line in rows]
    assert not any(t.startswith(("recovery", "reference", "retry")) for t in tags), tags


def test_a_run_without_a_flip_is_the_same_run_under_either_protocol(tmp_path):
    """The settings a run cannot feel (the flip's without a flip, ActiveNeRF's for another policy)
    do not make its folder "another run": the paper protocol's table reads the kit's no-flip run."""
    from actnerf_lite.configs import with_protocol

    kit = with_protocol(tiny(iterations=0), "kit")
    first = ensure_run(kit, tmp_path / "r")
    assert ensure_run(with_protocol(kit, "paper"), tmp_path / "r") == first  # read back, not refused
    with pytest.raises(ValueError, match="other settings"):
        ensure_run(replace(kit, seed=5), tmp_path / "r")  # a setting it does feel
    flip_kit = replace(kit, flip=True)
    ensure_run(flip_kit, tmp_path / "f")
    with pytest.raises(ValueError, match="refine_pose"):  # with a flip, the protocols differ
        ensure_run(with_protocol(flip_kit, "paper"), tmp_path / "f")
