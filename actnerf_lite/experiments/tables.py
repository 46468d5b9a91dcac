"""Tables I and II and the cost-budget rows of the paper (V-B, V-C) from sweeps of active-learning runs.

Every cell is a set of run folders (object x policy x flip x seed, :mod:`actnerf_lite.experiments.sweeps`);
a table is built from whatever runs have finished, with the number of runs per cell, so a partial
sweep gives a partial table. Each cell is ``mean ± sample sd (ddof 1), n`` over seeds of the final
PSNR (total, exposed, unexposed) and F-score x 10 (as the paper prints it), beside the paper's
numbers, with a column saying whether the paper's ordering holds: ours ahead of that row's means on
the total PSNR and F-score. Each other row has an "ours − X" row: the difference paired by
(object, seed) with its 95 % t and bootstrap intervals (:mod:`actnerf_lite.experiments.stats`); Table I
and the budget rows end with the paper's headline, ours over ActiveNeRF in % (``<name>_headline.csv``).

* ``table1``: ours, random, furthest (and every other registered policy) with and without
  grasping (the Flip action), 20 iterations;
* ``budget``: the same policies within a cost budget: 2 without flip, 3 with (paper V-C);
* ``table2``: ours with each uncertainty measure (RGB variance, entropy, epistemic, total), without
  grasping, 20 iterations and budget 2.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from actnerf_lite.configs import KIT_ROWS, POLICY_NAMES, LoopConfig, SweepConfig, with_protocol
from actnerf_lite.experiments import stats
from actnerf_lite.experiments.paper_numbers import BUDGETS, PAPER_HEADLINE, PAPER_TABLE1, PAPER_TABLE2, SECTIONS
from actnerf_lite.experiments.stats import PairedDiff, mean_sd, paired_difference, relative_gain
from actnerf_lite.runfolder import RunFolder

#: The run metrics a table aggregates (``psnr*``: the mean of the validation views' PSNRs, but
#: ``psnr_pooled``, every pixel pooled, and ``psnr_foreground``, the object's pixels only; the
#: chamfer distance in mm; NaN for runs made before the kit measured those three).
METRICS: tuple[str, ...] = ("psnr", "psnr_exposed", "psnr_unexposed", "psnr_pooled", "psnr_foreground", "fscore10",
                            "chamfer_mm")
#: Iterations of a budgeted run at most (the budget stops it first).
BUDGET_MAX_ITERATIONS = 40
MEASURE_ROWS: tuple[str, ...] = ("rgb", "entropy", "epistemic", "total")
_PAPER_MEASURE = {"rgb": "ours", "entropy": "entropy", "epistemic": "epistemic", "total": "total"}


# ---------------------------------------------------------------------------------- the runs
def section_configs(section: str, objects: Sequence[str], rows: Sequence[str], seeds: Sequence[int],
                    base: LoopConfig, by: str = "policy", protocol: str = "paper") -> list[LoopConfig]:
    """The runs of one section: every object x row (a policy, a kit row of :data:`KIT_ROWS`, or a
    measure of ours with ``by="measure"``) x seed, under ``protocol`` (a kit row under ``kit``).
    A kit row is left out of a section without a flip where it is the same runs as its policy's row
    (ours: the kit differs from the paper only around the flip)."""
    flip = section.endswith("_flip")
    budget = BUDGETS.get(section)
    out = []
    for obj in objects:
        for row in section_rows_of(section, rows):
            for seed in seeds:
                cfg = replace(base, object=obj, flip=flip, seed=seed)
                if by == "policy":
                    cfg = with_protocol(replace(cfg, policy=KIT_ROWS.get(row, row)),
                                        "kit" if row in KIT_ROWS else protocol)
                else:
                    cfg = with_protocol(replace(cfg, policy="ours", planner=replace(cfg.planner, measure=row)),
                                        protocol)
                if budget is not None:
                    cfg = replace(cfg, budget=budget, iterations=max(base.iterations, BUDGET_MAX_ITERATIONS))
                out.append(cfg)
    return out


def section_rows_of(section: str, rows: Sequence[str]) -> tuple[str, ...]:
    """The rows a section has: a kit row of a policy that trains the same without a flip (ours) is
    not repeated in a section without one."""
    same_without_flip = {r for r, policy in KIT_ROWS.items() if policy != "activenerf"}
    return tuple(r for r in rows if section.endswith("_flip") or r not in same_without_flip)


def _row_per_config(section: str, objects: Sequence[str], rows: Sequence[str], seeds: Sequence[int]) -> list[str]:
    """The row of each configuration :func:`section_configs` makes, in its order."""
    return [row for _ in objects for row in section_rows_of(section, rows) for _ in seeds]


def row_label(row: str) -> str:
    """How a row is printed: ``ours_kit`` -> ``ours (kit)``."""
    return f"{KIT_ROWS[row]} (kit)" if row in KIT_ROWS else row


def table_rows(cfg: SweepConfig, by: str = "policy") -> tuple[str, ...]:
    """The rows of a sweep table: ``cfg.rows``, else every policy (and under the ``paper``
    protocol the kit rows after them) or every measure."""
    if cfg.rows:
        return tuple(cfg.rows)
    if by != "policy":
        return MEASURE_ROWS
    return POLICY_NAMES + (tuple(KIT_ROWS) if cfg.protocol == "paper" else ())


# ---------------------------------------------------------------------------------- aggregation
def run_metrics(cfg: LoopConfig, root: Path) -> dict | None:
    """A finished run's metrics.json under ``root`` (None while it is not finished), with
    ``fscore10`` = F-score x 10 and NaN for a metric an earlier run did not measure."""
    from actnerf_lite.active.loop import default_run_dir

    return folder_metrics(default_run_dir(cfg, root))


def folder_metrics(path: str | Path) -> dict | None:
    """A finished run folder's metrics.json (None while it is not finished), with ``fscore10`` =
    F-score x 10 and NaN for a metric an earlier run did not measure (:func:`run_metrics` by path)."""
    folder = RunFolder(path)
    if not folder.finished:
        return None
    m = json.loads(folder.metrics_path.read_text())
    m["fscore10"] = 10.0 * m["fscore"]
    for k in ("psnr_pooled", "psnr_foreground", "chamfer_mm"):
        m[k] = math.nan if m.get(k) is None else m[k]  # earlier runs, or no surface to measure
    return m


def aggregate(configs: Sequence[LoopConfig], root: str | Path, row_of) -> dict[tuple[str, str], list[dict]]:
    """Finished runs grouped by (row, object); ``row_of(cfg)`` names a run's row."""
    root = Path(root)
    cells: dict[tuple[str, str], list[dict]] = {}
    for cfg in configs:
        m = run_metrics(cfg, root)
        key = (row_of(cfg), cfg.object)
        cells.setdefault(key, [])
        if m is not None:
            m["_seed"] = cfg.seed
            cells[key].append(m)
    return cells


