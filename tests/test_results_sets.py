"""Reading the checked-in results sets (experiments.tables, the readers notebook 09 uses): the set that
results/README.md lists as current and its protocol, the archived sets a missing table or row falls back
on, run folders found under the real mode's names from the fast mode, and a loop table read from run
folders where a set has them and from its CSV where it does not."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from actnerf_lite.experiments import stats, tables

SETS = {  # folder -> its README's command line
    "2026-12-18": "python -m actnerf_lite reproduce table1 --protocol kit --seeds 0 1 --out results/2026-12-18",
    "2026-12-20": "python -m actnerf_lite reproduce table1 --out results/2026-12-20",
    "archive/2026-12-15": "python -m actnerf_lite reproduce budget --no-run --out results",
    "archive/2026-12-10": "",
}


@pytest.fixture
def results(tmp_path):
    """A results folder: its README's list of sets (one current, one being measured, two archived) and a
    README per set."""
    root = tmp_path / "results"
    lines = ["# Results", "", "| set | status | what it holds |", "| --- | --- | --- |",
             "| [2026-12-18/](2026-12-18/README.md) | **current** | Table I; budget 3 |",
             "| [2026-12-20/](2026-12-20/README.md) | being measured | nothing yet |",
             "| [archive/2026-12-10/](archive/2026-12-10/README.md) | superseded | an early try |",
             "| [archive/2026-12-15/](archive/2026-12-15/README.md) | superseded (before the gate) | budget 2 |"]
    root.mkdir()
    (root / "README.md").write_text("\n".join(lines) + "\n")
    for name, command in SETS.items():
        (root / name).mkdir(parents=True)
        (root / name / "README.md").write_text(f"# {name}\n\n```bash\n{command}\n```\n")
    return root


def test_the_current_set_has_its_readmes_protocol_and_the_older_archives_behind_it(results):
    rs = tables.results_set(root=results)
    assert (rs.name, rs.status, rs.holds, rs.protocol) == ("2026-12-18", "current", "Table I; budget 3", "kit")
    assert rs.path == results / "2026-12-18" and rs.label == "2026-12-18, kit protocol"
    # newest first, and not the newer set still being measured
    assert [s.name for s in rs.fallbacks] == ["archive/2026-12-15", "archive/2026-12-10"]
    assert rs.fallbacks[0].label == "archive/2026-12-15, superseded (before the gate)"


def test_a_set_whose_readme_names_no_protocol_is_read_only_under_a_stated_one(results):
    with pytest.raises(ValueError, match="names no protocol"):
        tables.results_set("2026-12-20", root=results)
    rs = tables.results_set("2026-12-20", protocol="paper", root=results)
    assert rs.protocol == "paper" and [s.name for s in rs.fallbacks] == ["archive/2026-12-15", "archive/2026-12-10"]
    assert tables.results_set("2026-12-15", root=results, protocol="kit").fallbacks[0].name == "archive/2026-12-10"
    with pytest.raises(ValueError, match="lists no set"):
        tables.results_set("2026-11-01", root=results)
    with pytest.raises(ValueError, match="one of paper, kit"):
        tables.results_set(root=results, protocol="fast")


def test_first_of_takes_each_key_from_the_first_set_that_has_it(results):
    rs = tables.results_set(root=results)
    held = {"2026-12-18": {"a": 1}, "archive/2026-12-15": {"a": 2, "b": 3}, "archive/2026-12-10": {"b": 4, "c": 5}}
    got = tables.first_of(rs, lambda s: held[s.name])
    assert {k: (s.name, v) for k, (s, v) in got.items()} == {
        "a": ("2026-12-18", 1), "b": ("archive/2026-12-15", 3), "c": ("archive/2026-12-10", 5)}


def test_run_folders_are_named_as_the_real_mode_names_them_from_the_fast_mode(monkeypatch):
    monkeypatch.setenv("ACTNERF_FAST", "1")  # its flip gate defaults to 0, which would drop the _minviews0
    assert tables.measured_run_dir("r", "paper", object="mug").name == "mug_ours_flip_s0_norefine_minviews0"
    assert tables.measured_run_dir("r", "kit", object="mug", seed=2).name == "mug_ours_flip_s2"
    own_loss = tables.measured_run_dir("r", "paper", object="mug", policy="activenerf")
    assert own_loss.name == "mug_activenerf_flip_s0_ownloss"
    assert tables.measured_run_dir("r", "kit", object="spam", min_views_before_flip=0).name == \
        "spam_ours_flip_s0_minviews0"
    assert os.environ["ACTNERF_FAST"] == "1"  # left as it was


def _csv(path, cells):
    """A loop table's long-form CSV: (section, row, object, metric, mean, n) per line."""
    lines = ["section,row,object,metric,mean,sd,n"]
    lines += [f"{s},{r},{o},{m},{mean},{'nan' if n < 2 else 0.5},{n}" for s, r, o, m, mean, n in cells]
    path.write_text("\n".join(lines) + "\n")


