"""``python -m actnerf_lite teach``: the student version of the notebooks, and checking a student's work.

* ``teach student [--notebooks DIR] [--out DIR] [--no-hints]`` writes the student notebooks
  (solutions replaced by stubs that raise ``NotImplementedError`` with a hint, outputs cleared,
  ``solution-only`` cells dropped); a marker out of place is an error naming the notebook and the cell.
* ``teach check DIR [--notebook NAME ...] [--fast] [--exercises-only] [--no-hints]`` runs a
  student's notebooks (all, or those named by file name, stem or number) and prints a score per
  exercise (passed / not done / wrong, with the check's whole message).

``--no-hints`` (or ``ACTNERF_NO_HINTS=1`` in the environment) withholds the hints: the stubs get
none, and the check prints none for an exercise not done.
"""
from __future__ import annotations

import argparse
from pathlib import Path

HELP = "Write the student version of the notebooks (teach student) or run and score a student's (teach check)."
DEFAULT_OUT = "runs/student_notebooks"


def kit_notebooks() -> Path:
    """The instructor notebooks next to the installed package (an editable install or a clone)."""
    return Path(__file__).resolve().parents[2] / "notebooks"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from actnerf_lite.teach.student import HINTS_ENV

    no_hints = (f"withhold the hints (an instructor's switch; the same as {HINTS_ENV}=1 in the environment)")
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    s = sub.add_parser("student", help="write the student notebooks", description="Write the student notebooks: "
                       "solutions become NotImplementedError stubs with a hint (which equation or section to read), "
                       "outputs cleared, cells tagged 'solution-only' dropped.")
    s.add_argument("--notebooks", default=None, help="the instructor's notebooks (default: the kit's notebooks/)")
    s.add_argument("--out", default=DEFAULT_OUT, help=f"where to write them (default {DEFAULT_OUT}, ignored by git)")
    s.add_argument("--no-hints", action="store_true", help=f"write stubs without hints: {no_hints}")
    s.add_argument("--json", action="store_true", help="print the results as one JSON object on the last line")
    c = sub.add_parser("check", help="run a student's notebooks and score each exercise",
                       description="Run the notebooks in DIR (each in a fresh kernel, top to bottom) and score each "
                       "exercise by its check cell; a wrong answer's message says what is wrong and, where it can, "
                       "which step first differs from the kit's.")
    c.add_argument("dir", help="the folder of notebooks to run")
    c.add_argument("--notebook", action="append", metavar="NAME", default=None,
                   help="check only this notebook: its file name, stem or number (e.g. 03_segmentation_effect.ipynb, "
                   "03_segmentation_effect or 03); repeat for several")
    c.add_argument("--fast", action="store_true", help="run in the fast mode (ACTNERF_FAST=1): seconds per notebook")
    c.add_argument("--exercises-only", action="store_true",
                   help="run only each notebook's '## Exercises' section (seconds; the checks need nothing else)")
    c.add_argument("--no-hints", action="store_true", help=f"print no hint for an exercise not done: {no_hints}")
    c.add_argument("--timeout", type=int, default=1800, help="seconds one cell may run (default 1800)")
    c.add_argument("--json", action="store_true", help="print the results as one JSON object on the last line")


def run(args: argparse.Namespace) -> dict:
    if args.action == "student":
        from actnerf_lite.teach.student import hints_wanted, write_student_version

        src = Path(args.notebooks) if args.notebooks else kit_notebooks()
        if not src.is_dir():
            raise FileNotFoundError(f"no notebooks at {src}: the notebooks come with a clone of the kit, not with "
                                    "pip install; give the instructor's notebooks with --notebooks DIR")
        written = write_student_version(src, args.out, hints=hints_wanted(args.no_hints))
        if not args.json:
            for p in written:
                print(p)
        return {"notebooks": len(written), "out": str(args.out), "from": str(src)}
    from actnerf_lite.teach.grade import check_folder, select_notebooks
    from actnerf_lite.teach.student import hints_wanted

    if not Path(args.dir).is_dir():
        raise FileNotFoundError(f"{args.dir} is not a folder: pass the folder that holds the notebooks")
    chosen = select_notebooks(args.dir, args.notebook)  # a wrong name fails here, before any kernel starts
    scores = check_folder(args.dir, fast=args.fast, timeout=args.timeout, exercises_only=args.exercises_only,
                          report=None if args.json else print, notebooks=args.notebook,
                          hints=hints_wanted(args.no_hints))
    passed = sum(s.passed for s in scores)
    result = {"notebooks": len(chosen), "passed": passed, "exercises": len(scores), "score": f"{passed}/{len(scores)}"}
    for status in ("not done", "wrong", "error", "not run"):
        result[status.replace(" ", "_")] = sum(s.status == status for s in scores)
    if args.json:
        result["per_exercise"] = [s.__dict__ for s in scores]
    return result
