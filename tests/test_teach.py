"""The student-notebook generator, the grader (``teach check``) and the notebooks' exercises.

The generator is tested on small notebooks made here; the last tests run the kit's own notebooks:
every notebook ends with at least two checked exercises, and its generated student version, run
in the fast mode, fails only in exercise or check cells and only with NotImplementedError.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

from actnerf_lite.__main__ import main
from actnerf_lite.teach.exercises import EXERCISES, NOTEBOOK_MODULES
from actnerf_lite.teach.grade import (
    Score,
    cell_errors,
    check_folder,
    execute,
    exercises_start,
    format_score,
    role,
    score,
    select_notebooks,
)
from actnerf_lite.teach.student import (
    BEGIN,
    END,
    GENERIC_HINT,
    HINTS_ENV,
    MARKDOWN_STUB,
    MarkerError,
    check_name,
    hints_wanted,
    is_solution_cell,
    student_notebook,
    write_student_version,
)

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
#: Where the notebooks keep their run folders, relative to the notebook (``.gitignore`` has them).
OWN_RUN_FOLDERS = ("runs", "results_fast")

SOLUTION = f'''import numpy as np

def mask_iou(a, b):
    """Intersection over union."""
    {BEGIN}
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else np.logical_and(a, b).sum() / union
    {END}
'''


def _exercise_notebook(solution: str = SOLUTION) -> nbformat.NotebookNode:
    nb = new_notebook()
    out = new_output("stream", name="stdout", text="hello\n")
    nb.cells = [
        new_markdown_cell("# A notebook"),
        new_code_cell("x = 1\nprint('hello')", execution_count=3, outputs=[out]),
        new_markdown_cell("## Exercises\nWrite `mask_iou`."),
        new_code_cell(solution, execution_count=4),
        new_code_cell("from actnerf_lite.teach.exercises.segmentation import check_mask_iou\ncheck_mask_iou(mask_iou)",
                      execution_count=5, outputs=[out]),
        new_markdown_cell(f"Why is the IoU of two empty masks 1?\n\n{BEGIN}\nThey agree everywhere.\n{END}"),
        new_code_cell("print('the answer, for the instructor only')", metadata={"tags": ["solution-only"]}),
    ]
    return nb


# ---------------------------------------------------------------------------- the generator
def test_solution_becomes_a_stub_with_the_exercises_hint():
    nb = _exercise_notebook()
    st = student_notebook(nb, "demo.ipynb")
    code = st.cells[3].source
    assert "def mask_iou(a, b):" in code and '"""Intersection over union."""' in code
    assert "logical_or" not in code and "union =" not in code and BEGIN not in code and END not in code
    stub = [line for line in code.splitlines() if "NotImplementedError" in line]
    assert len(stub) == 1 and stub[0].startswith("    raise NotImplementedError(")
    assert EXERCISES["mask_iou"].hint in stub[0] and "mask_iou:" in stub[0]
    ns: dict = {}
    exec(code, ns)  # the stub still defines the function; calling it raises
    with pytest.raises(NotImplementedError, match="mask_iou"):
        ns["mask_iou"](None, None)
    assert st.cells[5].source == f"Why is the IoU of two empty masks 1?\n\n{MARKDOWN_STUB}"
    # the instructor's notebook is untouched
    assert "union = np.logical_or" in nb.cells[3].source and len(nb.cells) == 7


def test_outputs_cleared_and_solution_only_cells_dropped():
    st = student_notebook(_exercise_notebook(), "demo.ipynb")
    assert len(st.cells) == 6
    assert not any("instructor only" in c.source for c in st.cells)
    for c in st.cells:
        if c.cell_type == "code":
            assert c.outputs == [] and c.execution_count is None


@pytest.mark.parametrize("source,message", [
    (f"def f():\n    {BEGIN}\n    return 1\n", f"line 2 has no '{END}'"),
    (f"def f():\n    return 1\n    {END}\n", f"'{END}' on line 3 without a '{BEGIN}'"),
    (f"{BEGIN}\n{BEGIN}\nx = 1\n{END}\n", "inside the region opened on line 1"),
])
def test_bad_markers_name_the_notebook_and_the_cell(source, message):
    nb = _exercise_notebook(source)
    with pytest.raises(MarkerError, match=re.escape(f"demo.ipynb, cell 3 (id {nb.cells[3].id}): ") + ".*"
                       + re.escape(message)):
        student_notebook(nb, "demo.ipynb")


def test_repeated_runs_write_the_same_bytes(tmp_path):
    src = tmp_path / "instructor"
    src.mkdir()
    nbformat.write(_exercise_notebook(), src / "01_demo.ipynb")
    before = (src / "01_demo.ipynb").read_bytes()
    a = write_student_version(src, tmp_path / "a")
    b = write_student_version(src, tmp_path / "b")
    write_student_version(src, tmp_path / "a")  # over an earlier output
    assert [p.name for p in a] == [p.name for p in b] == ["01_demo.ipynb"]
    assert a[0].read_bytes() == b[0].read_bytes() == (tmp_path / "a" / "01_demo.ipynb").read_bytes()
    assert (src / "01_demo.ipynb").read_bytes() == before
    nbformat.validate(nbformat.read(a[0], as_version=4))
    with pytest.raises(ValueError, match="overwrite the instructor's notebooks"):
        write_student_version(src, src)
    with pytest.raises(FileNotFoundError, match="no notebooks"):
        write_student_version(tmp_path / "a" / "missing", tmp_path / "c")


def test_a_bad_marker_writes_nothing(tmp_path):
    src = tmp_path / "instructor"
    src.mkdir()
    nbformat.write(_exercise_notebook(), src / "01_good.ipynb")
    nbformat.write(_exercise_notebook(f"{BEGIN}\nx = 1\n"), src / "02_bad.ipynb")
    with pytest.raises(MarkerError, match="02_bad.ipynb, cell 3"):
        write_student_version(src, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_command_line_student(tmp_path, capsys):
    src = tmp_path / "instructor"
    src.mkdir()
    nbformat.write(_exercise_notebook(), src / "01_demo.ipynb")
    assert main(["teach", "student", "--notebooks", str(src), "--out", str(tmp_path / "st")]) == 0
    assert (tmp_path / "st" / "01_demo.ipynb").exists()
    nbformat.write(_exercise_notebook(f"{END}\n"), src / "01_demo.ipynb")
    assert main(["teach", "student", "--notebooks", str(src), "--out", str(tmp_path / "st")]) == 2
    assert "01_demo.ipynb, cell 3" in capsys.readouterr().err


# ------------------------------------------------------------------------------- the grader
#: An answer no check anticipates: the union counted as |A| + |B| (the overlap twice).
UNION_TWICE = SOLUTION.replace("union = np.logical_or(a, b).sum()", "union = a.sum() + b.sum()")


def test_grader_scores_passed_not_done_and_wrong(tmp_path, capfd):
    """Four copies of one exercise, run by nbclient: the solution, the stub, a known wrong answer and
    one that no check anticipates. The report gives each message whole, and the kernels print nothing."""
    nbformat.write(_exercise_notebook(), tmp_path / "01_solution.ipynb")
    nbformat.write(student_notebook(_exercise_notebook()), tmp_path / "02_stub.ipynb")
    wrong = SOLUTION.replace("np.logical_or(a, b).sum()", "a.sum()")  # divides by |A|
    nbformat.write(_exercise_notebook(wrong), tmp_path / "03_wrong.ipynb")
    nbformat.write(_exercise_notebook(UNION_TWICE), tmp_path / "04_unanticipated.ipynb")
    lines: list[str] = []
    scores = check_folder(tmp_path, exercises_only=True, report=lines.append, width=80)
    assert [(s.notebook, s.status) for s in scores] == [
        ("01_solution", "passed"), ("02_stub", "not done"), ("03_wrong", "wrong"), ("04_unanticipated", "wrong")]
    assert "divided by |A|" in scores[2].message and "mask_iou" in scores[1].message
    assert "counts the overlap twice" in scores[3].message  # a cause, not only the two numbers
    assert len(lines) == 4 and "not done" in lines[1]
    for s, text in zip(scores, lines):  # every word of every message is printed, none cut
        head, *body = text.splitlines()
        assert head.split() == [s.notebook, s.exercise, *s.status.split()]
        assert " ".join(body).split() == s.message.removeprefix(f"{s.exercise}: ").split()
        assert all(len(line) <= 80 for line in body)
    err = capfd.readouterr().err
    assert "without encryption" not in err and "WARNING" not in err, err


def test_kernels_import_the_grading_kit(monkeypatch):
    """The kernels get the grader's kit first on PYTHONPATH (and the variable back as it was after)."""
    from actnerf_lite.teach.grade import _environment, kit_root

    assert (kit_root() / "actnerf_lite" / "teach" / "grade.py").is_file()
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    with _environment(fast=True):
        assert os.environ["PYTHONPATH"].split(os.pathsep) == [str(kit_root()), "/elsewhere"]
        assert os.environ["ACTNERF_FAST"] == "1"
    assert os.environ["PYTHONPATH"] == "/elsewhere"


