"""Run a folder of notebooks and score each exercise by its check cell.

Each notebook runs top to bottom in a fresh kernel (nbclient, errors allowed so that one wrong
answer does not hide the others). A check cell (``check_<name>(answer)``) scores its exercise:

* ``passed``: it ran without an error;
* ``not done``: ``NotImplementedError`` (the student stub is still there);
* ``wrong``: the check raised :class:`actnerf_lite.teach.exercises.CheckFailed` (its message says why);
* ``error``: any other error (e.g. an earlier cell failed and a name is missing);
* ``not run``: the notebook stopped before it (a cell ran past the timeout).

``exercises_only`` runs only the ``## Exercises`` section (its first cell imports what it needs):
seconds per notebook instead of minutes.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from actnerf_lite.teach.student import check_name, is_solution_cell

EXERCISES_HEADING = "## Exercises"


@dataclass
class Score:
    """The outcome of one exercise in one notebook."""

    notebook: str
    exercise: str
    status: str  # passed, not done, wrong, error, not run
    message: str = ""

    @property
    def passed(self) -> bool:
        return self.status == "passed"


@dataclass
class CellError:
    """An error a cell raised: its index, its role (exercise, check or other), the exception."""

    index: int
    role: str
    ename: str
    evalue: str


def exercises_start(nb) -> int:
    """Index of the markdown cell with the ``## Exercises`` heading (ValueError when there is none)."""
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "markdown" and any(line.strip() == EXERCISES_HEADING for line in cell.source.splitlines()):
            return i
    raise ValueError(f"the notebook has no '{EXERCISES_HEADING}' section")


def role(cell) -> str:
    """"exercise" (holds a solution region), "check" (calls check_<name>) or "other"."""
    if is_solution_cell(cell):
        return "exercise"
    return "check" if check_name(cell) else "other"


def cell_errors(nb) -> list[CellError]:
    """The errors an executed notebook's cells raised."""
    out = []
    for i, cell in enumerate(nb.cells):
        for o in cell.get("outputs", []) if cell.cell_type == "code" else []:
            if o.get("output_type") == "error":
                out.append(CellError(i, role(cell), o.get("ename", ""), o.get("evalue", "")))
    return out


@contextmanager
def _environment(fast: bool):
    """``ACTNERF_FAST=1`` (and no progress widgets) for the kernels started inside."""
    saved = {k: os.environ.get(k) for k in ("ACTNERF_FAST", "TQDM_DISABLE")}
    if fast:
        os.environ["ACTNERF_FAST"] = "1"
    os.environ.setdefault("TQDM_DISABLE", "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def execute(path: str | Path, fast: bool = False, timeout: int = 1800, exercises_only: bool = False):
    """Run a notebook in a fresh kernel, errors allowed, in its own folder; returns the executed
    notebook (the file is not changed)."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    if exercises_only:
        nb.cells = nb.cells[exercises_start(nb):]
    client = NotebookClient(nb, timeout=timeout, allow_errors=True, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent.resolve())}})
    with _environment(fast):
        try:
            client.execute()
        except (CellTimeoutError, DeadKernelError) as exc:
            nb.metadata["teach_stopped"] = f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
    return nb


def score(nb, notebook: str) -> list[Score]:
    """Score each check cell of an executed notebook (see the module docstring)."""
    out = []
    for cell in nb.cells:
        name = check_name(cell)
        if name is None:
            continue
        err = next((o for o in cell.get("outputs", []) if o.get("output_type") == "error"), None)
        if cell.get("execution_count") is None and err is None:
            out.append(Score(notebook, name, "not run", nb.metadata.get("teach_stopped", "")))
        elif err is None:
            out.append(Score(notebook, name, "passed"))
        elif err["ename"] == "NotImplementedError":
            out.append(Score(notebook, name, "not done", err.get("evalue", "")))
        elif err["ename"] == "CheckFailed":
            out.append(Score(notebook, name, "wrong", err.get("evalue", "")))
        else:
            out.append(Score(notebook, name, "error", f"{err['ename']}: {err.get('evalue', '')}"))
    return out


def check_folder(folder: str | Path, fast: bool = False, timeout: int = 1800, exercises_only: bool = False,
                 report=print) -> list[Score]:
    """Run every notebook in ``folder`` (sorted) and score its exercises; ``report`` gets one
    line per exercise as it goes (None: silent)."""
    folder = Path(folder)
    paths = sorted(folder.glob("*.ipynb"))
    if not paths:
        raise FileNotFoundError(f"no notebooks (*.ipynb) in {folder}")
    scores: list[Score] = []
    for p in paths:
        nb = execute(p, fast, timeout, exercises_only)
        found = score(nb, p.stem)
        others = [e for e in cell_errors(nb) if e.role == "other"]
        if report is not None:
            for s in found:
                note = f"  {s.message.splitlines()[0][:160]}" if s.message else ""
                report(f"{s.notebook:32s} {s.exercise:22s} {s.status:9s}{note}".rstrip())
            for e in others:
                report(f"{p.stem:32s} {'(cell ' + str(e.index) + ')':22s} {'failed':9s}  {e.ename}: {e.evalue[:120]}")
        scores.extend(found)
    return scores
