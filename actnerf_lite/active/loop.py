"""The active-learning loop of ActNeRF on the dual-Franka workcell (paper IV, protocol of V-A).

One loop serves every policy::

    start:  initial_views captures from seeded, reachable upper-hemisphere poses, taken by the
            arms (Move + Capture), segmented, added through the believed object pose; fit.
    each iteration:
        grasp check   best_grasp + choose_feasible on the current model -> the grasp a flip
                      would execute and the object pose that flip intends (or no flip; also
                      none while the model holds fewer than min_views_before_flip views, too
                      few to re-acquire the pose from after the flip)
        decide        policy.choose(learner, dataset, robot state) -> Move or Flip
        execute       Flip: flip that grasp, take recovery captures, re-acquire the object's
                      pose (iNeRF, from the intended pose), set the belief; then, as for a Move:
                      views_per_iteration captures, the first at the chosen pose (falling back
                      to the policy's alternatives when it cannot be reached), the others at it
                      perturbed by 7 mm / 3 deg (the authors' protocol)
        learn         segment, add the images through the believed object pose, warm-started
                      training for a fixed number of steps; after a re-acquired flip the new
                      images form pose group 1, whose rigid correction trains with the model
                      and moves the belief (actnerf_lite.nerf.pose_refinement; refine_pose=False
                      keeps the re-acquired pose, as the paper does)
        evaluate      PSNR total / exposed / unexposed every few iterations and at the end

The pose stored with each image is the pose the camera actually reached (forward kinematics of the
measured joints), expressed through the *believed* object pose, so the only pose error in the
training data is the object-pose estimate after a flip, which the pose group's correction
absorbs. The truth is read only for evaluation
columns (believed vs true object pose) and for an evaluation-side check that no move disturbed
the object.

Learners and policies: the policy names its learner (``policy.learner``; default the ensemble,
:mod:`actnerf_lite.active.learners`): ActiveNeRF trains its own model with a variance head. A
policy that cannot grasp has a ``flip_due(iteration)`` instead of the grasp check: the paper's
protocol for ActiveNeRF (V-B), a flip by an external manipulator at a fixed iteration, the robot
given the true resting pose, alpha_3 charged as for the robot's own flip.

The steps live in their own modules: :mod:`~actnerf_lite.active.state` (the run's progress, one
dataclass, checkpointed whole), :mod:`~actnerf_lite.active.capturing` (moves and captures),
:mod:`~actnerf_lite.active.reorientation` (the grasp check, the flips, the pose re-acquisition),
:mod:`~actnerf_lite.active.guard` (the collapse guard), :mod:`~actnerf_lite.active.recorder` (the
run folder's files) and :mod:`~actnerf_lite.active.learners` (which learner a policy trains). A run
writes its folder as it goes (:mod:`actnerf_lite.runfolder`) and resumes from its latest
checkpoint with identical numbers. Budgets are step and iteration counts; ``budget`` stops before
the action whose cost (eq. 8 move cost, alpha_3 per flip) would exceed it.
"""
from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np

from actnerf_lite.active import reorientation
from actnerf_lite.active.capturing import Capturer, ObjectDisturbedError, initial_poses, perturb_pose
from actnerf_lite.active.guard import guard_psnr, train_guarded
from actnerf_lite.active.learners import Learner, build_learner
from actnerf_lite.active.recorder import Recorder, restore
from actnerf_lite.active.state import LoopState
from actnerf_lite.configs import POLICY_NAMES, ActiveNeRFConfig, LoopConfig
from actnerf_lite.nerf.dataset import ViewDataset
from actnerf_lite.runfolder import RunFolder, run_name
from actnerf_lite.seeding import run_streams

__all__ = ["PHASES", "MASKS", "ActiveLearningLoop", "Learner", "ObjectDisturbedError", "check_config", "describe",
           "default_run_dir", "ensure_run", "initial_poses", "perturb_pose", "run", "saved_config"]