def seed_total(values: dict[int, dict[str, float]], objects: Sequence[str]) -> tuple[float, float, int]:
    """A table's "total" cell from ``values[seed][object]``: each seed's mean over the objects,
    then mean and sample sd (ddof 1, :func:`~actnerf_lite.experiments.stats.mean_sd`) over the seeds
    that have every object (a seed missing one would compare a different set of objects), and their number."""
    complete = [v for v in values.values() if all(o in v and np.isfinite(v[o]) for o in objects)]
    return mean_sd([float(np.mean([v[o] for o in objects])) for v in complete])


def summarise(cells: dict[tuple[str, str], list[dict]], rows: Sequence[str], objects: Sequence[str]) -> dict:
    """{row: {object or "total": {metric: (mean, sd, n)}}}: per object, mean and sample sd over
    seeds; the total by :func:`seed_total`."""
    out: dict[str, dict[str, dict[str, tuple[float, float, int]]]] = {}
    for row in rows:
        out[row] = {}
        for obj in objects:
            out[row][obj] = {k: mean_sd([m[k] for m in cells.get((row, obj), [])]) for k in METRICS}
        out[row]["total"] = {}
        for k in METRICS:
            values: dict[int, dict[str, float]] = {}
            for obj in objects:
                for m in cells.get((row, obj), []):
                    values.setdefault(m["_seed"], {})[obj] = m[k]
            out[row]["total"][k] = seed_total(values, objects)
        out[row]["total"]["runs"] = sum(len(cells.get((row, o), [])) for o in objects)
    return out


def _fmt(cell: tuple[float, float, int], with_n: bool = True) -> str:
    """``"16.8 ± 0.1, n=3"``: mean ± sample sd over the n seeds (the mean alone for one run, ``—`` for none)."""
    mean, sd, n = cell
    if n == 0:
        return "—"
    body = f"{mean:.1f}" if n == 1 else f"{mean:.1f} ± {sd:.1f}"  # one run has no spread
    return f"{body}, n={n}" if with_n else body


#: Index of a metric's value in the paper's ``(PSNR, sd, F-score x10, sd)`` cells.
_PAPER_INDEX = {"psnr": 0, "fscore10": 2}


def _paper_value(paper: dict | None, obj: str, k: int, objects: Sequence[str] = ()) -> float:
    """The paper's value (NaN where it has none); its total is the paper's mean over the objects
    shown (its own "total" column when all five are)."""
    if paper is None:
        return math.nan
    if obj == "total" and objects and set(objects) != set(paper) - {"total"}:
        if not all(o in paper for o in objects):
            return math.nan
        return float(np.mean([paper[o][k] for o in objects]))
    return float(paper[obj][k]) if obj in paper else math.nan


def paper_value(section: str, row: str, metric: str = "psnr", obj: str = "total", objects: Sequence[str] = (),
                by: str = "policy") -> float:
    """The paper's value of a row (a policy, or a measure with ``by="measure"``) in one section: an
    object's, or its total over ``objects`` (its own total where they are all five); NaN where the
    paper has no such row (FisherRF, the kit's rows) or metric (:data:`_PAPER_INDEX`)."""
    paper = PAPER_TABLE1 if by == "policy" else PAPER_TABLE2
    key = row if by == "policy" else _PAPER_MEASURE.get(row, row)
    if metric not in _PAPER_INDEX:
        return math.nan
    return _paper_value(paper.get(section, {}).get(key), obj, _PAPER_INDEX[metric], objects)


def _paper(paper: dict | None, obj: str, k: int, objects: Sequence[str] = ()) -> str:
    """The paper's value in brackets (nothing where it has none)."""
    v = _paper_value(paper, obj, k, objects)
    return f" ({v:.1f})" if np.isfinite(v) else ""


