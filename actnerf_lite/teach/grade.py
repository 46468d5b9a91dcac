"""Run a folder of notebooks and score each exercise by its check cell.

Each notebook runs top to bottom in a fresh kernel (nbclient, errors allowed so that one wrong
answer does not hide the others). A check cell (``check_<name>(answer)``) scores its exercise:

* ``passed``: it ran without an error;
* ``not done``: ``NotImplementedError`` (the student stub is still there; its message is the
  stub's hint, withheld with ``hints=False``);
* ``wrong``: the check raised :class:`actnerf_lite.teach.exercises.CheckFailed` (its message says why);
* ``error``: any other error (e.g. an earlier cell failed and a name is missing);
* ``not run``: the notebook stopped before it (a cell ran past the timeout).

``exercises_only`` runs only the ``## Exercises`` section (its first cell imports what it needs):
seconds per notebook instead of minutes; :func:`select_notebooks` picks some notebooks of a folder
by file name, stem or number. The kernels import the same kit as the grader (its folder goes
first on their ``PYTHONPATH``) and run with CurveZMQ transport encryption where jupyter_client
and pyzmq offer it, so that ipykernel has no plain-TCP warning to print.
"""
from __future__ import annotations

import os
import shutil
import textwrap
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


def kit_root() -> Path:
    """The folder that holds the ``actnerf_lite`` package the grader runs from."""
    return Path(__file__).resolve().parents[2]


@contextmanager
def _environment(fast: bool):
    """For the kernels started inside: ``ACTNERF_FAST=1`` when ``fast``, no progress widgets, and
    this kit first on ``PYTHONPATH`` (the checks compare with the kit that grades them)."""
    saved = {k: os.environ.get(k) for k in ("ACTNERF_FAST", "TQDM_DISABLE", "PYTHONPATH")}
    if fast:
        os.environ["ACTNERF_FAST"] = "1"
    os.environ.setdefault("TQDM_DISABLE", "1")
    paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(kit_root()) not in paths:
        os.environ["PYTHONPATH"] = os.pathsep.join([str(kit_root()), *paths])
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _kernel_config():
    """nbclient's configuration for the kernel manager: CurveZMQ keys for the kernel's sockets
    (``transport_encryption="auto"``: where the kernelspec declares support, as ipykernel >= 7 does)
    when this jupyter_client has the setting and pyzmq has CurveZMQ. Without it ipykernel warns,
    once per kernel, that it runs over TCP without encryption."""
    import zmq
    from jupyter_client.manager import KernelManager
    from traitlets.config import Config

    cfg = Config()
    if KernelManager.class_traits().get("transport_encryption") is not None and zmq.has("curve"):
        cfg.KernelManager.transport_encryption = "auto"
    return cfg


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
    client = NotebookClient(nb, timeout=timeout, allow_errors=True, kernel_name="python3", config=_kernel_config(),
                            resources={"metadata": {"path": str(path.parent.resolve())}})
    with _environment(fast):
        try:
            client.execute()
        except (CellTimeoutError, DeadKernelError) as exc:
            first = next((line for line in str(exc).splitlines() if line.strip()), "")
            nb.metadata["teach_stopped"] = f"{type(exc).__name__}: {first}"
    return nb


def score(nb, notebook: str, hints: bool = True) -> list[Score]:
    """Score each check cell of an executed notebook (see the module docstring); ``hints=False``
    leaves the stubs' hints out of the "not done" scores."""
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
            out.append(Score(notebook, name, "not done", err.get("evalue", "") if hints else ""))
        elif err["ename"] == "CheckFailed":
            out.append(Score(notebook, name, "wrong", err.get("evalue", "")))
        else:
            out.append(Score(notebook, name, "error", f"{err['ename']}: {err.get('evalue', '')}"))
    return out


def notebook_number(path: Path) -> str:
    """The number a notebook's name starts with (``03`` for ``03_segmentation_effect.ipynb``), or ""."""
    head = path.stem.split("_", 1)[0]
    return head if head.isdigit() else ""


def select_notebooks(folder: str | Path, names: list[str] | None = None) -> list[Path]:
    """The notebooks of ``folder`` (sorted), or those that ``names`` give, each by its file name
    (``03_segmentation_effect.ipynb``), its stem (``03_segmentation_effect``) or its number
    (``03`` or ``3``). A name that matches none (or several) is a ValueError listing the valid names."""
    folder = Path(folder)
    paths = sorted(folder.glob("*.ipynb"))
    if not paths:
        raise FileNotFoundError(f"no notebooks (*.ipynb) in {folder}")
    if not names:
        return paths

    def matches(name: str, p: Path) -> bool:
        number = notebook_number(p)
        return name in (p.name, p.stem) or (name.isdigit() and number != "" and int(name) == int(number))

    valid = ", ".join(f"{p.name} ({notebook_number(p)})" if notebook_number(p) else p.name for p in paths)
    chosen: list[Path] = []
    for raw in names:
        name = raw.strip()
        found = [p for p in paths if matches(name, p)]
        if len(found) != 1:
            what = "matches several notebooks" if found else "is not a notebook"
            raise ValueError(f"--notebook {raw!r} {what} in {folder}; give a file name, its stem or its number. "
                             f"The notebooks there: {valid}")
        if found[0] not in chosen:
            chosen.append(found[0])
    return sorted(chosen)


#: Where a report line's message starts, and its indent when it goes below the line.
_COLUMNS = (32, 22, 9)
_INDENT = " " * 4


def report_width() -> int:
    """The width of the report: the terminal's, between 72 and 120 columns."""
    return max(72, min(120, shutil.get_terminal_size((100, 24)).columns))


def format_score(s: Score, width: int | None = None) -> str:
    """One exercise's report: notebook, exercise and status on a line, then the whole message
    (without the exercise's name in front), wrapped at word boundaries and indented."""
    a, b, c = _COLUMNS
    line = f"{s.notebook:{a}s} {s.exercise:{b}s} {s.status:{c}s}".rstrip()
    message = s.message.strip()
    if message.startswith(f"{s.exercise}: "):
        message = message[len(s.exercise) + 2:]
    return line + ("\n" + wrap(message, width) if message else "")


def wrap(message: str, width: int | None = None) -> str:
    """A message wrapped at word boundaries (never inside a word) to ``width`` columns, indented;
    its own line breaks are kept."""
    width = width or report_width()
    return "\n".join(textwrap.fill(par, width, initial_indent=_INDENT, subsequent_indent=_INDENT,
                                    break_long_words=False, break_on_hyphens=False) if par.strip() else ""
                      for par in message.splitlines())


def check_folder(folder: str | Path, fast: bool = False, timeout: int = 1800, exercises_only: bool = False,
                 report=print, notebooks: list[str] | None = None, hints: bool = True,
                 width: int | None = None) -> list[Score]:
    """Run the notebooks in ``folder`` (all, sorted, or those :func:`select_notebooks` picks by
    ``notebooks``) and score their exercises; ``report`` gets each exercise's report as it goes
    (:func:`format_score`; None: silent). ``hints=False`` withholds the stubs' hints."""
    paths = select_notebooks(folder, notebooks)
    scores: list[Score] = []
    for p in paths:
        nb = execute(p, fast, timeout, exercises_only)
        found = score(nb, p.stem, hints)
        others = [e for e in cell_errors(nb) if e.role == "other"]
        if report is not None:
            for s in found:
                report(format_score(s, width))
            for e in others:
                report(format_score(Score(p.stem, f"(cell {e.index})", "failed", f"{e.ename}: {e.evalue}"), width))
        scores.extend(found)
    return scores
