"""Teaching with the kit: student notebooks generated from the instructor's, and their grading.

* :mod:`~actnerf_lite.teach.student`: the student version of a notebook (each region between
  nbgrader-style ``### BEGIN SOLUTION`` / ``### END SOLUTION`` markers becomes a stub raising
  ``NotImplementedError`` with a hint, outputs cleared, cells tagged ``solution-only`` dropped);
* :mod:`~actnerf_lite.teach.grade`: runs a folder of notebooks (nbclient) and scores each exercise
  by its check cell (``actnerf_lite.teach.exercises.check_<name>(answer)``);
* :mod:`~actnerf_lite.teach.figures`: heat maps scaled at a high percentile, with a colour bar.

The command line wraps the first two: ``python -m actnerf_lite teach student|check``. Nothing here
imports torch or MuJoCo; the markers stay nbgrader-compatible, so a course can move to nbgrader.
"""
