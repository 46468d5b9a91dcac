"""A run's folder on disk: written as the run goes, resumable after a kill.

Layout of ``runs/<object>_<policy>[_flip]_s<seed>/`` (see :func:`run_name`)::

    config.json         the run's settings (a LoopConfig as a dict) and the kit's version
    iterations.jsonl    one JSON object per finished iteration (iteration 0: the initial model)
    captures/           every training image as a PNG, its object mask, and captures.jsonl
                        (iteration, arm, camera pose in the world and in the object frame)
    checkpoint/         the newest complete checkpoint, iteration_<k>/: the learner (tensors and
                        plain values, learner.pt), the dataset and the workcell's arrays
                        (arrays.npz), the loop's state (state.json) and manifest.json (every
                        file's size and SHA-256)
    metrics.json        at the end: final PSNR split, F-score, cost, seconds per phase
    model.pt            the final learner (before_flip.pt: the learner just before the flip)
    episode.npz         the workcell's joint positions after every robot action (for replays)
    curves.png          PSNR exposed / unexposed and cumulative cost against the iteration
    replay.html         a static Meshcat page that replays the episode offline

A checkpoint is written beside the previous one into a temporary folder (``<name>.tmp``), its
files and the folder synced to disk, then renamed to its name (atomic); only then are older
checkpoints removed. A kill at any moment thus leaves the previous checkpoint whole: a run loses
at most the iteration in progress, and a resume takes the newest complete checkpoint, ignores
(and removes) a half-written one, and refuses, with the damaged file's name and without changing
anything, a checkpoint whose files no longer match their manifest. Nothing is pickled:
``torch.load(weights_only=True)``, ``np.load`` without pickles and JSON read the files back, so
opening someone else's run folder cannot run code.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

CHECKPOINT_DIR = "checkpoint"
#: Written last into a checkpoint folder, before the rename that completes it: each file's size and SHA-256.
MANIFEST = "manifest.json"
#: Test hook (tests/test_checkpoints.py): set to a checkpoint's name, the process kills itself
#: (SIGKILL) halfway through writing that checkpoint's arrays.npz.
KILL_HOOK_ENV = "ACTNERF_TEST_SIGKILL_IN_CHECKPOINT"
_TMP = ".tmp"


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
        """The run's ``config.json`` (a clear error when there is none or it is damaged)."""
        if not self.config_path.exists():
            raise FileNotFoundError(f"{self.path} is not a run folder (no config.json): start a run with "
                                    "`python -m actnerf_lite run` or point --out at an existing run")
        try:
            return json.loads(self.config_path.read_text())
        except ValueError as exc:
            raise ValueError(f"{self.config_path} is damaged (not valid JSON); nothing in {self.path} "
                             "was changed") from exc

    def records(self) -> list[dict]:
        return read_jsonl(self.iterations_path)

    @property
    def finished(self) -> bool:
        return self.metrics_path.exists()

    # ------------------------------------------------------------------ checkpoints
    def _ckpt_root(self) -> Path:
        return self.path / CHECKPOINT_DIR

    def latest_checkpoint(self) -> Path | None:
        """The newest complete checkpoint folder, or None (a half-written ``.tmp`` never counts)."""
        root = self._ckpt_root()
        if not root.is_dir():
            return None
        complete = [p for p in root.iterdir()
                    if p.is_dir() and not p.name.endswith(_TMP) and (p / MANIFEST).is_file()]
        if complete:
            return max(complete, key=_checkpoint_order)
        latest = root / "LATEST"  # a folder written by an earlier version of the kit
        if not latest.is_file():
            return None
        folder = root / latest.read_text().strip()
        return folder if folder.is_dir() else None

    def save_checkpoint(self, name: str, learner_state: dict, arrays: dict[str, np.ndarray], state: dict) -> Path:
        """Write a checkpoint beside the previous one (a temporary folder, synced, renamed) and
        then remove the older ones and any half-written temporary; returns its folder."""
        import torch

        root = self._ckpt_root()
        root.mkdir(parents=True, exist_ok=True)
        _remove_partial(root)
        tmp = root / f"{name}{_TMP}"
        tmp.mkdir()
        torch.save(learner_state, tmp / "learner.pt")
        np.savez(tmp / "arrays.npz", **arrays)
        _kill_hook(name, tmp / "arrays.npz")
        (tmp / "state.json").write_text(json.dumps(to_jsonable(state), indent=2) + "\n")
        files = {p.name: {"bytes": p.stat().st_size, "sha256": _sha256(p)} for p in sorted(tmp.iterdir())}
        (tmp / MANIFEST).write_text(json.dumps({"checkpoint": name, "files": files}, indent=2) + "\n")
        for p in tmp.iterdir():
            _fsync(p)
        _fsync(tmp)
        final = root / name
        if final.exists():  # the same checkpoint written again: the old one goes aside, then away
            os.replace(final, root / f"{name}.old{_TMP}")
        os.replace(tmp, final)
        _fsync(root)
        for old in root.iterdir():  # older checkpoints (and an earlier version's LATEST)
            if old != final:
                _remove(old)
        return final

    def load_checkpoint(self) -> tuple[dict, dict[str, np.ndarray], dict] | None:
        """(learner state, arrays, loop state) of the newest complete checkpoint, or None when
        there is none and no iteration was recorded (a run killed before its first checkpoint).

        Raises:
            ValueError: the checkpoint is truncated or damaged, or missing although iterations
                were recorded; the message names the file, and nothing in the folder is changed.
        """
        import torch

        folder = self.latest_checkpoint()
        if folder is None:
            n = len(self.records())
            if n:
                raise ValueError(f"cannot resume: {self._ckpt_root()} holds no complete checkpoint, though "
                                 f"{self.iterations_path} records {n} finished iterations; "
                                 f"{_UNCHANGED.format(self.path)}")
            return None
        self._verify(folder)
        try:
            learner_state = torch.load(folder / "learner.pt", map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - a refused unpickling, or a torn file (no manifest to tell)
            if type(exc).__name__ == "UnpicklingError":
                raise ValueError(f"{folder / 'learner.pt'} is not a checkpoint written by this kit "
                                 f"(refused to unpickle it: {type(exc).__name__})") from exc
            raise self._damaged(folder / "learner.pt", f"not a readable torch file: {type(exc).__name__}") from exc
        try:
            with np.load(folder / "arrays.npz", allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001 - a torn zip raises one of many errors
            raise self._damaged(folder / "arrays.npz", f"not a readable .npz: {type(exc).__name__}") from exc
        try:
            state = json.loads((folder / "state.json").read_text())
        except (OSError, ValueError) as exc:
            raise self._damaged(folder / "state.json", "not valid JSON") from exc
        _remove_partial(self._ckpt_root())
        return learner_state, arrays, state

    def _damaged(self, file: Path, why: str) -> ValueError:
        return ValueError(f"cannot resume from {file}: it is damaged ({why}); {_UNCHANGED.format(self.path)}")

    def _verify(self, folder: Path) -> None:
        """Check every file of a checkpoint against its manifest (size, then SHA-256)."""
        manifest = folder / MANIFEST
        if not manifest.exists():
            return  # written by an earlier version of the kit: nothing to check against
        try:
            files = json.loads(manifest.read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise self._damaged(manifest, "not a valid manifest") from exc
        for name, entry in files.items():
            file = folder / name
            if not file.is_file():
                raise ValueError(f"cannot resume from {folder}: {name} is missing; {_UNCHANGED.format(self.path)}")
            size = file.stat().st_size
            if size != entry["bytes"]:
                raise ValueError(f"cannot resume from {file}: it is truncated or damaged ({size} bytes, "
                                 f"{entry['bytes']} written); {_UNCHANGED.format(self.path)}")
            if _sha256(file) != entry["sha256"]:
                raise self._damaged(file, "its SHA-256 differs from the one written")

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


_UNCHANGED = "nothing in {} was changed (start the run again with another --out)"


def _checkpoint_order(path: Path) -> tuple[int, str]:
    """Checkpoints sort by their trailing number (``iteration_<k>``), then by name."""
    m = re.search(r"(\d+)$", path.name)
    return (int(m.group(1)) if m else -1, path.name)


def _remove_partial(root: Path) -> None:
    """Remove the temporaries (``*.tmp``) of checkpoint writes that a kill interrupted."""
    for p in root.glob(f"*{_TMP}"):
        _remove(p)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync(path: Path) -> None:
    """Flush a file's (or a folder's entries') data to disk; a no-op where folders cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _kill_hook(name: str, file: Path) -> None:
    """Test hook (:data:`KILL_HOOK_ENV`): cut ``file`` to half its bytes, as a write cut short,
    and die by SIGKILL."""
    if os.environ.get(KILL_HOOK_ENV) == name:
        os.truncate(file, file.stat().st_size // 2)
        os.kill(os.getpid(), signal.SIGKILL)


def run_name(object_name: str, policy: str, flip: bool, seed: int) -> str:
    """``<object>_<policy>[_flip]_s<seed>``."""
    return f"{object_name}_{policy}{'_flip' if flip else ''}_s{seed}"


#: The files of a run folder that its tables and curves are built from (a few kB).
SUMMARY_FILES: tuple[str, ...] = ("config.json", "iterations.jsonl", "metrics.json", "curves.png")


def export_summaries(src_root: str | Path, dst_root: str | Path) -> list[Path]:
    """Copy the summary files (:data:`SUMMARY_FILES`) of every finished run under ``src_root``
    to ``dst_root``: a results set small enough to share or commit, from which ``reproduce <table>
    --no-run`` rebuilds the tables and figures (models and captures stay behind)."""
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
