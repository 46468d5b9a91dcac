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

Learners and policies: the policy names its learner (``policy.learner``; default the ensemble):
ActiveNeRF trains its own model with a variance head. A policy that cannot grasp has a
``flip_due(iteration)`` instead of the grasp check: the paper's protocol for ActiveNeRF (V-B), a
flip by an external manipulator at a fixed iteration, the robot given the true resting pose,
alpha_3 charged as for the robot's own flip.

A run writes its folder as it goes (:mod:`actnerf_lite.runfolder`) and resumes from its latest
checkpoint with identical numbers. Budgets are step and iteration counts; ``budget`` stops before
the action whose cost (eq. 8 move cost, alpha_3 per flip) would exceed it.
"""
from __future__ import annotations

import json
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, fields, replace
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.configs import POLICY_NAMES, LoopConfig
from actnerf_lite.runfolder import RunFolder, append_jsonl, read_jsonl, run_name, write_json, write_jsonl
from actnerf_lite.seeding import run_streams

#: Where the time of an iteration goes (``seconds`` of every record and of metrics.json).
PHASES: tuple[str, ...] = ("grasp", "decide", "move_capture", "flip_recovery", "train", "evaluate")
MASKS: tuple[str, ...] = ("classical", "sim")
#: Evaluation-side tolerance of the "no move disturbs the object" check.
DISTURB_TOL_M = 0.001
DISTURB_TOL_DEG = 0.5
#: A recovery is trusted when its image loss is at most this multiple of the loss of the same
#: views of the object at its known pose before the flip.
RECOVERY_TRUST_RATIO = 3.0
#: The collapse guard rolls an iteration back when the PSNR of its guard views (the start's training
#: views) falls by more than this after training on the iteration's captures ...
GUARD_DROP_DB = 1.5
#: ... a PSNR with this ceiling, -10 log10(MSE + 10^(-ceiling/10)): a model reproduces its own views
#: at 33-37 dB at full size, and new views move that by 3 dB (MSE x 2) without anything going wrong;
#: a collapse (the object carved away) takes it from the low 20s to the low teens.
GUARD_CEILING_DB = 25.0
#: How many poses (the chosen one, then alternatives) a capture tries before giving up.
MAX_POSE_TRIES = 8
#: The replay records the workcell's joint positions every this many simulated seconds.
REPLAY_DT = 0.2


class Learner(Protocol):
    """What the loop trains, evaluates and hands to the policy (e.g. a ``NerfEnsemble``)."""

    half_size: float
    total_steps: int

    def fit(self, dataset, steps: int | None = None, seconds: float | None = None, progress: bool = True): ...

    def render(self, poses, intr, n_samples: int | None = None, with_weights: bool = False): ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class ObjectDisturbedError(RuntimeError):
    """A move changed the object's true pose: a fault of the motion checks, not of the learner."""


def check_config(cfg: LoopConfig) -> LoopConfig:
    """Validate a loop configuration (clear errors for bad names and counts)."""
    from actnerf_lite.objects import OBJECT_NAMES

    if cfg.object not in OBJECT_NAMES and not Path(cfg.object).is_file():
        raise ValueError(f"unknown object {cfg.object!r}: choose one of {', '.join(OBJECT_NAMES)} "
                         "or give the path of a textured .obj")
    if cfg.policy not in POLICY_NAMES:
        raise ValueError(f"unknown policy {cfg.policy!r}: choose one of {', '.join(POLICY_NAMES)}")
    if cfg.masks not in MASKS:
        raise ValueError(f"unknown masks {cfg.masks!r}: choose 'classical' (the segmenter) or 'sim'")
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
    return cfg


#: settings a run folder written before they existed was run with (what its resume continues with)
LEGACY_DEFAULTS: dict[str, Any] = {"refine_pose": False, "min_views_before_flip": 0}


def saved_config(folder: RunFolder) -> LoopConfig:
    """The configuration a run folder was started with; settings added to the kit since then take
    the value that folder ran with (:data:`LEGACY_DEFAULTS`)."""
    saved = {**LEGACY_DEFAULTS, **folder.read_config()["loop"]}
    known = {f.name for f in fields(LoopConfig)}
    return LoopConfig(**{k: v for k, v in saved.items() if k in known})


def default_run_dir(cfg: LoopConfig, root: str | Path = "runs") -> Path:
    """``runs/<object>_<policy>[_flip]_s<seed>``, with ``_<measure>`` after the policy for a
    measure other than RGB variance, ``_b<budget>`` at the end for a budgeted run, ``_oracle``
    for one that is given the true pose after its flip, ``_norefine`` for one that keeps its
    re-acquired pose without refining it and ``_minviews<N>`` for a flip gate other than the
    default ``min_views_before_flip``."""
    name = Path(cfg.object).stem if Path(cfg.object).suffix else cfg.object
    policy = cfg.policy if cfg.measure == "rgb" else f"{cfg.policy}_{cfg.measure}"
    folder = run_name(name, policy, cfg.flip, cfg.seed)
    if cfg.budget is not None:
        folder += f"_b{cfg.budget:g}"
    if cfg.oracle_pose:
        folder += "_oracle"
    if cfg.flip and not cfg.refine_pose and not cfg.oracle_pose:
        folder += "_norefine"
    if cfg.flip and cfg.min_views_before_flip != LoopConfig().min_views_before_flip:
        folder += f"_minviews{cfg.min_views_before_flip}"
    return Path(root) / folder


def perturb_pose(T: np.ndarray, rng: np.random.Generator, sigma_pos_m: float, sigma_rot_deg: float) -> np.ndarray:
    """A camera pose perturbed by N(0, sigma_pos) per world axis and N(0, sigma_rot) per Euler
    axis of the camera (the authors' extra views around a chosen pose)."""
    from scipy.spatial.transform import Rotation

    out = np.array(T, float)
    out[:3, :3] = out[:3, :3] @ Rotation.from_euler("xyz", rng.normal(0.0, sigma_rot_deg, 3), degrees=True).as_matrix()
    out[:3, 3] += rng.normal(0.0, sigma_pos_m, 3)
    return out