#: Where the time of an iteration goes (``seconds`` of every record and of metrics.json).
PHASES: tuple[str, ...] = ("grasp", "decide", "move_capture", "flip_recovery", "train", "evaluate")
MASKS: tuple[str, ...] = ("classical", "sim", "none")


def check_config(cfg: LoopConfig) -> LoopConfig:
    """Validate a loop configuration (clear errors for bad names and counts)."""
    from actnerf_lite.objects import NAMED_OBJECTS

    if cfg.object not in NAMED_OBJECTS and not Path(cfg.object).is_file():
        raise ValueError(f"unknown object {cfg.object!r}: choose one of {', '.join(NAMED_OBJECTS)} "
                         "or give the path of a textured .obj")
    if cfg.policy not in POLICY_NAMES:
        raise ValueError(f"unknown policy {cfg.policy!r}: choose one of {', '.join(POLICY_NAMES)}")
    if cfg.masks not in MASKS:
        raise ValueError(f"unknown masks {cfg.masks!r}: choose 'classical' (the segmenter), 'sim' (the "
                         "simulator's ids) or 'none' (no segmentation)")
    for name in ("iterations", "initial_views", "views_per_iteration", "image_size", "members",
                 "initial_steps", "steps_per_iteration", "n_validation", "recovery_views"):
        value, least = getattr(cfg, name), 0 if name == "iterations" else 1
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < least:
            what = "an integer >= 0 (0: only the start)" if least == 0 else "an integer >= 1"
            raise ValueError(f"{name} must be {what}, got {value!r}")
    if cfg.object_size is not None and not (isinstance(cfg.object_size, (int, float, np.number))
                                            and np.isfinite(cfg.object_size) and cfg.object_size > 0):
        raise ValueError(f"object_size must be a positive number of metres (largest extent), got {cfg.object_size!r}")
    if cfg.up_axis not in ("z", "y"):
        raise ValueError(f"up_axis must be 'z' or 'y' (the mesh file's up direction), got {cfg.up_axis!r}")
    if not isinstance(cfg.min_views_before_flip, (int, np.integer)) or cfg.min_views_before_flip < 0:
        raise ValueError("min_views_before_flip must be an integer >= 0 (0: flip as soon as a grasp passes), "
                         f"got {cfg.min_views_before_flip!r}")
    if cfg.eval_every < 0:
        raise ValueError(f"eval_every must be >= 0 (0: only at the start and the end), got {cfg.eval_every}")
    if cfg.budget is not None and not (np.isfinite(cfg.budget) and cfg.budget > 0):
        raise ValueError(f"budget must be a positive number, got {cfg.budget}")
    if not cfg.planner.allow_flip:
        raise ValueError("a loop's flips are switched by LoopConfig.flip: leave planner.allow_flip True "
                         "(flip=False for a run without flips)")
    return cfg


#: settings a run folder written before they existed was run with (what its resume continues with)
LEGACY_DEFAULTS: dict[str, Any] = {"refine_pose": False, "min_views_before_flip": 0}


def saved_config(folder: RunFolder) -> LoopConfig:
    """The configuration a run folder was started with; settings added to the kit since then take
    the value that folder ran with (:data:`LEGACY_DEFAULTS`), and a folder written before the
    stages' settings were nested has its ``measure`` read as ``planner.measure``."""
    saved = {**LEGACY_DEFAULTS, **folder.read_config()["loop"]}
    if "measure" in saved:
        saved["planner"] = {**saved.get("planner", {}), "measure": saved.pop("measure")}
    known = {f.name for f in fields(LoopConfig)}
    return LoopConfig.from_dict({k: v for k, v in saved.items() if k in known})


