"""Teaching with the kit: student notebooks generated from the instructor's, and their grading.

* :mod:`~actnerf_lite.teach.student`: the student version of a notebook (each region between
  nbgrader-style ``### BEGIN SOLUTION`` / ``### END SOLUTION`` markers becomes a stub raising
  ``NotImplementedError`` with a hint, outputs cleared, cells tagged ``solution-only`` dropped);
* :mod:`~actnerf_lite.teach.grade`: runs a folder of notebooks (nbclient) and scores each exercise
  by its check cell (a ``check_<name>(answer)`` of :mod:`actnerf_lite.teach.exercises`);
* :mod:`~actnerf_lite.teach.exercises`: the exercises' checks, one module per notebook, and their
  index;
* :mod:`~actnerf_lite.teach.figures`: heat maps scaled at a high percentile, with a colour bar.

The command line wraps the first two: ``python -m actnerf_lite teach student|check``. Nothing here
imports torch or MuJoCo; the markers stay nbgrader-compatible, so a course can move to nbgrader.
"""