def test_a_loop_table_is_read_from_run_folders_and_a_missing_row_from_an_archived_csv(results, monkeypatch):
    monkeypatch.setenv("ACTNERF_FAST", "1")  # the sets were measured in the real mode; the fast mode finds them
    current = tables.results_set(root=results)
    objects, rows = ("cheezit", "mug"), ("ours", "random")
    # the current set tabulated both sections, but only budget 3 (with the flip) has runs
    _csv(current.path / "budget.csv", [(s, r, o, "psnr", "nan" if s == "budget_noflip" else 1.0, 0)
                                       for s in ("budget_noflip", "budget_flip") for r in rows for o in objects])
    for (row, obj, seed), folder in tables.measured_run_dirs(current, "budget_flip", rows, objects, (0, 1)).items():
        v = 20.0 + seed + 2.0 * (obj == "mug") + 1.5 * (row == "ours")
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text(json.dumps({"psnr": v, "psnr_exposed": v + 1, "psnr_unexposed": v - 1,
                                                         "fscore": 0.5}))
    # the archive has budget 2 from its CSV (no run folders); its budget-3 rows are not read: the current set has them
    archive = current.fallbacks[0]
    _csv(archive.path / "budget.csv", [(s, r, o, "psnr", 18.0 + (r == "ours") + (o == "mug"), 1)
                                       for s in ("budget_noflip", "budget_flip") for r in rows for o in objects]
         + [(s, r, "total", "psnr", 18.5 + (r == "ours"), 1) for s in ("budget_noflip", "budget_flip") for r in rows])
    got = tables.first_of(current, lambda s: tables.loop_rows(s, "budget"))
    assert {k: s.name for k, (s, _) in got.items()} == {
        ("budget_flip", "ours"): "2026-12-18", ("budget_flip", "random"): "2026-12-18",
        ("budget_noflip", "ours"): "archive/2026-12-15", ("budget_noflip", "random"): "archive/2026-12-15"}
    ours, random = got[("budget_flip", "ours")][1], got[("budget_flip", "random")][1]
    assert ours.objects == objects and ours.summary["mug"]["psnr"][0] == pytest.approx(24.0)
    # each seed's mean over the objects (22.5, 23.5), then the mean and sample sd over the seeds
    assert ours.summary["total"]["psnr"] == pytest.approx((23.0, np.std([22.5, 23.5], ddof=1), 2))
    assert set(ours.folders) == {(o, s) for o in objects for s in (0, 1)}
    p = stats.paired_difference(ours.values["psnr"], random.values["psnr"])
    assert (p.mean, p.n) == (pytest.approx(1.5), 4)
    from_csv = got[("budget_noflip", "ours")][1]
    assert from_csv.values is None and from_csv.folders is None
    assert from_csv.summary["total"]["psnr"][:1] == (19.5,) and from_csv.summary["mug"]["psnr"][0] == 20.0
    # a set that did not tabulate a table gives none of it
    assert tables.loop_rows(current, "table2") == {}


def test_markdown_table_reads_the_table_under_a_heading(tmp_path):
    page = tmp_path / "README.md"
    page.write_text("# A set\n\n| a | b |\n| --- | --- |\n| 0 | 1 |\n\n## The ablation: ours given the true pose\n\n"
                    "Some words.\n\n| object | ours |\n|---|---|\n| mug | 21.4 / 7.6 |\n| spam | — |\n\nAfter.\n"
                    "\n## Files\n\n| file | what |\n| --- | --- |\n| x | y |\n")
    assert tables.markdown_table(page, "The ablation") == [{"object": "mug", "ours": "21.4 / 7.6"},
                                                          {"object": "spam", "ours": "—"}]
    assert tables.markdown_table(page, "No such heading") == []
    assert tables.markdown_table(tmp_path / "missing.md", "The ablation") == []