def default_run_dir(cfg: LoopConfig, root: str | Path = "runs") -> Path:
    """``runs/<object>_<policy>[_flip]_s<seed>``, with ``_<measure>`` after the policy for a
    measure other than RGB variance, ``_b<budget>`` at the end for a budgeted run, ``_oracle``
    for one that is given the true pose after its flip, ``_norefine`` for one that keeps its
    re-acquired pose without refining it and ``_minviews<N>`` for a flip gate other than the
    default ``min_views_before_flip`` (neither for ActiveNeRF, whose external flip is given the
    true pose at its own iteration), ``_ownloss`` for ActiveNeRF on its own loss rather than the
    default stable one, ``_noreacquire`` for a robot's flip believed at its intended pose and
    ``_unsegmented`` for captures trained without segmentation. The ``paper`` protocol's ours with
    flip is ``..._flip_s<seed>_norefine_minviews0`` (:func:`actnerf_lite.configs.with_protocol`);
    runs without a flip are the same in both protocols."""
    name = Path(cfg.object).stem if Path(cfg.object).suffix else cfg.object
    measure = cfg.planner.measure
    policy = cfg.policy if measure == "rgb" else f"{cfg.policy}_{measure}"
    folder = run_name(name, policy, cfg.flip, cfg.seed)
    if cfg.budget is not None:
        folder += f"_b{cfg.budget:g}"
    if cfg.oracle_pose:
        folder += "_oracle"
    robot_flips = cfg.flip and cfg.policy != "activenerf"
    if robot_flips and not cfg.refine_pose and not cfg.oracle_pose:
        folder += "_norefine"
    if robot_flips and cfg.min_views_before_flip != LoopConfig().min_views_before_flip:
        folder += f"_minviews{cfg.min_views_before_flip}"
    if robot_flips and not cfg.reacquire_pose and not cfg.oracle_pose:
        folder += "_noreacquire"
    if cfg.masks == "none":
        folder += "_unsegmented"
    if cfg.policy == "activenerf" and cfg.activenerf.loss != ActiveNeRFConfig().loss:
        folder += f"_{'own' if cfg.activenerf.loss == 'activenerf' else cfg.activenerf.loss}loss"
    return Path(root) / folder