def test_report_prints_whole_messages_wrapped_at_words():
    words = [f"word{i:03d}" for i in range(120)] + ["a-very-long-token-that-is-wider-than-the-report-itself" * 2]
    s = Score("05_grasp_scoring", "grasp_quality", "wrong", "grasp_quality: " + " ".join(words))
    text = format_score(s, width=60)
    first, *rest = text.splitlines()
    assert first.split() == ["05_grasp_scoring", "grasp_quality", "wrong"]
    assert " ".join(rest).split() == words  # all of it, in order, no word broken
    assert all(line.startswith("    ") for line in rest)
    assert all(len(line) <= 60 for line in rest if " " in line.strip())  # only an unbreakable word may be wider
    assert format_score(Score("x", "y", "passed")) == "x".ljust(32) + " " + "y".ljust(22) + " passed"


def _folder_of_notebooks(tmp_path: Path, names: list[str]) -> Path:
    for name in names:
        nbformat.write(_exercise_notebook(), tmp_path / name)
    return tmp_path


def test_select_notebooks_by_file_name_stem_or_number(tmp_path):
    folder = _folder_of_notebooks(tmp_path, ["01_volume_rendering.ipynb", "03_segmentation_effect.ipynb",
                                             "10_extra.ipynb"])
    third = folder / "03_segmentation_effect.ipynb"
    assert select_notebooks(folder) == sorted(folder.glob("*.ipynb"))
    for name in ("03_segmentation_effect.ipynb", "03_segmentation_effect", "03", "3", " 03 "):
        assert select_notebooks(folder, [name]) == [third]
    assert select_notebooks(folder, ["10", "01", "10_extra"]) == [folder / "01_volume_rendering.ipynb",
                                                                  folder / "10_extra.ipynb"]
    for bad in ("02", "segmentation", "03_segmentation_effect.py", "1_volume_rendering"):
        with pytest.raises(ValueError, match=re.escape(f"--notebook {bad!r} is not a notebook")) as info:
            select_notebooks(folder, [bad])
        assert "01_volume_rendering.ipynb (01), 03_segmentation_effect.ipynb (03), 10_extra.ipynb (10)" in \
            str(info.value)


