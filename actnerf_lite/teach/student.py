"""The student version of the instructor's notebooks.

An exercise is a code cell holding its solution between nbgrader-style markers, followed by a
check cell that calls ``check_<name>(answer)`` (its notebook's module of :mod:`actnerf_lite.teach.exercises`)::

    def compositing_weights(sigma, delta):
        ### BEGIN SOLUTION
        ...
        ### END SOLUTION

In the student version every such region becomes ``raise NotImplementedError("<name>: <hint>")``
at the marker's indentation (so the function is still defined and the check cell reports "not
done"); in a markdown cell it becomes "YOUR ANSWER HERE". The hint is the exercise's nudge (which
equation or section to read); ``hints=False`` (``teach student --no-hints``, or
``ACTNERF_NO_HINTS=1``: :func:`hints_wanted`) writes stubs without one. Outputs and execution counts are
cleared and cells tagged ``solution-only`` dropped. A marker out of place (a BEGIN without an END,
an END without a BEGIN, a BEGIN inside a region) is a :class:`MarkerError` naming the notebook and
the cell. The same input always gives the same bytes.
"""
from __future__ import annotations

import copy
import os
import re
from pathlib import Path

BEGIN = "### BEGIN SOLUTION"
END = "### END SOLUTION"
SOLUTION_ONLY = "solution-only"
#: A check cell calls ``check_<name>(...)``.
CHECK_CALL = re.compile(r"\bcheck_(\w+)\s*\(")
MARKDOWN_STUB = "YOUR ANSWER HERE"
GENERIC_HINT = "write your answer here"
#: Set to 1 (or true / yes / on) to withhold the hints: from the stubs that ``teach student``
#: writes and from what ``teach check`` prints.
HINTS_ENV = "ACTNERF_NO_HINTS"


def hints_wanted(no_hints: bool = False) -> bool:
    """Whether to give the hints: not when ``no_hints`` (``--no-hints``) or :data:`HINTS_ENV` is set."""
    return not (no_hints or os.environ.get(HINTS_ENV, "").strip().lower() in ("1", "true", "yes", "on"))


class MarkerError(ValueError):
    """A solution marker out of place; the message names the notebook and the cell."""


def check_name(cell) -> str | None:
    """The exercise a check cell checks (``check_<name>(``), or None for any other cell."""
    if cell.get("cell_type") != "code":
        return None
    m = CHECK_CALL.search(cell.get("source", ""))
    return m.group(1) if m else None


def is_solution_cell(cell) -> bool:
    """Whether a cell holds a solution region."""
    return BEGIN in cell.get("source", "")


def tags(cell) -> list[str]:
    return list(cell.get("metadata", {}).get("tags", []))


def stub_source(source: str, hint: str, where: str, markdown: bool = False) -> str:
    """``source`` with each solution region replaced by a stub (see the module docstring);
    ``where`` names the notebook and cell in a :class:`MarkerError`."""
    out: list[str] = []
    begin_line = None
    for n, line in enumerate(source.split("\n"), start=1):
        stripped = line.strip()
        if stripped.startswith(BEGIN):
            if begin_line is not None:
                raise MarkerError(f"{where}: '{BEGIN}' on line {n} inside the region opened on line {begin_line} "
                                  f"(close it with '{END}' first)")
            begin_line = n
            indent = line[:len(line) - len(line.lstrip())]
            out.append(MARKDOWN_STUB if markdown else f"{indent}raise NotImplementedError({hint!r})")
        elif stripped.startswith(END):
            if begin_line is None:
                raise MarkerError(f"{where}: '{END}' on line {n} without a '{BEGIN}' before it")
            begin_line = None
        elif begin_line is None:
            out.append(line)
    if begin_line is not None:
        raise MarkerError(f"{where}: '{BEGIN}' on line {begin_line} has no '{END}'")
    return "\n".join(out)


def _hint(cells: list, i: int, hints: bool = True) -> str:
    """The stub's message for the exercise that the first check cell after cell ``i`` checks: its
    name and its hint (:data:`GENERIC_HINT` when ``hints`` is False or it has none)."""
    from actnerf_lite.teach.exercises import EXERCISES

    for cell in cells[i + 1:]:
        name = check_name(cell)
        if name is not None:
            e = EXERCISES.get(name)
            return f"{name}: {e.hint}" if e and hints else f"{name}: {GENERIC_HINT}"
        if is_solution_cell(cell):
            break
    return GENERIC_HINT


def _clean(cell) -> None:
    if cell["cell_type"] == "code":
        cell["outputs"] = []
        cell["execution_count"] = None
    cell.get("metadata", {}).pop("execution", None)


def student_notebook(nb, name: str = "notebook", hints: bool = True):
    """The student version of a notebook (an ``nbformat`` node; the input is not changed); its
    stubs carry the exercises' hints unless ``hints`` is False."""
    nb = copy.deepcopy(nb)
    cells = []
    for i, cell in enumerate(nb.cells):
        if SOLUTION_ONLY in tags(cell):
            continue
        where = f"{name}, cell {i}" + (f" (id {cell['id']})" if cell.get("id") else "")
        source = cell.get("source", "")
        if is_solution_cell(cell) or END in source:
            cell["source"] = stub_source(source, _hint(nb.cells, i, hints), where,
                                         markdown=cell["cell_type"] == "markdown")
        _clean(cell)
        cells.append(cell)
    nb.cells = cells
    nb.metadata.pop("widgets", None)
    return nb


def write_student_version(src: str | Path, out: str | Path, hints: bool = True) -> list[Path]:
    """Write the student version of every ``*.ipynb`` in ``src`` to ``out`` (created); returns
    the written paths. Every notebook is checked before any is written; ``hints=False`` writes
    stubs without the exercises' hints."""
    import nbformat

    src, out = Path(src), Path(out)
    paths = sorted(src.glob("*.ipynb"))
    if not paths:
        raise FileNotFoundError(f"no notebooks (*.ipynb) in {src}: pass the instructor's notebooks folder")
    if out.resolve() == src.resolve():
        raise ValueError(f"the student version would overwrite the instructor's notebooks in {src}: "
                         "choose another --out folder")
    texts = {}
    for p in paths:
        nb = nbformat.read(p, as_version=4)
        texts[p.name] = nbformat.writes(student_notebook(nb, f"{src.name}/{p.name}", hints)) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, text in texts.items():
        (out / fname).write_text(text, encoding="utf-8")
        written.append(out / fname)
    return written