def initial_poses(center: np.ndarray, radius: float, n: int, rng: np.random.Generator,
                  elevation_deg: tuple[float, float] = (25.0, 65.0), n_draw: int = 64) -> np.ndarray:
    """``n_draw`` seeded upper-hemisphere camera poses around ``center`` looking at it, ordered so
    that the first ``n`` are spread in azimuth (evenly spaced sectors, then the rest): the loop
    takes the first ``n`` that the robot reaches. (n_draw, 4, 4)."""
    az0 = rng.uniform(0.0, 2 * np.pi)
    az = az0 + 2 * np.pi * (np.arange(n_draw) % n) / n + rng.uniform(-0.3, 0.3, n_draw)
    el = np.radians(rng.uniform(*elevation_deg, n_draw))
    r = radius * rng.uniform(0.95, 1.05, n_draw)
    eyes = center + r[:, None] * np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    return geo.look_at(eyes, center)


class ActiveLearningLoop:
    """One active-learning run on the workcell (see the module docstring).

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
        self._build()
        self.records: list[dict] = []
        self.iteration = -1  # the last finished iteration (0: the start)
        self.cost = 0.0
        self.flips_done = 0
        # views are stored through the belief of their pose group (0 until a re-acquired flip):
        # the group's trained correction then moves the belief (actnerf_lite.nerf.pose_refinement)
        self.pose_group = 0
        self.group_pose: np.ndarray | None = None  # the belief group pose_group's views are stored through
        self.stop_reason = ""
        self.replay_frames: list[np.ndarray] = []  # workcell qpos after each robot action
        self.replay_labels: list[str] = []
        self._recovery_captures_last: list = []  # the captures the last recovery was judged on
        self._guard_views = np.zeros(0, int)  # the collapse guard's views (the start's), set by start()
        if resume and (self.folder.finished or self._restore()):
            return
        self.folder.create({"loop": asdict(self.cfg), "kit_version": _kit_version()})
        self._trim_captures()  # a run killed before its first checkpoint starts over

    # ------------------------------------------------------------------ set-up
    def _build(self) -> None:
        from actnerf_lite.cameras import Intrinsics
        from actnerf_lite.nerf.dataset import ViewDataset
        from actnerf_lite.nerf.ensemble import NerfEnsemble
        from actnerf_lite.objects import load_object
        from actnerf_lite.objects.views import GroundTruthRenderer, validation_poses
        from actnerf_lite.robot.truth import Truth
        from actnerf_lite.robot.workcell import Workcell

        cfg = self.cfg
        self.obj = load_object(cfg.object, cfg.object_size, cfg.up_axis)
        streams = run_streams(cfg.seed)  # every random stream of the run, from one SeedSequence
        self.wc = Workcell(obj=self.obj, seed=cfg.seed, image_size=cfg.image_size, pose_noise=cfg.pose_noise,
                           rng=streams.rng("workcell"))
        self.truth = Truth(self.wc)  # evaluation only
        self.intr = self.wc.intr
        self.dataset = ViewDataset()
        self.policy = _make_policy(cfg)
        if getattr(self.policy, "learner", "ensemble") == "activenerf":
            from actnerf_lite.active.activenerf import ActiveNeRF

            self.learner = ActiveNeRF(self.obj.box_half_size, seed=streams.int_seed("learner"))
        else:
            self.learner = NerfEnsemble(self.obj.box_half_size, cfg.members, seed=streams.int_seed("learner"))
        self.view_rng = streams.rng("views")  # the initial poses and the perturbed twins
        self.policy_rng = streams.rng("policy")  # what the policy draws (candidates, random choices)
        self.recovery_seed = streams.int_seed("recovery")
        with GroundTruthRenderer(self.obj, Intrinsics(cfg.image_size, cfg.image_size, self.intr.fovy_deg)) as r:
            self.validation = r.render(validation_poses(self.obj, cfg.n_validation))
        self._truth_ref = self.truth.object_pose()
        self.wc.on_step = self._on_step
        self._next_frame_time = 0.0
        self.seconds = {p: 0.0 for p in PHASES}
        self._it_seconds = {p: 0.0 for p in PHASES}

    # ------------------------------------------------------------------ public
    @property
    def done(self) -> bool:
        return bool(self.stop_reason) or self.iteration >= self.cfg.iterations

    def run(self) -> dict:
        """Run (or continue) to the end; write metrics.json, curves.png and replay.html; return
        the final metrics (a finished run's saved ones)."""
        from actnerf_lite.config import torch_threads

        if self.folder.finished:
            return json.loads(self.folder.metrics_path.read_text())
        with torch_threads(self.cfg.threads):
            if self.iteration < 0:
                self.start()
            while not self.done:
                self.step()
            return self.finish()

    def start(self) -> dict:
        """Iteration 0: the initial captures and the first fit."""
        cfg = self.cfg
        self._begin_iteration()
        rec0: dict[str, Any] = {"iteration": 0, "kind": "start"}
        c = self.wc.believed_object_pose[:3, 3]
        radius = self._shell_radius(initial=True)
        with self._phase("move_capture"):
            taken = 0
            for T in initial_poses(c, radius, cfg.initial_views, self.view_rng):
                if taken == cfg.initial_views:
                    break
                if self._move(T) is not None and self._capture(0, "initial", rec0) is not None:
                    taken += 1
        if taken < cfg.initial_views:
            raise RuntimeError(f"only {taken} of {cfg.initial_views} initial views were reachable around the "
                               f"object at {radius:.2f} m: check the layout or the object size")
        self._train(cfg.initial_steps)
        self._guard_views = np.arange(len(self.dataset))  # the collapse guard's fixed subset
        rec0["views"] = len(self.dataset)
        rec0["guard"] = {"psnr": self._guard_psnr()}
        return self._end_iteration(rec0, evaluate=True)

    def step(self) -> dict:
        """One iteration: grasp check, decision, execution, training, evaluation."""
        from actnerf_lite.active.planning import RobotState, within_budget

        cfg = self.cfg
        k = self.iteration + 1
        self._begin_iteration()
        rec: dict[str, Any] = {"iteration": k}
        grasp, flip_pose = None, None
        flips_left = cfg.flip and self.flips_done < cfg.max_flips
        external = getattr(self.policy, "flip_due", None)  # a policy that cannot grasp (ActiveNeRF)
        if flips_left and external is not None:
            if external(k):
                with self._phase("flip_recovery"):
                    rec["flip"] = self._external_flip()
                self.cost += rec["flip"]["cost"]  # spent before the view's budget check
        elif flips_left:
            with self._phase("grasp"):
                grasp, flip_pose, rec["grasp"] = self._grasp_check()
            if flip_pose is not None and len(self.dataset) < cfg.min_views_before_flip:
                grasp, flip_pose = None, None  # graspable, but too few views to re-acquire the pose
                rec["grasp"]["waiting_for_views"] = True
        with self._phase("decide"):
            state = RobotState.from_workcell(self.wc, flip_pose=flip_pose)
            action = self.policy.choose(self.learner, self.dataset, state, self.intr, self.policy_rng)
        rec.update(self._action_columns(action))
        planned = float(action.Gamma)
        if not within_budget(self.cost, planned, cfg.budget):
            self.stop_reason = "budget"
            self._it_seconds = {p: 0.0 for p in PHASES}
            return {"iteration": k, "stopped": "budget", "planned_cost": planned, "cumulative_cost": self.cost}
        T_world_obj = self.wc.believed_object_pose
        cams_before = {a: self.wc.camera_pose(a) for a in ("left", "right")}
        views_before = len(self.dataset)
        if action.kind == "flip":
            with self._phase("flip_recovery"):
                rec["flip"] = self._flip(grasp)
            if not rec["flip"]["executed"]:  # nothing moved: decide again without the flip
                with self._phase("decide"):
                    state = RobotState.from_workcell(self.wc, flip_pose=None)
                    action = self.policy.choose(self.learner, self.dataset, state, self.intr, self.policy_rng)
                rec.update(self._action_columns(action))
            T_world_obj = self.wc.believed_object_pose
            if self.stop_reason:  # no trusted pose after the flip: nothing is fused through it
                rec["views"] = len(self.dataset)
                rec["stopped"] = self.stop_reason
                rec["cost"] = _flip_cost(self.policy)
                self.cost += rec["cost"]
                rec["cumulative_cost"] = self.cost
                return self._end_iteration(rec, evaluate=True)
        flipped = action.kind == "flip" and rec["flip"]["executed"]
        with self._phase("move_capture"):
            reached = self._take_views(k, action, T_world_obj, rec)
        rec["cost"] = (_flip_cost(self.policy) if flipped else 0.0) + (
            float(_move_cost(cams_before[reached[0]], reached[1])) if reached is not None else 0.0)
        self.cost += rec["cost"]
        rec["cost"] += rec.get("flip", {}).get("cost", 0.0)  # an external flip's, already spent
        rec["cumulative_cost"] = self.cost
        self._train_guarded(cfg.steps_per_iteration, views_before, rec)
        rec["views"] = len(self.dataset)
        evaluate = k == cfg.iterations or (cfg.eval_every > 0 and k % cfg.eval_every == 0)
        return self._end_iteration(rec, evaluate=evaluate)

    def _take_views(self, k: int, action, T_world_obj: np.ndarray, rec: dict) -> tuple[str, np.ndarray] | None:
        """The iteration's captures: the first at the chosen pose (else the first reachable
        alternative), the others at it perturbed; returns (arm, reached pose) of the first."""
        cfg = self.cfg
        targets = T_world_obj[None] @ np.concatenate([action.T_obj_cam[None], _alternatives(action)])
        first = None
        for i, T in enumerate(targets[:MAX_POSE_TRIES]):
            # a pose out of reach, or one from which the robot hides the object, falls back to the next
            first = self._move(T, arm=action.arm if i == 0 else None)
            if first is not None and self._capture(k, "chosen", rec) is not None:
                rec["fallbacks"] = i
                break
            first = None
        if first is None:
            rec["fallbacks"] = -1
            rec["note"] = (f"none of {min(len(targets), MAX_POSE_TRIES)} candidate poses was reachable with the "
                           "object in sight")
            return None
        arm, T_reached = first
        for j in range(cfg.views_per_iteration - 1):
            for _ in range(4):  # a perturbed pose can be out of reach or hidden: draw another
                T = perturb_pose(T_reached, self.view_rng, cfg.perturb_pos_m, cfg.perturb_rot_deg)
                if self._move(T, arm=arm) is not None and self._capture(k, f"perturbed{j + 1}", rec) is not None:
                    break
        return first

    def finish(self) -> dict:
        """Final evaluation (PSNR split and F-score), metrics.json, curves.png, replay.html."""
        from actnerf_lite.nerf.metrics import density_mesh, fscore

        with self._phase("evaluate"):
            quality = self._psnr()
            mesh = density_mesh(self.learner)
            f = fscore(mesh, self.obj.mesh)
        metrics = {
            "object": self.obj.name, "policy": self.cfg.policy, "flip": self.cfg.flip, "seed": self.cfg.seed,
            "iterations": self.iteration, "stopped": self.stop_reason or "iterations",
            "views": len(self.dataset), **quality, **{k: f[k] for k in ("fscore", "precision", "recall")},
            "cumulative_cost": self.cost, "flips": self.flips_done,
            "believed_object_error": self._belief_error(),
            "seconds": dict(self.seconds), "seconds_total": float(sum(self.seconds.values())),
            "load_average": os.getloadavg()[0],
        }
        from actnerf_lite.active.replay import save_curves, save_replay

        save_curves(self.records, self.folder.path / "curves.png", title=self._title())
        save_replay(self, self.folder.path / "replay.html", mesh)
        np.savez_compressed(self.folder.path / "episode.npz", qpos=np.stack(self.replay_frames),
                            labels=np.array(self.replay_labels))
        self.folder.save_model(self.learner.state_dict(), "model.pt")
        write_json(self.folder.metrics_path, metrics)
        self.folder.drop_checkpoint()
        return metrics

    def close(self) -> None:
        """Release the renderer."""
        self.wc.close()

    # ------------------------------------------------------------------ robot actions
    def _move(self, T_world_cam: np.ndarray, arm: str | None = None) -> tuple[str, np.ndarray] | None:
        """Move a camera to a pose; (arm, reached pose) or None when it cannot be reached. Checks,
        on the truth (evaluation side), that the move left the object where it was."""
        try:
            res = self.wc.move(T_world_cam, arm=arm)
        except ValueError:  # inside or below the table, not a rigid pose: not a candidate
            return None
        self._check_undisturbed()
        if not res.ok and arm is not None:  # the arm on the pose's side cannot: try either
            res = self.wc.move(T_world_cam)
            self._check_undisturbed()
        self._record_frame("move")
        if not res.ok:
            return None
        return res.arm, res.T_world_cam

    def _check_undisturbed(self) -> None:
        rot, pos = geo.pose_error(self._truth_ref, self.truth.object_pose())
        if pos > DISTURB_TOL_M or rot > DISTURB_TOL_DEG:
            raise ObjectDisturbedError(
                f"iteration {self.iteration + 1}: a move disturbed the object ({pos * 1000:.1f} mm, {rot:.2f} deg); "
                "the workcell's path checks should have refused it. The run folder keeps the last good checkpoint.")

    def _capture(self, iteration: int, tag: str, rec: dict):
        """Capture with the arm that moved last, segment, label the pixels the robot hides
        (:mod:`actnerf_lite.perception.occlusion`) and add the view through the believed object pose; or, when
        the robot hides more than ``MAX_HIDDEN_SHARE`` of where the model expects the object, set the
        capture aside (listed under ``set_aside`` in ``rec`` and in ``captures/set_aside.jsonl``) and
        return None, so the caller falls back to another pose."""
        from actnerf_lite.perception.occlusion import (
            MAX_HIDDEN_SHARE,
            hidden_share,
            predicted_silhouette,
            unknown_pixels,
        )

        cap = self.wc.capture()
        self._record_frame("capture")
        mask = self._mask(cap)
        T_wo = self.wc.believed_object_pose if self.group_pose is None else self.group_pose
        T_obj_cam = geo.invert(T_wo) @ cap.T_world_cam
        unknown = unknown_pixels(self.wc.robot_pixels(cap), cap.depth, T_obj_cam, cap.intr, self.learner.half_size)
        share = hidden_share(unknown, predicted_silhouette(self.learner, T_obj_cam, cap.intr, mask | unknown))
        if share > MAX_HIDDEN_SHARE:
            self._save_capture(cap, mask, iteration, f"{tag}_setaside", None, unknown, hidden=share)
            rec.setdefault("set_aside", []).append({"tag": tag, "reason": "occluded", "hidden_share": round(share, 4)})
            return None
        self.dataset.add_world(cap.rgb, mask, cap.T_world_cam, T_wo, cap.intr, group=self.pose_group,
                               known=~unknown)
        self._save_capture(cap, mask, iteration, tag, T_obj_cam, unknown, hidden=share)
        return cap

    def _mask(self, cap) -> np.ndarray:
        from actnerf_lite.perception.segmentation import segment

        if self.cfg.masks == "sim":
            return np.asarray(cap.object_mask, bool)
        c = self.wc.believed_object_pose[:3, 3]
        table_z = self.wc.layout.table_top_z
        return segment(cap.rgb, cap.depth, cap.intr, cap.T_world_cam, table_height=table_z,
                       centre_world=np.array([c[0], c[1], table_z]))

    def _grasp_check(self) -> tuple[Any, np.ndarray | None, dict]:
        """The best executable grasp on the current model: (grasp, the pose its flip intends,
        record columns), or (None, None, columns) when no grasp passes the threshold."""
        from actnerf_lite.perception.grasping import best_grasp
        from actnerf_lite.robot.flip import intended_flip_pose, workcell_check

        res = best_grasp(self.learner, feasible=workcell_check(self.wc))
        score = float(res.best.score) if res.best is not None else float("nan")
        info = {"flip_possible": bool(res.flip_possible), "score": score, "threshold": float(res.threshold)}
        if not res.flip_possible:
            return None, None, info
        grasp = res.best.to_sim_grasp()
        T_after = intended_flip_pose(grasp, self.wc.believed_object_pose, self.wc.obj, self.wc.layout)
        return grasp, T_after, info

    def _flip(self, grasp) -> dict:
        """Execute the flip of ``grasp``; re-acquire the object's pose; set the belief. The model
        as it was before the flip is kept as ``before_flip.pt`` (for before/after pictures)."""
        from actnerf_lite.configs import RecoveryConfig
        from actnerf_lite.perception.pose_recovery import pose_loss

        T_before = self.wc.believed_object_pose
        if self.flips_done == 0:
            self.folder.save_model(self.learner.state_dict(), "before_flip.pt")
        # the reference: the same recovery views of the object where the robot knows it is (the
        # loss a correct recovery can reach with this model; training views would flatter it)
        config = replace(RecoveryConfig.loop(), seed=self.recovery_seed)
        before = [] if self.cfg.oracle_pose else self._recovery_captures(T_before, 20.0, "reference")
        reference = pose_loss(self.learner, before, self.intr, T_before, config) if before else float("nan")
        res = self.wc.flip(grasp)
        info: dict[str, Any] = {"ok": bool(res.ok), "reason": res.reason, "arm": res.arm,
                                "executed": bool(res.seconds_sim > 0.0)}
        if res.arm_stopped:  # the arm may hold the object up: away with it before the moves' reference
            out = self.wc.withdraw(res.arm)
            info["withdrawn"] = "ok" if out.ok else out.reason
        self._record_frame("flip")
        if not info["executed"]:
            return info
        self.flips_done += 1
        self._truth_ref = self.truth.object_pose()  # the flip moved it on purpose; moves must not
        nominals = [res.T_world_obj_intended] if res.ok else [res.T_world_obj_intended, T_before]
        self.wc.set_believed_object_pose(nominals[0])  # the recovery moves plan around it
        if self.cfg.oracle_pose:  # the ablation: no re-acquisition, the simulator's truth
            recovery = {"T_world_obj": self.truth.object_pose(), "recovery_trusted": True, "oracle": True}
        else:
            recovery = self._recover(nominals, reference, config)
            if (not res.ok or not recovery["recovery_trusted"]) and self._recovery_captures_last:
                recovery = self._search_resting(recovery, reference, config)
        if not recovery["recovery_trusted"]:  # never fuse an image through a pose the loop does not trust
            self.stop_reason = "pose_untrusted"
            recovery["pose_action"] = "; ".join(filter(None, [recovery.get("pose_action"),
                                                              "stopped the run: no trusted pose after the flip"]))
            print(f"warning: iteration {self.iteration + 1}: the object's pose after the flip is not trusted "
                  f"(best loss {recovery.get('recovery_loss', float('nan')):.4f} per image against "
                  f"{RECOVERY_TRUST_RATIO:g} x {reference:.4f}); the run stops here, before any image is fused "
                  "through it", file=sys.stderr, flush=True)
        self.wc.set_believed_object_pose(recovery["T_world_obj"])
        if self.cfg.refine_pose and not self.cfg.oracle_pose and hasattr(self.learner, "pose_corrections"):
            self.pose_group, self.group_pose = self.flips_done, recovery["T_world_obj"].copy()
        rot, pos = self.truth.object_pose_error(recovery.pop("T_world_obj"))
        info.update(recovery, true_rot_err_deg=rot, true_pos_err_m=pos)
        return info

    def _external_flip(self) -> dict:
        """The ActiveNeRF protocol's flip (paper V-B): an external manipulator turns the object
        over (half a turn about its x axis, put down where it stood) and the robot is given the
        true resting pose; it costs alpha_3 like the robot's own flip."""
        T_before = self.truth.object_pose()
        if self.flips_done == 0:
            self.folder.save_model(self.learner.state_dict(), "before_flip.pt")
        R = T_before[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        low = float((np.asarray(self.obj.mesh.vertices) @ R.T)[:, 2].min())
        x, y = T_before[:2, 3]
        T_rest = self.wc.place_object(geo.make_pose(R, (x, y, self.wc.layout.table_top_z + 0.002 - low)),
                                      set_belief=True)
        self._record_frame("flip")
        self.flips_done += 1
        self._truth_ref = self.truth.object_pose()
        return {"ok": True, "reason": "", "arm": "external", "executed": True, "external": True,
                "true_rot_err_deg": 0.0, "true_pos_err_m": 0.0, "cost": _flip_cost(self.policy),
                "true_upside_down": bool(T_rest[2, 2] < 0)}

    def _recover(self, nominals: list[np.ndarray], reference: float, config) -> dict:
        """Recovery captures around the intended pose, iNeRF re-acquisition from each nominal (the
        lowest loss wins); trusted when its loss per image is at most RECOVERY_TRUST_RATIO times
        ``reference`` (the loss at the known pose before the flip), else one retry from other
        cameras, starting from the best pose so far."""
        from actnerf_lite.perception.pose_recovery import reacquire

        best, attempts, best_captures = None, 0, []
        for azimuth0, tag in ((20.0, "recovery"), (65.0, "retry")):
            captures = self._recovery_captures(nominals[0], azimuth0, tag)
            attempts += 1
            if not captures:
                continue
            for T_nom in nominals if best is None else [best.T_world_obj]:
                rec = reacquire(self.learner, captures, self.intr, T_nom, config=config)
                if best is None or rec.loss_per_image < best.loss_per_image:
                    best, best_captures = rec, captures
            if _trusted(best.loss_per_image, reference, config):
                break
        self._recovery_captures_last = best_captures
        if best is None:
            return {"T_world_obj": nominals[0], "recovery_trusted": False, "recovery_attempts": attempts,
                    "recovery_note": "no recovery capture could be taken; kept the intended pose"}
        return {"T_world_obj": best.T_world_obj, "recovery_loss": float(best.loss_per_image),
                "recovery_reference_loss": float(reference),
                "recovery_trusted": _trusted(best.loss_per_image, reference, config),
                "recovery_attempts": attempts, "recovery_seconds": float(best.seconds)}

    def _search_resting(self, recovery: dict, reference: float, config) -> dict:
        """After a failed flip or an untrusted recovery, search harder: over the learned surface's
        resting poses on the table, six faces down at eight headings each, and the recovery's own
        answer (:mod:`actnerf_lite.perception.pose_search`), from the captures of the best attempt. The best
        is trusted only when it passes the recovery's test and no distinct pose explains the
        captures almost as well; the record says what was searched (``pose_action``)."""
        from actnerf_lite.nerf.metrics import density_mesh
        from actnerf_lite.perception.pose_search import (
            AMBIGUITY_RATIO,
            resting_candidates,
            runner_up,
            search_resting_poses,
        )

        verts = np.asarray(density_mesh(self.learner).vertices)
        if len(verts) == 0:  # nothing learned yet: the modelled cube's corners
            h = self.learner.half_size
            verts = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
        cands = resting_candidates(verts, recovery["T_world_obj"], self.wc.layout.table_top_z)
        cands = np.concatenate([recovery["T_world_obj"][None], cands])
        results = search_resting_poses(self.learner, self._recovery_captures_last, self.intr, cands, config)
        best = results[0]
        second = runner_up(results, best)
        ambiguous = second is not None and second.loss_per_image < AMBIGUITY_RATIO * best.loss_per_image
        out = dict(recovery, T_world_obj=best.T_world_obj, recovery_loss=float(best.loss_per_image),
                   recovery_trusted=_trusted(best.loss_per_image, reference, config) and not ambiguous,
                   pose_action=f"searched {len(cands)} resting poses",
                   runner_up_loss=float(second.loss_per_image) if second is not None else float("nan"),
                   ambiguous=bool(ambiguous))
        return out

    def _recovery_captures(self, T_nominal: np.ndarray, azimuth0_deg: float, tag: str) -> list:
        """Captures (rgb, mask, T_world_cam) from ``recovery_views`` cameras around a pose (not
        added to the training views; saved as ``captures/it<k>_<tag><j>.png``)."""
        from actnerf_lite.geometry import recovery_cameras

        out = []
        cams = recovery_cameras(T_nominal[:3, 3], self._shell_radius(), self.cfg.recovery_views,
                                azimuth0_deg=azimuth0_deg)
        for T in cams:
            if self._move(T) is None:
                continue
            cap = self.wc.capture()
            mask = self._mask(cap)
            out.append((cap.rgb, mask, cap.T_world_cam))
            self._save_capture(cap, mask, self.iteration + 1, f"{tag}{len(out)}", None)
            self._record_frame("capture")
        return out

    # ------------------------------------------------------------------ learning and metrics
    def _train_guarded(self, steps: int, views_before: int, rec: dict) -> None:
        """Train, then guard against collapse: when the PSNR of the fixed guard views (the start's
        training views, :meth:`_guard_psnr`) falls more than ``GUARD_DROP_DB`` below its value after
        the last iteration, warn (``rec["warning"]`` and a line on the terminal), roll the learner
        back to its state before this training, set this iteration's captures aside (listed under
        ``rec["set_aside"]`` and in ``captures/set_aside.jsonl``) and train the same steps without
        them."""
        import copy

        before = copy.deepcopy(self.learner.state_dict())
        belief = self.wc.believed_object_pose.copy()
        self._train(steps)
        value = self._guard_psnr()
        previous = self.records[-1].get("guard", {}).get("psnr") if self.records else None
        rec["guard"] = {"psnr": value}
        if previous is None or not value < previous - GUARD_DROP_DB or len(self.dataset) == views_before:
            return
        rec["warning"] = (f"collapse guard: the guard views fell from {previous:.2f} to {value:.2f} dB; rolled back "
                          f"and set this iteration's {len(self.dataset) - views_before} capture(s) aside")
        print(f"warning: iteration {rec['iteration']}: {rec['warning']}", file=sys.stderr, flush=True)
        self.learner.load_state_dict(before)
        self.wc.set_believed_object_pose(belief)
        self._set_aside(views_before, f"the guard views fell {previous - value:.2f} dB after training on them", rec)
        self._train(steps)
        rec["guard"] = {"psnr": self._guard_psnr(), "rolled_back_from": value}

    def _set_aside(self, first_view: int, reason: str, rec: dict) -> None:
        """Take the views from ``first_view`` on out of the dataset; list them as set aside."""
        path = self.folder.captures_dir / "captures.jsonl"
        rows = read_jsonl(path)
        moved = [r for r in rows if r["view"] >= first_view]
        write_jsonl(path, [r for r in rows if r["view"] < first_view])
        for r in moved:  # renamed out of the numbered training images
            new = f"it{r['iteration']:02d}_{r['tag']}_setaside.png"
            for old_name, new_name in ((r["file"], new), (r["file"][:-4] + "_mask.png", new[:-4] + "_mask.png")):
                (self.folder.captures_dir / old_name).replace(self.folder.captures_dir / new_name)
            append_jsonl(self.folder.captures_dir / "set_aside.jsonl", {**r, "file": new, "reason": reason})
            rec.setdefault("set_aside", []).append({"tag": r["tag"], "reason": "collapse", "file": new})
        del self.dataset.views[first_view:]

    def _guard_psnr(self) -> float:
        """The collapse guard's measure: the mean over the guard views (the start's training views)
        of the PSNR, with a ceiling of ``GUARD_CEILING_DB``, of the learner's mean image against the
        segmented capture, on known pixels. Cheap: a handful of the learner's own views, rendered once."""
        floor = 10.0 ** (-GUARD_CEILING_DB / 10.0)
        views = [self.dataset.views[i] for i in self._guard_views if i < len(self.dataset)]
        if not views:
            return float("nan")
        pred = self.learner.render(np.stack([v.T_obj_cam for v in views]), views[0].intr).rgb.mean(0)
        pred = pred.detach().cpu().numpy()
        values = []
        for v, img in zip(views, pred):
            k = v.known_mask
            target = v.rgb * v.mask[..., None] if v.segmented else v.rgb
            values.append(-10.0 * np.log10(float(np.mean((img[k] - target[k]) ** 2)) + floor))
        return float(np.mean(values))

    def _train(self, steps: int) -> None:
        """Train; after a re-acquired flip, move the belief by the trained correction of its group."""
        from actnerf_lite.nerf.pose_refinement import corrected_object_pose

        with self._phase("train"):
            self.learner.fit(self.dataset, steps=steps, progress=False)
        if self.pose_group > 0 and self.learner.pose_corrections.groups >= self.pose_group:
            C = self.learner.pose_corrections.numpy()[self.pose_group]
            self.wc.set_believed_object_pose(corrected_object_pose(self.group_pose, C))

    def _psnr(self) -> dict:
        from actnerf_lite.nerf.metrics import evaluate_psnr

        return evaluate_psnr(self.learner, self.validation)

    def _belief_error(self) -> dict:
        rot, pos = self.truth.object_pose_error(self.wc.believed_object_pose)
        return {"rot_deg": rot, "pos_m": pos}

    def _action_columns(self, action) -> dict:
        T_obj, T_world = action.T_obj_cam, action.T_world_cam
        return {"kind": action.kind, "arm": action.arm, "U": float(action.U), "Gamma": float(action.Gamma),
                "L": float(action.L), "below_centre": bool(T_obj[2, 3] < 0.0),
                "camera_obj": np.round(T_obj, 5), "camera_world": np.round(T_world, 5)}

    def _shell_radius(self, initial: bool = False) -> float:
        """r0: the mean camera-object distance of the views so far, at least ``min_shell_radius``;
        before any view, the distance that frames the object."""
        if initial or len(self.dataset) == 0:
            return float(np.clip(self.obj.view_radius, self.cfg.min_shell_radius, 0.45))
        d = np.linalg.norm(self.dataset.poses[:, :3, 3], axis=1).mean()
        return float(max(d, self.cfg.min_shell_radius))

    # ------------------------------------------------------------------ bookkeeping
    @contextmanager
    def _phase(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            self._it_seconds[name] += dt
            self.seconds[name] += dt

    def _begin_iteration(self) -> None:
        self._it_seconds = {p: 0.0 for p in PHASES}

    def _end_iteration(self, rec: dict, evaluate: bool) -> dict:
        if evaluate:
            with self._phase("evaluate"):
                rec["psnr"] = self._psnr()
        rec["train_steps"] = int(self.learner.total_steps)
        rec["flips_done"] = self.flips_done
        rec["believed_object_error"] = self._belief_error()
        rec["seconds"] = {p: round(s, 3) for p, s in self._it_seconds.items()}
        self.iteration = rec["iteration"]
        self.records.append(rec)
        self._checkpoint()
        append_jsonl(self.folder.iterations_path, rec)
        if self.on_iteration is not None:
            self.on_iteration(rec)
        return rec

    def _record_frame(self, label: str) -> None:
        """Mark the end of a robot action in the replay."""
        self.replay_frames.append(self.wc.data.qpos.copy())
        self.replay_labels.append(f"{self.iteration + 1}:{label}")

    def _on_step(self, data) -> None:
        """The workcell's per-step hook: a replay frame every REPLAY_DT simulated seconds."""
        if data.time >= self._next_frame_time:
            self.replay_frames.append(data.qpos.copy())
            self.replay_labels.append(f"{self.iteration + 1}:")
            self._next_frame_time = data.time + REPLAY_DT

    def _save_capture(self, cap, mask: np.ndarray, iteration: int, tag: str, T_obj_cam: np.ndarray | None,
                      unknown: np.ndarray | None = None, hidden: float | None = None) -> None:
        """Write a capture's PNG and mask (the mask PNG: object 255, unknown 128, background 0);
        training views (``T_obj_cam`` given) are listed in captures.jsonl, captures set aside as
        occluded in set_aside.jsonl, recovery captures in recovery.jsonl."""
        from PIL import Image

        training = T_obj_cam is not None
        set_aside = tag.endswith("_setaside")
        n = len(self.dataset) - 1
        stem = f"{n:03d}_it{iteration:02d}_{tag}" if training else f"it{iteration:02d}_{tag}"
        labels = mask.astype(np.uint8) * 255
        if unknown is not None:
            labels[unknown] = 128
        Image.fromarray(np.asarray(cap.rgb, np.uint8)).save(self.folder.captures_dir / f"{stem}.png")
        Image.fromarray(labels).save(self.folder.captures_dir / f"{stem}_mask.png")
        row = {"iteration": iteration, "tag": tag, "arm": cap.arm, "file": f"{stem}.png",
               "T_world_cam": np.round(cap.T_world_cam, 6)}
        if unknown is not None:
            row.update(unknown_share=round(float(unknown.mean()), 5), hidden_share=round(float(hidden), 5))
        if training:
            row.update(view=n, T_obj_cam=np.round(T_obj_cam, 6), group=self.pose_group)
        name = "captures.jsonl" if training else ("set_aside.jsonl" if set_aside else "recovery.jsonl")
        append_jsonl(self.folder.captures_dir / name, row)

    def _title(self) -> str:
        return f"{self.obj.name}, {self.cfg.policy}{' with flip' if self.cfg.flip else ''}, seed {self.cfg.seed}"

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint(self) -> None:
        views = self.dataset.views
        arrays = {
            "view_rgb": np.stack([np.round(v.rgb * 255).astype(np.uint8) for v in views]),
            "view_mask": np.stack([v.mask for v in views]),
            "view_T_obj_cam": np.stack([v.T_obj_cam for v in views]),
            "view_segmented": np.array([v.segmented for v in views]),
            "view_group": self.dataset.groups,
            "view_known": np.stack([v.known_mask for v in views]),
            "replay_qpos": np.stack(self.replay_frames) if self.replay_frames else np.zeros((0, self.wc.model.nq)),
        }
        wc_arrays, wc_state = _split_state(self.wc.get_state())
        arrays.update({f"wc_{k}": v for k, v in wc_arrays.items()})
        state = {"iteration": self.iteration, "cost": self.cost, "flips_done": self.flips_done,
                 "pose_group": self.pose_group,
                 "group_pose": None if self.group_pose is None else self.group_pose.tolist(),
                 "stop_reason": self.stop_reason,
                 "rng": {"views": self.view_rng.bit_generator.state, "policy": self.policy_rng.bit_generator.state},
                 "guard_views": self._guard_views.tolist(),
                 "truth_ref": self._truth_ref, "records": self.records, "seconds": self.seconds,
                 "replay_labels": self.replay_labels, "next_frame_time": self._next_frame_time,
                 "workcell": wc_state}
        self.folder.save_checkpoint(f"iteration_{self.iteration:03d}", self.learner.state_dict(), arrays, state)

    def _restore(self) -> bool:
        """Load the latest checkpoint; False when there is none (the run starts over)."""
        from actnerf_lite.cameras import Intrinsics

        ckpt = self.folder.load_checkpoint()
        if ckpt is None:
            return False
        learner_state, arrays, state = ckpt
        self.learner.load_state_dict(learner_state)
        intr = Intrinsics(self.cfg.image_size, self.cfg.image_size, self.intr.fovy_deg)
        groups = arrays.get("view_group", np.zeros(len(arrays["view_rgb"]), int))  # older runs: no groups
        known = arrays.get("view_known", np.ones(arrays["view_mask"].shape, bool))  # older runs: all known
        for rgb, mask, T, seg, g, kn in zip(arrays["view_rgb"], arrays["view_mask"], arrays["view_T_obj_cam"],
                                            arrays["view_segmented"], groups, known):
            self.dataset.add(rgb, mask, T, intr, bool(seg), int(g), known=kn)
        wc_arrays = {k[3:]: v for k, v in arrays.items() if k.startswith("wc_")}
        self.wc.set_state({**state["workcell"], **wc_arrays})
        self.iteration, self.cost, self.flips_done = state["iteration"], state["cost"], state["flips_done"]
        self.pose_group = int(state.get("pose_group", 0))
        self.group_pose = None if state.get("group_pose") is None else np.asarray(state["group_pose"], float)
        self.stop_reason = state["stop_reason"]
        if "views" not in state["rng"]:
            raise ValueError(f"the checkpoint in {self.folder.path} was written by an older kit, whose loop drew "
                             "every choice from one random stream; this kit cannot continue it the same way. "
                             "Finish it with the kit that started it, or start the run again in another --out")
        self.view_rng.bit_generator.state = state["rng"]["views"]
        self.policy_rng.bit_generator.state = state["rng"]["policy"]
        self._guard_views = np.asarray(state.get("guard_views", []), int)
        self._truth_ref = np.asarray(state["truth_ref"], float)
        self.records = state["records"]
        self.seconds = {p: float(state["seconds"].get(p, 0.0)) for p in PHASES}
        self.replay_frames = list(arrays["replay_qpos"])
        self.replay_labels = list(state["replay_labels"])
        self._next_frame_time = float(state["next_frame_time"])
        write_jsonl(self.folder.iterations_path, self.records)  # drop a line of the lost iteration
        self._trim_captures()
        return True

    def _trim_captures(self) -> None:
        """Forget the captures of an iteration lost to a kill (they are taken again)."""
        for name, keep in (("captures.jsonl", lambda r: r["view"] < len(self.dataset)),
                           ("recovery.jsonl", lambda r: r["iteration"] <= self.iteration),
                           ("set_aside.jsonl", lambda r: r["iteration"] <= self.iteration)):
            path = self.folder.captures_dir / name
            rows = read_jsonl(path)
            if rows:
                write_jsonl(path, [r for r in rows if keep(r)])


# ---------------------------------------------------------------------------------- helpers
def describe(rec: dict, total: int) -> str:
    """One line about a finished iteration (what ``run`` prints per iteration)."""
    k = rec["iteration"]
    head = f"it {k:2d}/{total}"
    if rec.get("kind") == "start":
        body = f"start: {rec['views']} views"
    else:
        kind = rec.get("kind", "?")
        body = (f"{kind:4s} {rec.get('arm', ''):5s} U {rec.get('U', float('nan')):6.3f} "
                f"cost {rec.get('cumulative_cost', 0.0):5.2f}")
        if "flip" in rec:
            f = rec["flip"]
            body += f"  flip {'ok' if f.get('ok') else 'FAILED'}"
            if "true_rot_err_deg" in f:
                body += f" (pose error {f['true_rot_err_deg']:.1f} deg / {1000 * f['true_pos_err_m']:.0f} mm)"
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


def _trusted(loss_per_image: float, reference: float, config) -> bool:
    """A recovery is trusted when its loss per image is at most RECOVERY_TRUST_RATIO times the
    reference (the same views at the known pose before the flip); without a reference, when it is
    at most the recovery's absolute ``max_loss``."""
    if np.isfinite(reference):
        return bool(loss_per_image <= RECOVERY_TRUST_RATIO * reference)
    return bool(loss_per_image <= config.max_loss)


def _kit_version() -> str:
    from actnerf_lite import __version__

    return __version__


def _make_policy(cfg: LoopConfig):
    from actnerf_lite.active.policies import make_policy
    from actnerf_lite.configs import PlannerConfig

    if cfg.policy == "ours":
        return make_policy("ours", config=PlannerConfig(allow_flip=cfg.flip, measure=cfg.measure))
    if cfg.policy == "activenerf":  # its external flip: the middle of the paper's 20 iterations
        return make_policy("activenerf", flip_at_iteration=max(1, min(cfg.iterations, 20) // 2))
    return make_policy(cfg.policy)


def _alternatives(action) -> np.ndarray:
    alt = getattr(action, "alternatives_obj", None)
    return np.zeros((0, 4, 4)) if alt is None or len(alt) == 0 else np.asarray(alt, float).reshape(-1, 4, 4)


def _move_cost(T_from: np.ndarray, T_to: np.ndarray) -> float:
    from actnerf_lite.active.planning import move_cost

    return move_cost(T_from, T_to)


def _flip_cost(policy) -> float:
    from actnerf_lite.configs import PlannerConfig

    return float(getattr(getattr(policy, "config", None), "flip_cost", PlannerConfig().flip_cost))


def _split_state(state: dict) -> tuple[dict[str, np.ndarray], dict]:
    """Split a workcell state into numpy arrays (for the npz) and JSON-able values."""
    arrays, plain = {}, {}
    for k, v in state.items():
        if isinstance(v, np.ndarray):
            arrays[k] = v
        else:
            plain[k] = v
    return arrays, plain


def run(config: LoopConfig | None = None, out: str | Path | None = None, resume: bool = False,
        progress: bool = False, on_iteration: Callable[[dict], None] | None = None) -> dict:
    """Run one active-learning episode to the end (or continue one with ``resume``) and return its
    final metrics; see :class:`ActiveLearningLoop`."""
    loop = ActiveLearningLoop(config, out, resume, progress, on_iteration)
    try:
        return loop.run()
    finally:
        loop.close()


def ensure_run(config: LoopConfig | None = None, out: str | Path | None = None, progress: bool = False,
               on_iteration: Callable[[dict], None] | None = None) -> dict:
    """The metrics of the run ``config`` in ``out``: read when it is finished, continued when it
    was interrupted, run from the start when the folder holds none (what notebooks and sweeps
    call: a finished run is never done twice)."""
    cfg = check_config(config or LoopConfig())
    folder = RunFolder(out if out is not None else default_run_dir(cfg))
    if folder.config_path.exists():
        saved = asdict(saved_config(folder))
        differ = [f"{k} {saved[k]!r} there, {v!r} asked" for k, v in asdict(cfg).items()
                  if k != "threads" and saved[k] != v]
        if differ:
            raise ValueError(f"{folder.path} holds a run with other settings ({'; '.join(differ)}): move it "
                             "away (nothing in it was changed) or give another --out")
    if folder.finished:
        return json.loads(folder.metrics_path.read_text())
    return run(cfg, folder.path, resume=folder.config_path.exists(), progress=progress, on_iteration=on_iteration)