def test_command_line_check_one_notebook(tmp_path, capsys, monkeypatch):
    """``--notebook`` runs that notebook alone (one kernel); a wrong name is an error listing the valid ones
    before any kernel starts."""
    monkeypatch.delenv(HINTS_ENV, raising=False)
    folder = _folder_of_notebooks(tmp_path, ["01_first.ipynb", "02_second.ipynb"])
    nbformat.write(student_notebook(_exercise_notebook()), folder / "02_second.ipynb")
    assert main(["teach", "check", str(folder), "--notebook", "99", "--exercises-only"]) == 2
    err = capsys.readouterr().err
    assert "--notebook '99' is not a notebook" in err and "01_first.ipynb (01), 02_second.ipynb (02)" in err
    assert main(["teach", "check", str(folder), "--notebook", "02", "--exercises-only", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["notebooks"] == 1 and result["score"] == "0/1" and result["not_done"] == 1
    assert [s["notebook"] for s in result["per_exercise"]] == ["02_second"]
    assert EXERCISES["mask_iou"].hint in result["per_exercise"][0]["message"]


def test_the_instructor_switch_withholds_the_hints(tmp_path, monkeypatch):
    nb = _exercise_notebook()
    hint = EXERCISES["mask_iou"].hint
    assert hint in student_notebook(nb).cells[3].source
    bare = student_notebook(nb, hints=False).cells[3].source
    assert hint not in bare and f"NotImplementedError('mask_iou: {GENERIC_HINT}')" in bare
    # the grader leaves a stub's hint out of a "not done" score
    done = student_notebook(nb)
    done.cells[4].outputs = [new_output("error", ename="NotImplementedError", evalue=f"mask_iou: {hint}",
                                        traceback=[])]
    done.cells[4].execution_count = 1
    assert score(done, "x")[0].message == f"mask_iou: {hint}"
    assert score(done, "x", hints=False)[0] == Score("x", "mask_iou", "not done", "")
    # --no-hints and the environment variable
    monkeypatch.delenv(HINTS_ENV, raising=False)
    assert hints_wanted() and not hints_wanted(no_hints=True)
    for value, wanted in (("1", False), ("yes", False), ("0", True), ("", True)):
        monkeypatch.setenv(HINTS_ENV, value)
        assert hints_wanted() is wanted
    monkeypatch.delenv(HINTS_ENV)
    src = tmp_path / "instructor"
    src.mkdir()
    nbformat.write(nb, src / "01_demo.ipynb")
    assert main(["teach", "student", "--notebooks", str(src), "--out", str(tmp_path / "a"), "--no-hints"]) == 0
    assert hint not in (tmp_path / "a" / "01_demo.ipynb").read_text()
    monkeypatch.setenv(HINTS_ENV, "1")
    assert main(["teach", "student", "--notebooks", str(src), "--out", str(tmp_path / "b")]) == 0
    assert hint not in (tmp_path / "b" / "01_demo.ipynb").read_text()
    monkeypatch.delenv(HINTS_ENV)
    assert main(["teach", "student", "--notebooks", str(src), "--out", str(tmp_path / "c")]) == 0
    assert hint in (tmp_path / "c" / "01_demo.ipynb").read_text()


#: What a hint may not hold: code (a library's function, a call, an assignment, a slice) or a formula's parts.
CODE_IN_HINT = re.compile(r"\b(np|torch|Rotation)\.|\w{2,}\(|\w\s?=\s?\w|\[:|\^|\bsum_|\|\||[<>]=")


@pytest.mark.parametrize("name", sorted(EXERCISES))
def test_default_hints_nudge_without_code(name):
    """A stub's hint says where to look (an equation, a section, a question), not what to write."""
    hint = EXERCISES[name].hint
    assert not CODE_IN_HINT.search(hint), hint
    assert re.search(r"eq\. \(\d+\)|'[^']+'|exercise|\?", hint), hint


def test_score_reads_error_outputs():
    nb = _exercise_notebook()
    err = new_output("error", ename="NameError", evalue="name 'mask_iou' is not defined", traceback=[])
    nb.cells[4].outputs = [err]
    nb.cells[1].outputs = [new_output("error", ename="ValueError", evalue="bad", traceback=[])]
    assert [(s.exercise, s.status) for s in score(nb, "x")] == [("mask_iou", "error")]
    assert [(e.index, e.role, e.ename) for e in cell_errors(nb)] == [(1, "other", "ValueError"),
                                                                     (4, "check", "NameError")]
    nb.cells[4].outputs, nb.cells[4].execution_count = [], None
    assert score(nb, "x")[0].status == "not run"


# -------------------------------------------------------------------- the kit's notebooks
def _kit_notebooks() -> list[Path]:
    paths = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))
    assert paths, f"no notebooks in {NOTEBOOKS}"
    return paths


