"""A run's folder on disk: written as the run goes, resumable after a kill.

Layout of ``runs/<object>_<policy>[_flip]_s<seed>/`` (see :func:`run_name`)::

    config.json         the run's settings (a LoopConfig as a dict) and the kit's version
    iterations.jsonl    one JSON object per finished iteration (iteration 0: the initial model)
    captures/           every training image as a PNG, its object mask, and captures.jsonl
                        (iteration, arm, camera pose in the world and in the object frame)
    checkpoint/         LATEST names the newest complete checkpoint; each checkpoint holds the
                        learner (tensors and plain values, learner.pt), the dataset and the
                        workcell's arrays (arrays.npz) and the loop's state (state.json)
    metrics.json        at the end: final PSNR split, F-score, cost, seconds per phase
    model.pt            the final learner (before_flip.pt: the learner just before the flip)
    episode.npz         the workcell's joint positions after every robot action (for replays)
    curves.png          PSNR exposed / unexposed and cumulative cost against the iteration
    replay.html         a static Meshcat page that replays the episode offline

A checkpoint is written into a temporary folder and only then named in ``LATEST`` (an atomic
rename), so a kill at any moment leaves the previous checkpoint whole: a run loses at most the
iteration in progress. Nothing is pickled: ``torch.load(weights_only=True)``, ``np.load`` without
pickles and JSON read the files back, so opening someone else's run folder cannot run code.
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

CHECKPOINT_DIR = "checkpoint"


def to_jsonable(value: Any) -> Any:
    """Plain JSON values from numpy scalars/arrays and tuples (recursively)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (a temporary file, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(to_jsonable(obj), indent=2) + "\n")
    os.replace(tmp, path)


def stored_config(config: Any, leave_out: Iterable[str] = ()) -> dict:
    """A dataclass configuration as it reads back from JSON (tuples become lists), without the
    ``leave_out`` fields (those that do not change what is made: where to, how, how many)."""
    return json.loads(json.dumps(to_jsonable({k: v for k, v in asdict(config).items() if k not in set(leave_out)})))


def differing_keys(old: dict, new: dict) -> list[str]:
    """The keys whose values differ between two stored configurations, sorted."""
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file ([] when it does not exist); a torn last line (a kill in
    the middle of a write) is ignored."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out


def write_jsonl(path: Path, records: Iterable[dict]) -> None:
    """Rewrite a JSON-lines file atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(json.dumps(to_jsonable(r)) + "\n" for r in records))
    os.replace(tmp, path)


def append_jsonl(path: Path, record: dict) -> None:
    """Append one record to a JSON-lines file."""
    with Path(path).open("a") as fh:
        fh.write(json.dumps(to_jsonable(record)) + "\n")
        fh.flush()


class RunFolder:
    """The files of one run (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def iterations_path(self) -> Path:
        return self.path / "iterations.jsonl"

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.json"

    @property
    def captures_dir(self) -> Path:
        return self.path / "captures"

    def create(self, config: dict) -> None:
        """Make the folder and write ``config.json``."""
        self.path.mkdir(parents=True, exist_ok=True)
        self.captures_dir.mkdir(exist_ok=True)
        write_json(self.config_path, config)

    def read_config(self) -> dict:
        if not self.config_path.exists():
            raise FileNotFoundError(f"{self.path} is not a run folder (no config.json): start a run with "
                                    "`python -m actnerf_lite run` or point --out at an existing run")
        return json.loads(self.config_path.read_text())

    def records(self) -> list[dict]:
        return read_jsonl(self.iterations_path)

    @property
    def finished(self) -> bool:
        return self.metrics_path.exists()

    # ------------------------------------------------------------------ checkpoints
    def _ckpt_root(self) -> Path:
        return self.path / CHECKPOINT_DIR

    def latest_checkpoint(self) -> Path | None:
        """The newest complete checkpoint folder, or None."""
        latest = self._ckpt_root() / "LATEST"
        if not latest.exists():
            return None
        folder = self._ckpt_root() / latest.read_text().strip()
        return folder if folder.is_dir() else None

    def save_checkpoint(self, name: str, learner_state: dict, arrays: dict[str, np.ndarray], state: dict) -> Path:
        """Write a checkpoint atomically and make it the latest; older ones are removed."""
        import torch

        root = self._ckpt_root()
        root.mkdir(parents=True, exist_ok=True)
        tmp = root / f"{name}.tmp"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        torch.save(learner_state, tmp / "learner.pt")
        np.savez(tmp / "arrays.npz", **arrays)
        write_json(tmp / "state.json", state)
        final = root / name
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
        pointer = root / "LATEST.tmp"
        pointer.write_text(name + "\n")
        os.replace(pointer, root / "LATEST")
        for old in root.iterdir():
            if old.is_dir() and old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        return final

    def load_checkpoint(self) -> tuple[dict, dict[str, np.ndarray], dict] | None:
        """(learner state, arrays, loop state) of the latest checkpoint, or None."""
        import torch

        folder = self.latest_checkpoint()
        if folder is None:
            return None
        try:
            learner_state = torch.load(folder / "learner.pt", map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unpickling failure means the same thing
            raise ValueError(f"{folder / 'learner.pt'} is not a checkpoint written by this kit "
                             f"(refused to unpickle it: {type(exc).__name__})") from exc
        with np.load(folder / "arrays.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        state = json.loads((folder / "state.json").read_text())
        return learner_state, arrays, state

    def save_model(self, learner_state: dict, name: str = "model.pt") -> Path:
        """Save a learner's state for later use (its optimiser state left out: a finished model
        is rendered, not trained further), atomically."""
        import torch

        state = {k: v for k, v in learner_state.items() if k != "optimizer"}
        tmp = self.path / f"{name}.tmp"
        torch.save(state, tmp)
        os.replace(tmp, self.path / name)
        return self.path / name

    def drop_checkpoint(self) -> None:
        """After a run ends: remove the resumable state (the final model is ``model.pt``)."""
        shutil.rmtree(self._ckpt_root(), ignore_errors=True)


def run_name(object_name: str, policy: str, flip: bool, seed: int) -> str:
    """``<object>_<policy>[_flip]_s<seed>``."""
    return f"{object_name}_{policy}{'_flip' if flip else ''}_s{seed}"


#: The files of a run folder that its tables and curves are built from (a few kB).
SUMMARY_FILES: tuple[str, ...] = ("config.json", "iterations.jsonl", "metrics.json", "curves.png")


def export_summaries(src_root: str | Path, dst_root: str | Path) -> list[Path]:
    """Copy the summary files (:data:`SUMMARY_FILES`) of every finished run under ``src_root``
    to ``dst_root``: a results set small enough to share or commit, from which ``reproduce
    ... --no-run`` rebuilds the tables and figures (models and captures stay behind)."""
    out = []
    for src in sorted(Path(src_root).iterdir()):
        if not (src / "metrics.json").exists():
            continue
        dst = Path(dst_root) / src.name
        dst.mkdir(parents=True, exist_ok=True)
        for name in SUMMARY_FILES:
            if (src / name).exists():
                shutil.copy2(src / name, dst / name)
        out.append(dst)
    return out