class ActiveLearningLoop:
    """One active-learning run on the workcell (see the module docstring): it sequences the steps.

    Args:
        config: the run's settings (:class:`~actnerf_lite.configs.LoopConfig`).
        out: the run folder (default ``runs/<object>_<policy>[_flip]_s<seed>``); an existing run
            there is refused unless ``resume`` (nothing saved is ever overwritten by a new run).
        resume: continue the run in ``out`` from its latest checkpoint (its config.json wins).
        progress: report each iteration through ``on_iteration`` / the training bars.
        on_iteration: called with each finished iteration's record (for progress lines).
    """

    def __init__(self, config: LoopConfig | None = None, out: str | Path | None = None, resume: bool = False,
                 progress: bool = False, on_iteration: Callable[[dict], None] | None = None) -> None:
        if resume:
            if out is None:
                raise ValueError("resume needs the run folder (--out DIR)")
            config = saved_config(RunFolder(out))
        self.cfg = check_config(config or LoopConfig())
        self.folder = RunFolder(out if out is not None else default_run_dir(self.cfg))
        self.progress = progress
        self.on_iteration = on_iteration
        if not resume and (self.folder.config_path.exists() or self.folder.records()):
            raise FileExistsError(f"{self.folder.path} already holds a run: continue it with --resume, or give "
                                  "another --out (nothing there was changed)")
        streams = self._build()
        restored = restore(self.folder, self.learner, self.wc, self._view_intr()) \
            if resume and not self.folder.finished else None
        self.state = restored or LoopState(ViewDataset(), streams.rng("views"), streams.rng("policy"),
                                           self.truth.object_pose(), seconds={p: 0.0 for p in PHASES})
        self.recorder = Recorder(self.folder, self.state, self.wc)
        self.wc.on_step = self.recorder.on_step
        self.capturer = Capturer(self.cfg, self.wc, self.truth, self.learner, self.state, self.recorder)
        self.reorientation = reorientation.Reorientation(self.cfg, self.wc, self.truth, self.learner, self.state,
                                                         self.recorder, self.capturer, streams.int_seed("recovery"))
        if restored is not None:
            self.recorder.resumed()
        elif not (resume and self.folder.finished):
            self.folder.create({"loop": asdict(self.cfg), "kit_version": _kit_version()})
            self.recorder.trim_captures()  # a run killed before its first checkpoint starts over

    def _build(self):
        """The object, the workcell and its truth, the policy and its learner, the validation views."""
        from actnerf_lite.active.policies import policy_class
        from actnerf_lite.objects import load_object
        from actnerf_lite.objects.views import loop_validation
        from actnerf_lite.robot.truth import Truth
        from actnerf_lite.robot.workcell import Workcell

        cfg = self.cfg
        self.obj = load_object(cfg.object, cfg.object_size, cfg.up_axis)
        streams = run_streams(cfg.seed)  # every random stream of the run, from one SeedSequence
        self.wc = Workcell(obj=self.obj, seed=cfg.seed, image_size=cfg.image_size, pose_noise=cfg.pose_noise,
                           rng=streams.rng("workcell"))
        self.truth = Truth(self.wc)  # evaluation only
        self.intr = self.wc.intr
        self.policy = policy_class(cfg.policy).for_loop(cfg)
        self.learner = build_learner(self.policy, cfg, self.obj.box_half_size, streams.int_seed("learner"))
        self.validation = loop_validation(self.obj, self._view_intr(), cfg.n_validation, cfg.min_shell_radius,
                                          cfg.planner.shell)
        self._it_seconds = {p: 0.0 for p in PHASES}
        return streams

    def _view_intr(self):
        from actnerf_lite.cameras import Intrinsics

        return Intrinsics(self.cfg.image_size, self.cfg.image_size, self.intr.fovy_deg)

    # ------------------------------------------------------------------ public
    @property
    def iteration(self) -> int:
        """The last finished iteration (0: the start; -1: none yet)."""
        return self.state.iteration

    @property
    def records(self) -> list[dict]:
        """The finished iterations' records."""
        return self.state.records

    @property
    def dataset(self):
        """The training views."""
        return self.state.dataset

    @property
    def done(self) -> bool:
        return bool(self.state.stop_reason) or self.state.iteration >= self.cfg.iterations

    def run(self) -> dict:
        """Run (or continue) to the end; write metrics.json, curves.png and replay.html; return
        the final metrics (a finished run's saved ones)."""
        from actnerf_lite.config import torch_threads

        if self.folder.finished:
            return json.loads(self.folder.metrics_path.read_text())
        with torch_threads(self.cfg.threads):
            if self.state.iteration < 0:
                self.start()
            while not self.done:
                self.step()
            return self.finish()

    def start(self) -> dict:
        """Iteration 0: the initial captures and the first fit."""
        self._begin_iteration()
        rec0: dict[str, Any] = {"iteration": 0, "kind": "start"}
        with self._phase("move_capture"):
            self.capturer.initial_views(rec0)
        self._train(self.cfg.initial_steps)
        self.state.guard_views = np.arange(len(self.state.dataset))  # the collapse guard's fixed subset
        rec0["views"] = len(self.state.dataset)
        rec0["guard"] = {"psnr": guard_psnr(self.learner, self.state)}
        return self._end_iteration(rec0, evaluate=True)

    def step(self) -> dict:
        """One iteration: grasp check, decision, execution, training, evaluation."""
        from actnerf_lite.active.planning import move_cost, within_budget

        cfg, s = self.cfg, self.state
        k = s.iteration + 1
        self._begin_iteration()
        rec: dict[str, Any] = {"iteration": k}
        grasp, flip_pose = self._flip_offer(k, rec)
        action = self._decide(flip_pose, rec)
        planned = float(action.Gamma)
        if not within_budget(s.cost, planned, cfg.budget):
            s.stop_reason = "budget"
            self._it_seconds = {p: 0.0 for p in PHASES}
            return {"iteration": k, "stopped": "budget", "planned_cost": planned, "cumulative_cost": s.cost}
        cams_before = {a: self.wc.camera_pose(a) for a in ("left", "right")}
        views_before = len(s.dataset)
        if action.kind == "flip":
            with self._phase("flip_recovery"):
                rec["flip"] = self.reorientation.robot_flip(grasp)
            if not rec["flip"]["executed"]:  # nothing moved: decide again without the flip
                action = self._decide(None, rec)
            if s.stop_reason:  # no trusted pose after the flip: nothing is fused through it
                rec["views"] = len(s.dataset)
                rec["stopped"] = s.stop_reason
                rec["cost"] = cfg.planner.flip_cost
                s.cost += rec["cost"]
                rec["cumulative_cost"] = s.cost
                return self._end_iteration(rec, evaluate=True)
        flipped = action.kind == "flip" and rec["flip"]["executed"]
        with self._phase("move_capture"):
            reached = self.capturer.take_views(k, action, self.wc.believed_object_pose, rec)
        rec["cost"] = (cfg.planner.flip_cost if flipped else 0.0) + (
            float(move_cost(cams_before[reached[0]], reached[1])) if reached is not None else 0.0)
        s.cost += rec["cost"]
        rec["cost"] += rec.get("flip", {}).get("cost", 0.0)  # an external flip's, already spent
        rec["cumulative_cost"] = s.cost
        train_guarded(self._train, self.learner, self.wc, s, self.recorder, cfg.steps_per_iteration,
                      views_before, rec)
        rec["views"] = len(s.dataset)
        evaluate = k == cfg.iterations or (cfg.eval_every > 0 and k % cfg.eval_every == 0)
        return self._end_iteration(rec, evaluate=evaluate)

    def finish(self) -> dict:
        """Final evaluation (PSNR split and F-score), metrics.json, curves.png, replay.html."""
        from actnerf_lite.nerf.metrics import density_mesh, fscore

        s = self.state
        with self._phase("evaluate"):
            quality = self._psnr()
            mesh = density_mesh(self.learner)
            f = fscore(mesh, self.obj.mesh)
        metrics = {
            "object": self.obj.name, "policy": self.cfg.policy, "flip": self.cfg.flip, "seed": self.cfg.seed,
            "iterations": s.iteration, "stopped": s.stop_reason or "iterations",
            "views": len(s.dataset), **quality, **{k: f[k] for k in ("fscore", "precision", "recall", "chamfer_mm")},
            "cumulative_cost": s.cost, "flips": s.flips_done,
            "believed_object_error": self._belief_error(),
            "seconds": dict(s.seconds), "seconds_total": float(sum(s.seconds.values())),
            "load_average": os.getloadavg()[0],
        }
        self.recorder.finish(self.learner, metrics, mesh, self._title())
        return metrics

    def close(self) -> None:
        """Release the renderer."""
        self.wc.close()

    # ------------------------------------------------------------------ the steps
    def _flip_offer(self, k: int, rec: dict) -> tuple[Any, np.ndarray | None]:
        """Before the decision, while a flip is left: ActiveNeRF's external flip when it is due,
        else the grasp check (the grasp a flip would execute and the pose it intends, withheld
        while the model holds fewer than ``min_views_before_flip`` views)."""
        cfg, s = self.cfg, self.state
        if not (cfg.flip and s.flips_done < cfg.max_flips):
            return None, None
        external = getattr(self.policy, "flip_due", None)  # a policy that cannot grasp (ActiveNeRF)
        if external is not None:
            if external(k):
                with self._phase("flip_recovery"):
                    rec["flip"] = self.reorientation.external_flip()
                s.cost += rec["flip"]["cost"]  # spent before the view's budget check
            return None, None
        with self._phase("grasp"):
            grasp, flip_pose, rec["grasp"] = reorientation.grasp_check(self.wc, self.learner, cfg.grasp)
        if flip_pose is not None and len(s.dataset) < cfg.min_views_before_flip:
            rec["grasp"]["waiting_for_views"] = True  # graspable, but too few views to re-acquire the pose
            return None, None
        return grasp, flip_pose

    def _decide(self, flip_pose: np.ndarray | None, rec: dict):
        """The policy's action for the robot's state (a flip only when ``flip_pose`` is offered)."""
        from actnerf_lite.active.planning import RobotState

        with self._phase("decide"):
            state = RobotState.from_workcell(self.wc, flip_pose=flip_pose, floor=self.cfg.masks == "none")
            action = self.policy.choose(self.learner, self.state.dataset, state, self.intr, self.state.policy_rng)
        rec.update(_action_columns(action))
        return action

    def _train(self, steps: int) -> None:
        """Train; after a re-acquired flip, move the belief by the trained correction of its group."""
        from actnerf_lite.nerf.pose_refinement import corrected_object_pose

        s = self.state
        with self._phase("train"):
            self.learner.fit(s.dataset, steps=steps, progress=False)
        if s.pose_group > 0 and self.learner.pose_corrections.groups >= s.pose_group:
            C = self.learner.pose_corrections.numpy()[s.pose_group]
            self.wc.set_believed_object_pose(corrected_object_pose(s.group_pose, C))

    def _psnr(self) -> dict:
        from actnerf_lite.nerf.metrics import evaluate_psnr

        return evaluate_psnr(self.learner, self.validation)

    def _belief_error(self) -> dict:
        rot, pos = self.truth.object_pose_error(self.wc.believed_object_pose)
        return {"rot_deg": rot, "pos_m": pos}

    def _title(self) -> str:
        return f"{self.obj.name}, {self.cfg.policy}{' with flip' if self.cfg.flip else ''}, seed {self.cfg.seed}"

    # ------------------------------------------------------------------ bookkeeping
    @contextmanager
    def _phase(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            self._it_seconds[name] += dt
            self.state.seconds[name] += dt

    def _begin_iteration(self) -> None:
        self._it_seconds = {p: 0.0 for p in PHASES}

    def _end_iteration(self, rec: dict, evaluate: bool) -> dict:
        s = self.state
        if evaluate:
            with self._phase("evaluate"):
                rec["psnr"] = self._psnr()
        rec["train_steps"] = int(self.learner.total_steps)
        rec["flips_done"] = s.flips_done
        rec["believed_object_error"] = self._belief_error()
        rec["seconds"] = {p: round(v, 3) for p, v in self._it_seconds.items()}
        s.iteration = rec["iteration"]
        s.records.append(rec)
        self.recorder.checkpoint(self.learner)
        self.recorder.record(rec)
        if self.on_iteration is not None:
            self.on_iteration(rec)
        return rec


# ---------------------------------------------------------------------------------- helpers
def _finite(value) -> bool:
    return value is not None and bool(np.isfinite(value))


def describe(rec: dict, total: int) -> str:
    """One line about a finished iteration (what ``run`` prints per iteration): the action and
    arm; for a policy that scores views (ours), the chosen view's normalised uncertainty ``U`` and
    loss ``L = lambda Gamma - U`` (eq. 6-8; a baseline has neither, and none is printed); the
    cumulative cost; the grasp check's best score ``G_s`` (eq. 9) against its threshold, marked
    while the flip waits for views; the flip's outcome; the PSNR at evaluation iterations."""
    k = rec["iteration"]
    head = f"it {k:2d}/{total}"
    if rec.get("kind") == "start":
        body = f"start: {rec['views']} views"
    else:
        kind = rec.get("kind", "?")
        body = f"{kind:4s} {rec.get('arm', ''):5s}"
        if _finite(rec.get("U")):
            body += f" U {rec['U']:6.3f}"
        if _finite(rec.get("L")):
            body += f" L {rec['L']:6.3f}"
        body += f" cost {rec.get('cumulative_cost', 0.0):5.2f}"
        if "grasp" in rec:
            g = rec["grasp"]
            if _finite(g.get("score")):
                body += f"  G_s {g['score']:4.0f} {'>=' if g.get('flip_possible') else '< '} {g['threshold']:.0f}"
                if g.get("waiting_for_views"):
                    body += " (too few views to flip)"
            else:
                body += "  G_s -"
        if "flip" in rec:
            f = rec["flip"]
            body += f"  flip {'ok' if f.get('ok') else 'FAILED'}"
            if "true_rot_err_deg" in f:
                body += f" (pose error {f['true_rot_err_deg']:.2f} deg / {1000 * f['true_pos_err_m']:.1f} mm)"
            if "pose_action" in f:
                body += f" [{f['pose_action']}]"
    if rec.get("set_aside"):
        reasons = sorted({a["reason"] for a in rec["set_aside"]})
        body += f"  set aside {len(rec['set_aside'])} ({', '.join(reasons)})"
    if rec.get("stopped"):
        body += f"  STOPPED: {rec['stopped']}"
    if "psnr" in rec:
        q = rec["psnr"]
        body += f"  PSNR {q['psnr']:5.2f} dB (exposed {q['psnr_exposed']:5.2f}, unexposed {q['psnr_unexposed']:5.2f})"
    return f"{head} {body}  {sum(rec['seconds'].values()):5.1f} s"


def _action_columns(action) -> dict:
    T_obj, T_world = action.T_obj_cam, action.T_world_cam
    return {"kind": action.kind, "arm": action.arm, "U": float(action.U), "Gamma": float(action.Gamma),
            "L": float(action.L), "below_centre": bool(T_obj[2, 3] < 0.0),
            "camera_obj": np.round(T_obj, 5), "camera_world": np.round(T_world, 5)}


def _kit_version() -> str:
    from actnerf_lite import __version__

    return __version__


def run(config: LoopConfig | None = None, out: str | Path | None = None, resume: bool = False,
        progress: bool = False, on_iteration: Callable[[dict], None] | None = None) -> dict:
    """Run one active-learning episode to the end (or continue one with ``resume``) and return its
    final metrics; see :class:`ActiveLearningLoop`."""
    loop = ActiveLearningLoop(config, out, resume, progress, on_iteration)
    try:
        return loop.run()
    finally:
        loop.close()


def inert_settings(cfg: LoopConfig) -> set[str]:
    """The settings that cannot change this run's records: the flip's settings in a run without a
    flip, ActiveNeRF's in a run of another policy. Two protocols' runs without a flip are thus the
    same run. The torch threads are not among them: another count sums floats in another order, so
    a run is continued only with the count it was started with."""
    inert: set[str] = set()
    if not cfg.flip:
        inert |= {"refine_pose", "min_views_before_flip", "reacquire_pose"}
    if cfg.policy != "activenerf":
        inert.add("activenerf")
    return inert


def ensure_run(config: LoopConfig | None = None, out: str | Path | None = None, progress: bool = False,
               on_iteration: Callable[[dict], None] | None = None) -> dict:
    """The metrics of the run ``config`` in ``out``: read when it is finished, continued when it
    was interrupted, run from the start when the folder holds none (what notebooks and sweeps
    call: a finished run is never done twice)."""
    cfg = check_config(config or LoopConfig())
    folder = RunFolder(out if out is not None else default_run_dir(cfg))
    if folder.config_path.exists():
        saved = asdict(saved_config(folder))
        inert = inert_settings(cfg)
        differ = [f"{k} {saved[k]!r} there, {v!r} asked" for k, v in asdict(cfg).items()
                  if k not in inert and saved[k] != v]
        if differ:
            raise ValueError(f"{folder.path} holds a run with other settings ({'; '.join(differ)}): move it "
                             "away (nothing in it was changed) or give another --out")
    if folder.finished:
        return json.loads(folder.metrics_path.read_text())
    return run(cfg, folder.path, resume=folder.config_path.exists(), progress=progress, on_iteration=on_iteration)