@pytest.mark.parametrize("path", _kit_notebooks(), ids=lambda p: p.stem)
def test_each_notebook_ends_with_checked_exercises(path):
    nb = nbformat.read(path, as_version=4)
    start = exercises_start(nb)
    section = nb.cells[start:]
    assert not any(is_solution_cell(c) or check_name(c) for c in nb.cells[:start]), "exercise before the section"
    roles = [role(c) for c in section]
    checks = [check_name(c) for c in section if role(c) == "check"]
    assert len(checks) >= 2, f"{path.name} has {len(checks)} exercises"
    assert len(set(checks)) == len(checks)
    for name in checks:
        assert name in EXERCISES, f"check_{name} is not in actnerf_lite.teach.exercises"
        assert EXERCISES[name].notebook == path.name[:2]
    # each check cell imports its check from the notebook's own module of checks
    module = NOTEBOOK_MODULES[path.name[:2]].__name__
    for cell in section:
        if role(cell) == "check":
            assert f"from {module} import check_{check_name(cell)}" in cell.source, (path.name, cell.source)
    # every solution cell is followed by its check before the next solution
    for i, r in enumerate(roles):
        if r == "exercise":
            nxt = next(roles[j] for j in range(i + 1, len(roles)) if roles[j] != "other")
            assert nxt == "check", f"solution cell {start + i} of {path.name} has no check after it"
    # nothing after the last check but markdown (nothing uses the exercises' results)
    last = max(i for i, r in enumerate(roles) if r == "check")
    assert all(c.cell_type == "markdown" for c in section[last + 1:])
    assert all(c.cell_type != "code" or not c.get("outputs") for c in nb.cells), "commit notebooks without outputs"


