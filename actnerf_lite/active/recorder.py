"""What a run writes as it goes: captures, iteration records, the replay, the final outputs.

The :class:`Recorder` owns the run folder's files (:mod:`actnerf_lite.runfolder` lays them out):
``captures/`` (each capture's PNG and mask; ``captures.jsonl`` the training views,
``set_aside.jsonl`` the captures kept out of training, ``recovery.jsonl`` the recovery
captures), ``iterations.jsonl``, the replay frames (the workcell's joints every ``REPLAY_DT``
simulated seconds and at the end of every robot action; :mod:`actnerf_lite.active.replay` makes the
pictures), the models and, at the end, metrics.json, curves.png, replay.html and episode.npz.
"""
from __future__ import annotations

import numpy as np

from actnerf_lite.active.state import LoopState
from actnerf_lite.runfolder import RunFolder, append_jsonl, read_jsonl, write_json, write_jsonl

#: The replay records the workcell's joint positions every this many simulated seconds.
REPLAY_DT = 0.2


class Recorder:
    """The run folder's writer for one run (its progress in ``state``, the robot in ``wc``)."""

    def __init__(self, folder: RunFolder, state: LoopState, wc) -> None:
        self.folder, self.state, self.wc = folder, state, wc

    # ------------------------------------------------------------------ replay
    def frame(self, label: str) -> None:
        """Mark the end of a robot action in the replay."""
        self.state.replay_frames.append(self.wc.data.qpos.copy())
        self.state.replay_labels.append(f"{self.state.iteration + 1}:{label}")

    def on_step(self, data) -> None:
        """The workcell's per-step hook: a replay frame every REPLAY_DT simulated seconds."""
        s = self.state
        if data.time >= s.next_frame_time:
            s.replay_frames.append(data.qpos.copy())
            s.replay_labels.append(f"{s.iteration + 1}:")
            s.next_frame_time = data.time + REPLAY_DT

    # ------------------------------------------------------------------ captures
    def capture(self, cap, mask: np.ndarray, iteration: int, tag: str, T_obj_cam: np.ndarray | None,
                unknown: np.ndarray | None = None, hidden: float | None = None) -> None:
        """Write a capture's PNG and mask (the mask PNG: object 255, unknown 128, background 0);
        training views (``T_obj_cam`` given, the newest view of the dataset) are listed in
        captures.jsonl, captures set aside as occluded in set_aside.jsonl, recovery captures in
        recovery.jsonl."""
        from PIL import Image

        training = T_obj_cam is not None
        set_aside = tag.endswith("_setaside")
        n = len(self.state.dataset) - 1
        stem = f"{n:03d}_it{iteration:02d}_{tag}" if training else f"it{iteration:02d}_{tag}"
        labels = mask.astype(np.uint8) * 255
        if unknown is not None:
            labels[unknown] = 128
        captures = self.folder.captures_dir
        Image.fromarray(np.asarray(cap.rgb, np.uint8)).save(captures / f"{stem}.png")
        Image.fromarray(labels).save(captures / f"{stem}_mask.png")
        row = {"iteration": iteration, "tag": tag, "arm": cap.arm, "file": f"{stem}.png",
               "T_world_cam": np.round(cap.T_world_cam, 6)}
        if unknown is not None:
            row.update(unknown_share=round(float(unknown.mean()), 5), hidden_share=round(float(hidden), 5))
        if training:
            row.update(view=n, T_obj_cam=np.round(T_obj_cam, 6), group=self.state.pose_group)
        name = "captures.jsonl" if training else ("set_aside.jsonl" if set_aside else "recovery.jsonl")
        append_jsonl(captures / name, row)

    def set_aside(self, first_view: int, reason: str, rec: dict) -> None:
        """Take the views from ``first_view`` on out of the dataset; list them as set aside."""
        captures = self.folder.captures_dir
        path = captures / "captures.jsonl"
        rows = read_jsonl(path)
        moved = [r for r in rows if r["view"] >= first_view]
        write_jsonl(path, [r for r in rows if r["view"] < first_view])
        for r in moved:  # renamed out of the numbered training images
            new = f"it{r['iteration']:02d}_{r['tag']}_setaside.png"
            for old_name, new_name in ((r["file"], new), (r["file"][:-4] + "_mask.png", new[:-4] + "_mask.png")):
                (captures / old_name).replace(captures / new_name)
            append_jsonl(captures / "set_aside.jsonl", {**r, "file": new, "reason": reason})
            rec.setdefault("set_aside", []).append({"tag": r["tag"], "reason": "collapse", "file": new})
        del self.state.dataset.views[first_view:]

    def trim_captures(self) -> None:
        """Forget the captures of an iteration lost to a kill (they are taken again)."""
        s = self.state
        for name, keep in (("captures.jsonl", lambda r: r["view"] < len(s.dataset)),
                           ("recovery.jsonl", lambda r: r["iteration"] <= s.iteration),
                           ("set_aside.jsonl", lambda r: r["iteration"] <= s.iteration)):
            path = self.folder.captures_dir / name
            rows = read_jsonl(path)
            if rows:
                write_jsonl(path, [r for r in rows if keep(r)])

    # ------------------------------------------------------------------ records and outputs
    def record(self, rec: dict) -> None:
        """Append a finished iteration's record to iterations.jsonl."""
        append_jsonl(self.folder.iterations_path, rec)

    def resumed(self) -> None:
        """After a restore: the records and captures as the checkpoint left them (an iteration
        lost to a kill is dropped, to be done again)."""
        write_jsonl(self.folder.iterations_path, self.state.records)
        self.trim_captures()

    def checkpoint(self, learner) -> None:
        """Save the resumable state after a finished iteration: the learner, the loop state and
        the workcell's."""
        arrays, plain = self.state.to_checkpoint()
        wc_arrays, plain["workcell"] = _split_state(self.wc.get_state())
        arrays.update({f"wc_{k}": v for k, v in wc_arrays.items()})
        self.folder.save_checkpoint(f"iteration_{self.state.iteration:03d}", learner.state_dict(), arrays, plain)

    def save_model(self, learner, name: str = "model.pt") -> None:
        """Save the learner's state in the run folder (``model.pt``, ``before_flip.pt``)."""
        self.folder.save_model(learner.state_dict(), name)

    def finish(self, learner, metrics: dict, mesh, title: str) -> None:
        """The run's final outputs: curves.png, replay.html, episode.npz, model.pt and metrics.json
        (written last: a folder with it is finished); the resumable state is dropped."""
        from actnerf_lite.active.replay import learned_surface, save_curves, save_replay

        s = self.state
        save_curves(s.records, self.folder.path / "curves.png", title=title)
        save_replay(self.wc, s.replay_frames, self.folder, self.folder.path / "replay.html",
                    learned_surface(learner, mesh) if mesh is not None else None, labels=s.replay_labels,
                    title=title)
        np.savez_compressed(self.folder.path / "episode.npz", qpos=np.stack(s.replay_frames),
                            labels=np.array(s.replay_labels))
        self.save_model(learner)
        write_json(self.folder.metrics_path, metrics)
        self.folder.drop_checkpoint()


def restore(folder: RunFolder, learner, wc, intr) -> LoopState | None:
    """The loop state of the folder's latest checkpoint, with the learner and the workcell set
    back to it; None when there is none (the run starts over)."""
    ckpt = folder.load_checkpoint()
    if ckpt is None:
        return None
    learner_state, arrays, plain = ckpt
    state = LoopState.from_checkpoint(arrays, plain, intr, folder.path)
    learner.load_state_dict(learner_state)
    wc.set_state({**plain["workcell"], **{k[3:]: v for k, v in arrays.items() if k.startswith("wc_")}})
    return state


def _split_state(state: dict) -> tuple[dict[str, np.ndarray], dict]:
    """Split a workcell state into numpy arrays (for the npz) and JSON-able values."""
    arrays, plain = {}, {}
    for k, v in state.items():
        (arrays if isinstance(v, np.ndarray) else plain)[k] = v
    return arrays, plain