def section_rows(summary: dict, section: str, rows: Sequence[str], objects: Sequence[str], paper_table: dict,
                 paper_key=lambda row: row, ours_row: str = "ours") -> list[dict]:
    """One section as table rows: per object and total, ``PSNR / F*`` (mean ± sample sd, n; the
    paper's in brackets), the exposed / unexposed PSNR, and whether ours is ahead of the row's means
    (the paper's ordering; the paired intervals are :func:`paired_rows`')."""
    out = []
    ours = summary.get(ours_row, {}).get("total", {})
    for row in rows:
        s = summary[row]
        paper = paper_table.get(section, {}).get(paper_key(row))
        r = {"section": SECTIONS[section], "row": row_label(row), "runs": s["total"]["runs"]}
        for obj in list(objects) + ["total"]:
            r[f"{obj} PSNR"] = _fmt(s[obj]["psnr"]) + _paper(paper, obj, 0, objects)
            r[f"{obj} F*"] = _fmt(s[obj]["fscore10"]) + _paper(paper, obj, 2, objects)
        tot = s["total"]
        r["total PSNR exposed / unexposed"] = (f"{_fmt(tot['psnr_exposed'], False)} / "
                                               f"{_fmt(tot['psnr_unexposed'], False)}")
        r["total PSNR pooled / foreground"] = (f"{_fmt(tot['psnr_pooled'], False)} / "
                                               f"{_fmt(tot['psnr_foreground'], False)}")
        if row == ours_row:
            r["ours ahead (PSNR, F*)"] = "—"
        elif s["total"]["psnr"][2] and ours.get("psnr", (0, 0, 0))[2]:
            ahead = [ours[k][0] > s["total"][k][0] for k in ("psnr", "fscore10")]
            r["ours ahead (PSNR, F*)"] = ", ".join("yes" if a else "no" for a in ahead)
        else:
            r["ours ahead (PSNR, F*)"] = "n/a"
        out.append(r)
    return out


# ---------------------------------------------------------------------------------- paired comparisons
def pair_values(cells: dict[tuple[str, str], list[dict]], row: str, objects: Sequence[str],
                metric: str) -> dict[tuple[str, int], float]:
    """``{(object, seed): value}`` of a row's finished runs of ``objects``: the keys of a pairing."""
    return {(o, m["_seed"]): m[metric] for o in objects for m in cells.get((row, o), [])}


def compare(cells: dict[tuple[str, str], list[dict]], rows: Sequence[str], objects: Sequence[str],
            ours_row: str = "ours") -> dict[str, dict[str, dict[str, PairedDiff]]]:
    """``{row: {object or "total": {metric: ours - row}}}`` for every row but ours, paired by
    (object, seed) (:func:`~actnerf_lite.experiments.stats.paired_difference`); the total pools
    every object's pairs."""
    out: dict[str, dict[str, dict[str, PairedDiff]]] = {}
    for row in rows:
        if row == ours_row:
            continue
        out[row] = {}
        for obj in list(objects) + ["total"]:
            objs = objects if obj == "total" else (obj,)
            out[row][obj] = {k: paired_difference(pair_values(cells, ours_row, objs, k),
                                                  pair_values(cells, row, objs, k)) for k in METRICS}
    return out


def _signed(v: float, digits: int = 1, unit: str = "") -> str:
    """``"+0.4 dB"``, or ``—`` for NaN."""
    return f"{v:+.{digits}f}{unit}" if np.isfinite(v) else "—"


def paired_rows(paired: dict, section: str, objects: Sequence[str], paper_table: dict,
                paper_key=lambda row: row, ours_row: str = "ours") -> list[dict]:
    """One section's "ours − X" rows: the paired difference of the total PSNR and F* with its t
    interval, its bootstrap interval and the paper's difference of its totals."""
    papers = paper_table.get(section, {})
    paper_ours = papers.get(paper_key(ours_row))
    out = []
    for row, per in paired.items():
        r = {"section": SECTIONS[section], "comparison": f"{row_label(ours_row)} − {row_label(row)}"}
        for k, label, unit in (("psnr", "PSNR", "dB"), ("fscore10", "F*", "")):
            p = per["total"][k]
            i = _PAPER_INDEX[k]
            gap = (_paper_value(paper_ours, "total", i, objects)
                   - _paper_value(papers.get(paper_key(row)), "total", i, objects))
            r[f"total {label}: diff [t 95 % CI]"] = stats.fmt_diff(p, unit)
            r[f"{label}: bootstrap 95 % CI"] = stats.fmt_interval(p.boot_lo, p.boot_hi)
            r[f"{label}: paper's diff"] = _signed(gap)
        out.append(r)
    return out


#: The headline's measures: (metric, name, key of ``PAPER_HEADLINE``).
HEADLINE_METRICS: tuple[tuple[str, str, str], ...] = (("psnr", "PSNR", "psnr_pct"),
                                                      ("fscore10", "F-score", "fscore_pct"))


def headline(cells_by_section: dict[str, dict], objects: Sequence[str], paper_table: dict,
             ours_row: str = "ours", other: str = "activenerf") -> list[dict]:
    """The paper's headline (abstract, V-B) per section: ours over ActiveNeRF in % on the total PSNR
    and F-score over the (object, seed) pairs (:func:`~actnerf_lite.experiments.stats.relative_gain`),
    beside the paper's % from its table's totals and the % it states."""
    rows = []
    for section, cells in cells_by_section.items():
        papers = paper_table.get(section, {})
        for k, _, claim in HEADLINE_METRICS:
            a, b = pair_values(cells, ours_row, objects, k), pair_values(cells, other, objects, k)
            _, x, y = stats.paired(a, b)
            g = relative_gain(a, b)
            i = _PAPER_INDEX[k]
            po = _paper_value(papers.get(ours_row), "total", i, objects)
            px = _paper_value(papers.get(other), "total", i, objects)
            rows.append({"section": section, "metric": k, "unit": "%", "ours": float(x.mean()) if len(x) else math.nan,
                         "other": other, "other_mean": float(y.mean()) if len(y) else math.nan, "diff": g.mean,
                         "ci_lo": g.lo, "ci_hi": g.hi, "n_pairs": g.n, "boot_lo": g.boot_lo, "boot_hi": g.boot_hi,
                         "paper": 100 * (po / px - 1), "paper_stated": PAPER_HEADLINE[claim]})
    return rows


def _number(v: float, digits: int = 2) -> str:
    """``"21.15"``, or ``—`` for NaN."""
    return f"{v:.{digits}f}" if np.isfinite(v) else "—"