def test_every_exercise_is_in_its_notebook():
    names = set()
    for p in _kit_notebooks():
        nb = nbformat.read(p, as_version=4)
        names |= {check_name(c) for c in nb.cells} - {None}
    assert set(EXERCISES) <= names


@pytest.mark.parametrize("path", _kit_notebooks(), ids=lambda p: p.stem)
def test_student_notebook_fails_only_in_exercises(path, tmp_path):
    """The generated student notebook, run in the fast mode: every cell outside the exercises runs,
    and every exercise's check reports NotImplementedError (the stub), nothing else."""
    st = student_notebook(nbformat.read(path, as_version=4), path.name)
    nbformat.write(st, tmp_path / path.name)
    # The folders the notebooks write their runs to (notebooks 08 and 09, gitignored) are the kit notebooks' own:
    # the cells before the exercises are the kit's, so nbmake's run of the kit notebook reads these runs back
    # instead of making them a second time.
    for name in OWN_RUN_FOLDERS:
        (NOTEBOOKS / name).mkdir(parents=True, exist_ok=True)
        (tmp_path / name).symlink_to(NOTEBOOKS / name, target_is_directory=True)
    done = execute(tmp_path / path.name, fast=True, timeout=600)
    assert "teach_stopped" not in done.metadata
    errors = cell_errors(done)
    assert all(e.role in ("exercise", "check") and e.ename == "NotImplementedError" for e in errors), \
        [(e.index, e.role, e.ename, e.evalue[:200]) for e in errors if e.ename != "NotImplementedError"]
    scores = score(done, path.stem)
    assert len(scores) >= 2 and all(s.status == "not done" for s in scores), scores
    unexecuted = [i for i, c in enumerate(done.cells) if c.cell_type == "code" and c.execution_count is None]
    assert not unexecuted, f"cells {unexecuted} did not run"