def headline_markdown_rows(rows: list[dict]) -> list[dict]:
    """:func:`headline`'s rows as the Markdown block's."""
    names = dict((k, name) for k, name, _ in HEADLINE_METRICS)
    out = []
    for r in rows:
        p = PairedDiff(r["diff"], r["ci_lo"], r["ci_hi"], r["n_pairs"], r["boot_lo"], r["boot_hi"])
        out.append({"block": "headline", "section": SECTIONS[r["section"]], "measure": f"total {names[r['metric']]}",
                    "ours": _number(r["ours"]), r["other"]: _number(r["other_mean"]),
                    f"ours over {r['other']} [t 95 % CI, delta method]": stats.fmt_diff(p, "%", 1),
                    "bootstrap 95 % CI": stats.fmt_interval(p.boot_lo, p.boot_hi, 1),
                    "paper (its table's totals)": _signed(r["paper"], 1, " %"),
                    "paper (stated)": _signed(r["paper_stated"], 0, " %")})
    return out


# ---------------------------------------------------------------------------------- files
def write_markdown(sections: list[tuple[str, list[dict]]], path: Path, title: str, note: str) -> Path:
    """Sections of rows as Markdown tables under their headings (each row's first key is not shown)."""
    lines = [f"# {title}", "", note, ""]
    for heading, rows in sections:
        if not rows:
            continue
        keys = list(rows[0])[1:]
        lines += [f"## {heading}", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
        lines.append("")
    path.write_text("\n".join(lines))
    return path


#: Columns of the long-form CSV: ours' cell, the paper's, and ours - row paired (blank on ours' rows).
CSV_COLUMNS: tuple[str, ...] = ("section", "row", "object", "metric", "mean", "sd", "n", "paper", "paper_sd",
                                "diff", "ci_lo", "ci_hi", "n_pairs", "boot_lo", "boot_hi", "paper_diff")


def csv_rows(summaries: dict[str, dict], paired: dict[str, dict], paper_table: dict, objects: Sequence[str],
             paper_key=lambda row: row, ours_row: str = "ours") -> list[dict]:
    """Long-form rows (:data:`CSV_COLUMNS`): per section, row, object or total and metric, the mean,
    sample sd and n over seeds, the paper's value and sd, and ``diff`` = ours - row paired by
    (object, seed) with its t interval (``ci_lo``, ``ci_hi``), ``n_pairs``, the bootstrap interval
    and the paper's ``paper_diff``."""
    out = []
    for section, summary in summaries.items():
        papers = paper_table.get(section, {})
        for row, per_obj in summary.items():
            for obj, cells in per_obj.items():
                for metric, (mean, sd, n) in ((m, v) for m, v in cells.items() if m != "runs"):
                    r = dict.fromkeys(CSV_COLUMNS, "")
                    r.update(section=section, row=row, object=obj, metric=metric, mean=mean, sd=sd, n=n)
                    i = _PAPER_INDEX.get(metric)
                    if i is not None:
                        r["paper"] = _paper_value(papers.get(paper_key(row)), obj, i, objects)
                        whole = obj != "total" or set(objects) == set(papers.get(paper_key(row), {})) - {"total"}
                        r["paper_sd"] = _paper_value(papers.get(paper_key(row)), obj, i + 1) if whole else math.nan
                    p = paired.get(section, {}).get(row, {}).get(obj, {}).get(metric)
                    if p is not None:
                        r.update(diff=p.mean, ci_lo=p.lo, ci_hi=p.hi, n_pairs=p.n, boot_lo=p.boot_lo,
                                 boot_hi=p.boot_hi)
                        if i is not None:
                            r["paper_diff"] = (_paper_value(papers.get(paper_key(ours_row)), obj, i, objects)
                                               - r["paper"])
                    out.append(r)
    return out


def write_csv(rows: list[dict], path: Path, columns: Sequence[str] | None = None) -> Path:
    """Rows (dicts) as a CSV with ``columns`` (default: the first row's keys)."""
    import csv

    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns or rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


# ---------------------------------------------------------------------------------- tables
def _objects(objects, cfg: SweepConfig) -> tuple[str, ...]:
    from actnerf_lite.objects import OBJECT_NAMES

    return tuple(objects) if objects else (cfg.objects or OBJECT_NAMES)


def reproduce(name: str, sections: Sequence[str], objects: Sequence[str] | None = None,
              config: SweepConfig | None = None, out_dir: str | Path = "results", base: LoopConfig | None = None,
              run: bool = True, by: str = "policy") -> dict:
    """Run (unless ``run=False``) and tabulate one of the loop tables: the runs go into
    ``out_dir/runs`` or ``config.runs_root`` (finished ones are read, interrupted ones resumed), ``<name>.md`` and
    ``<name>.csv`` into ``out_dir``; returns a summary. ``base``: the loop settings every run
    starts from (default :class:`LoopConfig`'s)."""
    from actnerf_lite.active.loop import default_run_dir
    from actnerf_lite.experiments.sweeps import run_many

    cfg = config or SweepConfig()
    known = POLICY_NAMES + tuple(KIT_ROWS) if by == "policy" else MEASURE_ROWS
    rows = table_rows(cfg, by)
    bad = [r for r in rows if r not in known]
    if bad:
        raise ValueError(f"unknown {'policies' if by == 'policy' else 'measures'} {', '.join(bad)}: choose from "
                         f"{', '.join(known)}")
    objects, seeds = _objects(objects, cfg), tuple(cfg.seeds)
    base = replace(base or LoopConfig(), iterations=cfg.iterations)
    out = Path(out_dir)
    root = Path(cfg.runs_root) if cfg.runs_root else out / "runs"
    per_section = {s: section_configs(s, objects, rows, seeds, base, by, cfg.protocol) for s in sections}
    if run and cfg.run_missing:
        run_many([c for cfgs in per_section.values() for c in cfgs], root, use_ray=cfg.use_ray, address=cfg.address)
    paper = PAPER_TABLE1 if by == "policy" else PAPER_TABLE2
    key = (lambda r: r) if by == "policy" else (lambda r: _PAPER_MEASURE[r])
    row_names = {str(default_run_dir(c, root)): row for s, cfgs in per_section.items()
                 for c, row in zip(cfgs, _row_per_config(s, objects, rows, seeds))}
    row_of = lambda c: row_names[str(default_run_dir(c, root))]  # noqa: E731
    ours = "ours" if by == "policy" else "rgb"
    summaries, paired, cells_by_section, blocks = {}, {}, {}, []
    for s, cfgs in per_section.items():
        s_rows = section_rows_of(s, rows)
        cells = aggregate(cfgs, root, row_of)
        cells_by_section[s] = cells
        summaries[s] = summary = summarise(cells, s_rows, objects)
        paired[s] = compare(cells, s_rows, objects, ours)
        n = base.iterations
        heading = SECTIONS[s] if n == 20 else SECTIONS[s].replace(
            "20 iterations", f"{n} iteration{'s' * (n != 1)} (the paper's numbers: 20)")
        blocks.append((heading, section_rows(summary, s, s_rows, objects, paper, key, ours)))
    for s in sections:
        if paired[s]:
            blocks.append((f"Paired differences, {ours} − each row: {SECTIONS[s][0].lower()}{SECTIONS[s][1:]}",
                           paired_rows(paired[s], s, objects, paper, key, ours)))
    out.mkdir(parents=True, exist_ok=True)
    n_done = sum(summaries[s][r]["total"]["runs"] for s in sections for r in section_rows_of(s, rows))
    n_all = sum(len(c) for c in per_section.values())
    budgeted = [s for s in sections if s in BUDGETS]
    its = (f"{base.iterations} iterations" if len(budgeted) < len(sections) else "")
    if budgeted:
        its += ("; budget rows " if its else "") + (f"up to {max(base.iterations, BUDGET_MAX_ITERATIONS)} iterations, "
                                                   "stopped by the budget")
    note = (f"{n_done} of {n_all} runs finished ({len(seeds)} seed(s), {its}, "
            f"{base.image_size} px, {base.members} members; F* = F-score x 10, tau 2.5 mm; ActiveNeRF's flip is the "
            "protocol's external one, with the true pose). " + _size_note(objects, base) + " "
            + PROTOCOL_NOTE[cfg.protocol] + " Runs: `" + str(root) + "`.\n\n" + STATS_NOTE)
    head = headline(cells_by_section, objects, paper, ours) if by == "policy" and {ours, "activenerf"} <= set(rows) \
        else []
    headline_csv = None
    if head:
        blocks.append(("Headline: ours over ActiveNeRF (the paper's abstract and V-B: "
                       f"+{PAPER_HEADLINE['psnr_pct']:.0f} % PSNR, +{PAPER_HEADLINE['fscore_pct']:.0f} % F-score)",
                       headline_markdown_rows(head)))
        headline_csv = str(write_csv(head, out / f"{name}_headline.csv"))
    if name == "table1" and {"iterations_noflip", "iterations_flip"} <= set(per_section):
        blocks.append(("Unexposed PSNR gain of the flip, ours (the paper's Fig. 6 point)",
                       flip_gain_rows(per_section, root, objects)))
    md = write_markdown(blocks, out / f"{name}.md", name, note)
    csv = write_csv(csv_rows(summaries, paired, paper, objects, key, ours), out / f"{name}.csv", CSV_COLUMNS)
    figures = save_figures(name, per_section, root, out, row_of)
    return {"markdown": str(md), "csv": str(csv), "headline_csv": headline_csv, "figures": figures,
            "runs_finished": n_done, "runs": n_all, "summary": summaries}


def _size_note(objects: Sequence[str], base: LoopConfig) -> str:
    """Each object's largest extent in pixels at the first views' distance r0 (the table note)."""
    from actnerf_lite.constants import CAMERA_FOVY_DEG
    from actnerf_lite.objects import load_object
    from actnerf_lite.objects.views import initial_shell_radius, pixels_across

    sizes = []
    for o in objects:
        obj = load_object(o)
        r0 = initial_shell_radius(obj, base.min_shell_radius)
        sizes.append(f"{o} {pixels_across(obj, r0, base.image_size, CAMERA_FOVY_DEG):.0f} px at {r0:.2f} m")
    return "The objects across in a capture, face-on from r0: " + ", ".join(sizes) + "."


#: What each protocol's rows are (the table's note; :func:`actnerf_lite.configs.with_protocol`).
PROTOCOL_NOTE: dict[str, str] = {
    "paper": ("Protocol: the paper's (IV-C, V-B): the robot's flip is offered as soon as a grasp passes and the "
              "pose re-acquired after it is kept; ActiveNeRF trains on its own loss. The \"(kit)\" rows add this "
              "kit's changes: ours (kit) waits for 9 views before its flip and refines the re-acquired pose while "
              "the model trains (the same runs as ours without a flip, so only with one); activenerf (kit) trains "
              "on the stable loss."),
    "kit": ("Protocol: the kit's: the robot's flip waits for 9 views, the re-acquired pose is refined while the "
            "model trains, ActiveNeRF trains on the stable loss (not the paper's method as it states it)."),
}

#: What every number of a loop table is (the note under its title).
STATS_NOTE = (
    "Cells: mean ± sample sd (ddof 1) over n seeds, n after the comma (one seed: the mean alone); the total is "
    "each seed's mean over the objects, over the seeds that have every object; the paper's value in brackets. "
    "\"ours − X\": the paired difference over the (object, seed) pairs both rows have (the same seed gives both "
    "runs the same start), with its 95 % t interval over the pairs (scipy.stats.t) in brackets, n = the pairs, "
    "and beside it the 95 % percentile bootstrap interval over the pairs (numpy default_rng(0), 10,000 "
    "resamples). The total's pairs pool the objects, so its interval holds the objects' spread of the "
    "difference as well as the seeds'. With few pairs (2 or 3: a partial sweep, the flip's gain per object) "
    "the bootstrap has 3 or 10 distinct resamples and runs narrow: read the t interval there. Headline: "
    "100 (mean ours / mean ActiveNeRF - 1) over the pairs, its t interval by the delta method and the "
    "bootstrap of the ratio of the means; the paper's % is that of its table's totals, and the one it states. "
    "CSV: `sd` is the sample sd; `diff` = ours - row with `ci_lo`, `ci_hi` (t), `n_pairs`, `boot_lo`, "
    "`boot_hi` (bootstrap) and the paper's `paper`, `paper_sd`, `paper_diff`.")


def paired_gain(with_flip: dict[int, float], without_flip: dict[int, float]) -> tuple[float, float, int]:
    """Mean and sample sd (ddof 1, over seeds) of ``with_flip[seed] - without_flip[seed]`` for the
    seeds both have, and their number: the same seed gives both runs the same start, so the pair
    isolates the flip."""
    _, a, b = stats.paired(with_flip, without_flip)
    return mean_sd(a - b)


def flip_gain_rows(per_section: dict[str, list[LoopConfig]], root: Path, objects: Sequence[str]) -> list[dict]:
    """Per object: ours' unexposed PSNR with and without grasping (mean ± sample sd over seeds)
    and the gain paired by seed, with its t and bootstrap intervals."""
    rows = []
    for obj in objects:
        vals = {}
        for section in ("iterations_flip", "iterations_noflip"):
            vals[section] = {}
            for cfg in per_section[section]:
                if cfg.object == obj and cfg.policy == "ours" and cfg.planner.measure == "rgb":
                    m = run_metrics(cfg, root)
                    if m is not None:
                        vals[section][cfg.seed] = m["psnr_unexposed"]
        mean, sd, n = paired_gain(vals["iterations_flip"], vals["iterations_noflip"])
        p = paired_difference(vals["iterations_flip"], vals["iterations_noflip"])
        rows.append({"section": "fig6", "object": obj,
                     "unexposed PSNR with flip": _fmt(mean_sd(list(vals["iterations_flip"].values()))),
                     "without flip": _fmt(mean_sd(list(vals["iterations_noflip"].values()))),
                     "gain (paired by seed)": "—" if n == 0 else f"{mean:+.1f}" + (f" ± {sd:.1f}" if n > 1 else "")
                     + " dB",
                     "t 95 % CI": stats.fmt_interval(p.lo, p.hi, 1),
                     "bootstrap 95 % CI": stats.fmt_interval(p.boot_lo, p.boot_hi, 1),
                     "seeds": n})
    return rows


def curve_panels(configs: Sequence[LoopConfig], root: str | Path, row_of) -> dict[str, dict[str, list[Path]]]:
    """{object: {row: run folders}} of a section's runs (for :func:`actnerf_lite.active.replay.plot_curves`)."""
    from actnerf_lite.active.loop import default_run_dir

    panels: dict[str, dict[str, list[Path]]] = {}
    for cfg in configs:
        panels.setdefault(cfg.object, {}).setdefault(row_of(cfg), []).append(default_run_dir(cfg, root))
    return panels


def save_figures(name: str, per_section: dict[str, list[LoopConfig]], root: Path, out: Path, row_of) -> list[str]:
    """PSNR against the iteration per row and object for each section (the paper's Fig. 5),
    and for Table I the unexposed PSNR of ours with and without grasping (Fig. 6); PNG files in
    ``out``."""
    import matplotlib.pyplot as plt

    from actnerf_lite.active.replay import plot_curves

    paths = []
    for section, cfgs in per_section.items():
        path = out / f"{name}_{section}.png"
        fig = plot_curves(curve_panels(cfgs, root, lambda c: row_label(row_of(c))), "psnr",
                          f"{name}: {SECTIONS[section]}", path)
        plt.close(fig)
        paths.append(str(path))
    if {"iterations_noflip", "iterations_flip"} <= set(per_section) and name == "table1":
        ours = [c for s in ("iterations_flip", "iterations_noflip") for c in per_section[s] if c.policy == "ours"]
        panels = curve_panels(ours, root, lambda c: "ours with flip" if c.flip else "ours without flip")
        path = out / f"{name}_unexposed_flip_vs_noflip.png"
        fig = plot_curves(panels, "psnr_unexposed", "unexposed PSNR (the underside) with and without the flip", path)
        plt.close(fig)
        paths.append(str(path))
    return paths


def table1(objects: Sequence[str] | None = None, config: SweepConfig | None = None, out_dir: str | Path = "results",
           **kw) -> dict:
    """Table I: every policy with and without grasping, 20 iterations (see the module docstring)."""
    return reproduce("table1", LOOP_TABLES["table1"][0], objects, config, out_dir, **kw)


def budget(objects: Sequence[str] | None = None, config: SweepConfig | None = None, out_dir: str | Path = "results",
           **kw) -> dict:
    """The cost-budget rows of Table I: budget 2 without flip, 3 with."""
    return reproduce("budget", LOOP_TABLES["budget"][0], objects, config, out_dir, **kw)


def table2(objects: Sequence[str] | None = None, config: SweepConfig | None = None, out_dir: str | Path = "results",
           **kw) -> dict:
    """Table II: ours with each uncertainty measure, without grasping (20 iterations, budget 2)."""
    return reproduce("table2", LOOP_TABLES["table2"][0], objects, config, out_dir, by="measure", **kw)


# ---------------------------------------------------------------------------------- reading a results set
#: The checked-in results sets: ``results/`` of the checkout the kit is installed from.
RESULTS_ROOT = Path(__file__).resolve().parents[2] / "results"
#: The loop tables a results set can hold: name -> (sections, what the rows are: "policy" or "measure").
LOOP_TABLES: dict[str, tuple[tuple[str, ...], str]] = {
    "table1": (("iterations_noflip", "iterations_flip"), "policy"),
    "budget": (("budget_noflip", "budget_flip"), "policy"),
    "table2": (("iterations_noflip", "budget_noflip"), "measure"),
}


@dataclass(frozen=True)
class ResultsSet:
    """One dated measurement set as ``results/README.md`` lists it: its folder (the set's own
    ``reproduce --out``), its name there (``2026-12-18``, ``archive/2026-12-15``), its status and what
    it holds as that list says, the protocol it was measured under (:data:`~actnerf_lite.configs.PROTOCOLS`;
    None where its README names none) and the archived sets, newest first, that a table or row it
    lacks is read from (:func:`first_of`)."""

    path: Path
    name: str
    status: str
    holds: str
    protocol: str | None
    fallbacks: tuple["ResultsSet", ...] = ()

    @property
    def runs(self) -> Path:
        """Its run folders' root (``<set>/runs``)."""
        return self.path / "runs"

    @property
    def label(self) -> str:
        """``2026-12-18, kit protocol`` (``archive/2026-12-15, superseded (...)`` for a set without one)."""
        return f"{self.name}, {self.protocol} protocol" if self.protocol else f"{self.name}, {self.status}"


#: A set's row of the list in ``results/README.md``: ``| [name/](name/README.md) | status | what it holds |``.
_SET_ROW = re.compile(r"^\|\s*\[[^\]]*\]\(([^)]+?)/README\.md\)\s*\|([^|]*)\|([^|]*)\|\s*$")
#: A ``reproduce`` command line of a set's README that names its protocol.
_PROTOCOL_FLAG = re.compile(r"actnerf_lite reproduce \w+[^\n]*?--protocol (\w+)")


def set_protocol(path: str | Path) -> str | None:
    """The protocol a set's ``README.md`` names in its ``reproduce`` commands (``--protocol kit``),
    None where they name none (a set made before the protocols, or a README that leaves it out)."""
    readme = Path(path) / "README.md"
    found = set(_PROTOCOL_FLAG.findall(readme.read_text())) if readme.exists() else set()
    if len(found) > 1:
        raise ValueError(f"{readme} names several protocols: {', '.join(sorted(found))}")
    return found.pop() if found else None


def results_sets(root: str | Path = RESULTS_ROOT) -> list[ResultsSet]:
    """The sets ``<root>/README.md`` lists, in its order (no fallbacks: :func:`results_set` adds them)."""
    root = Path(root)
    out = []
    for line in (root / "README.md").read_text().splitlines():
        m = _SET_ROW.match(line)
        if m:
            name = m.group(1).strip().rstrip("/")
            out.append(ResultsSet(root / name, name, m.group(2).strip().strip("*").strip(), m.group(3).strip(),
                                  set_protocol(root / name)))
    return out


def results_set(name: str | None = None, protocol: str | None = None, root: str | Path = RESULTS_ROOT) -> ResultsSet:
    """A results set to read: ``name`` (``2026-12-18`` or ``archive/2026-12-15``), else the newest one
    ``<root>/README.md`` lists as current; under ``protocol``, else the one its README names (an error
    where neither says). Its fallbacks are the archived sets older than it, newest first."""
    from actnerf_lite.configs import PROTOCOLS

    sets = results_sets(root)
    if name is None:
        current = [s for s in sets if s.status.startswith("current")]
        if not current:
            raise ValueError(f"{Path(root) / 'README.md'} lists no set as current: name one")
        chosen = max(current, key=lambda s: Path(s.name).name)
    else:
        chosen = next((s for s in sets if name in (s.name, Path(s.name).name)), None)
        if chosen is None:
            raise ValueError(f"{Path(root) / 'README.md'} lists no set {name!r}: it lists "
                             + ", ".join(s.name for s in sets))
    protocol = protocol or chosen.protocol
    if protocol not in PROTOCOLS:
        raise ValueError(f"{chosen.path / 'README.md'} names no protocol its runs were made under "
                         f"({protocol!r}): say which, results_set({chosen.name!r}, protocol=...), one of "
                         + ", ".join(PROTOCOLS))
    older = [s for s in sets if s.name.startswith("archive/") and Path(s.name).name < Path(chosen.name).name]
    return replace(chosen, protocol=protocol, fallbacks=tuple(sorted(older, key=lambda s: Path(s.name).name,
                                                                      reverse=True)))


def first_of(rs: ResultsSet, read: Callable[[ResultsSet], dict]) -> dict:
    """``{key: (set, value)}``: each key's value from the first of ``rs`` and its fallbacks whose
    ``read(set)`` has it, so a table or a row the set lacks is read from an archived set, which the
    pair names."""
    out: dict = {}
    for s in (rs, *rs.fallbacks):
        for key, value in read(s).items():
            out.setdefault(key, (s, value))
    return out


def read_table_csv(path: str | Path) -> list[dict[str, str]]:
    """A table's CSV as rows of strings (none where the file is missing)."""
    import csv

    path = Path(path)
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def markdown_table(path: str | Path, heading: str) -> list[dict[str, str]]:
    """The first Markdown table under the heading that starts with ``heading`` in a file (a README's
    table that has no CSV), as rows of strings keyed by its header; none where there is no such table."""
    path = Path(path)
    lines = path.read_text().splitlines() if path.exists() else []
    start = next((i for i, line in enumerate(lines) if line.lstrip("#").strip().startswith(heading)
                  and line.startswith("#")), None)
    if start is None:
        return []
    table = []
    for line in lines[start + 1:]:
        if line.startswith("#"):
            break
        if line.startswith("|"):
            table.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif table:
            break
    if len(table) < 3:
        return []
    return [dict(zip(table[0], cells)) for cells in table[2:]]


def measured_run_dir(root: str | Path, protocol: str = "kit", **settings) -> Path:
    """The run folder under ``root`` of ``LoopConfig`` under ``protocol`` with ``settings`` (e.g.
    ``object="mug", refine_pose=False``), named as the real mode names it: a results set is measured
    in it, and the fast mode's defaults would name some folders otherwise."""
    return _real_mode(lambda: _run_dir(replace(with_protocol(LoopConfig(), protocol), **settings), root))


def measured_run_dirs(rs: ResultsSet, section: str, rows: Sequence[str], objects: Sequence[str],
                      seeds: Sequence[int], by: str = "policy") -> dict[tuple[str, str, int], Path]:
    """``{(row, object, seed): run folder}`` of one section of a set's sweep (:func:`section_configs`
    under ``rs.protocol``), named as the real mode names them (:func:`measured_run_dir`)."""

    def make():
        cfgs = section_configs(section, objects, rows, seeds, LoopConfig(), by, rs.protocol)
        return {(row, c.object, c.seed): _run_dir(c, rs.runs)
                for c, row in zip(cfgs, _row_per_config(section, objects, rows, seeds))}

    return _real_mode(make)


def _run_dir(cfg: LoopConfig, root: str | Path) -> Path:
    from actnerf_lite.active.loop import default_run_dir

    return default_run_dir(cfg, root)


def _real_mode(make: Callable):
    """``make()`` with the real mode's defaults (the help texts' helper)."""
    from actnerf_lite.cli_flags import _made

    return _made(make, fast=False)


def set_seeds(rs: ResultsSet) -> tuple[int, ...]:
    """The loop seeds of a set's run folders (from their names)."""
    from actnerf_lite.experiments.gsr import run_seed

    seeds = {run_seed(p.name) for p in rs.runs.iterdir()} if rs.runs.is_dir() else set()
    return tuple(sorted(s for s in seeds if s is not None))


@dataclass(frozen=True)
class LoopRow:
    """One row of a loop table as a set measured it: its objects, ``summary`` ``{object or "total":
    {metric: (mean, sd, n)}}`` and, where it is read from run folders, ``folders`` ``{(object, seed):
    folder}`` and ``values`` ``{metric: {(object, seed): value}}`` (the pairs of a paired difference,
    :func:`~actnerf_lite.experiments.stats.paired_difference`); both None where it is read from a CSV."""

    objects: tuple[str, ...]
    summary: dict
    folders: dict | None = None
    values: dict | None = None


def read_loop_csv(path: str | Path) -> dict[tuple[str, str], dict]:
    """``{(section, row): {object or "total": {metric: (mean, sd, n)}}}`` of a loop table's long-form
    CSV, as it was tabulated (every version of the CSV has these columns)."""
    out: dict[tuple[str, str], dict] = {}
    for r in read_table_csv(path):
        cell = (float(r["mean"]), float(r["sd"]) if r["sd"] not in ("", "nan") else math.nan, int(float(r["n"])))
        out.setdefault((r["section"], r["row"]), {}).setdefault(r["object"], {})[r["metric"]] = cell
    return out


def loop_rows(rs: ResultsSet, name: str) -> dict[tuple[str, str], LoopRow]:
    """The rows of the loop table ``name`` (:data:`LOOP_TABLES`) that set ``rs`` measured, by
    ``(section, row)``: the rows and objects of its ``<name>.csv`` (a set without one did not make the
    table: none), each read from its run folders where it has them (with today's statistics,
    :func:`summarise`), else from the CSV as it was tabulated; a row without a finished run is left out."""
    sections, by = LOOP_TABLES[name]
    tabulated = read_loop_csv(rs.path / f"{name}.csv")
    objects = tuple(dict.fromkeys(o for cells in tabulated.values() for o in cells if o != "total"))
    out: dict[tuple[str, str], LoopRow] = {}
    if rs.protocol is not None and rs.runs.is_dir():
        seeds = set_seeds(rs)
        for section in sections:
            rows = [r for s, r in tabulated if s == section]
            folders = measured_run_dirs(rs, section, rows, objects, seeds, by)
            cells: dict[tuple[str, str], list[dict]] = {}
            for (row, obj, seed), folder in folders.items():
                m = folder_metrics(folder)
                if m is not None:
                    cells.setdefault((row, obj), []).append({**m, "_seed": seed})
            summary = summarise(cells, rows, objects)
            for row in rows:
                if summary[row]["total"]["runs"]:
                    mine = {(o, s): f for (r, o, s), f in folders.items() if r == row and (row, o) in cells
                            and any(m["_seed"] == s for m in cells[(row, o)])}
                    values = {k: pair_values(cells, row, objects, k) for k in METRICS}
                    out[(section, row)] = LoopRow(objects, summary[row], mine, values)
        return out
    for (section, row), summary in tabulated.items():
        if section in sections and any(summary.get(o, {}).get("psnr", (0, 0, 0))[2] for o in objects):
            out[(section, row)] = LoopRow(objects, summary)
    return out
