"""Tables I and II and the cost-budget rows of the paper (V-B, V-C) from sweeps of active-learning runs.

Every cell is a set of run folders (object x policy x flip x seed, :mod:`actnerf_lite.experiments.sweeps`);
a table is built from whatever runs have finished, with the number of runs per cell, so a partial
sweep gives a partial table. Each row is ``mean ± std`` over seeds of the final PSNR (total,
exposed, unexposed) and F-score x 10 (as the paper prints it), beside the paper's numbers, with a
column saying whether the paper's ordering holds: ours ahead of that row on the total PSNR and
F-score.

* ``table1``: ours, random, furthest (and every other registered policy) with and without
  grasping (the Flip action), 20 iterations;
* ``budget``: the same policies within a cost budget: 2 without flip, 3 with (paper V-C);
* ``table2``: ours with each uncertainty measure (RGB variance, entropy, epistemic, total), without
  grasping, 20 iterations and budget 2.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from actnerf_lite.configs import POLICY_NAMES, LoopConfig, SweepConfig
from actnerf_lite.experiments.paper_numbers import BUDGETS, PAPER_TABLE1, PAPER_TABLE2, SECTIONS
from actnerf_lite.runfolder import RunFolder

METRICS: tuple[str, ...] = ("psnr", "psnr_exposed", "psnr_unexposed", "fscore10")
#: Iterations of a budgeted run at most (the budget stops it first).
BUDGET_MAX_ITERATIONS = 40
MEASURE_ROWS: tuple[str, ...] = ("rgb", "entropy", "epistemic", "total")
_PAPER_MEASURE = {"rgb": "ours", "entropy": "entropy", "epistemic": "epistemic", "total": "total"}


# ---------------------------------------------------------------------------------- the runs
def section_configs(section: str, objects: Sequence[str], rows: Sequence[str], seeds: Sequence[int],
                    base: LoopConfig, by: str = "policy") -> list[LoopConfig]:
    """The runs of one section: every object x row (a policy, or a measure of ours with
    ``by="measure"``) x seed."""
    flip = section.endswith("_flip")
    budget = BUDGETS.get(section)
    out = []
    for obj in objects:
        for row in rows:
            for seed in seeds:
                cfg = replace(base, object=obj, flip=flip, seed=seed)
                if by == "policy":
                    cfg = replace(cfg, policy=row)
                else:
                    cfg = replace(cfg, policy="ours", planner=replace(cfg.planner, measure=row))
                if budget is not None:
                    cfg = replace(cfg, budget=budget, iterations=max(base.iterations, BUDGET_MAX_ITERATIONS))
                out.append(cfg)
    return out


# ---------------------------------------------------------------------------------- aggregation
def _metrics(cfg: LoopConfig, root: Path) -> dict | None:
    from actnerf_lite.active.loop import default_run_dir

    folder = RunFolder(default_run_dir(cfg, root))
    if not folder.finished:
        return None
    m = json.loads(folder.metrics_path.read_text())
    m["fscore10"] = 10.0 * m["fscore"]
    return m


def aggregate(configs: Sequence[LoopConfig], root: str | Path, row_of) -> dict[tuple[str, str], list[dict]]:
    """Finished runs grouped by (row, object); ``row_of(cfg)`` names a run's row."""
    root = Path(root)
    cells: dict[tuple[str, str], list[dict]] = {}
    for cfg in configs:
        m = _metrics(cfg, root)
        key = (row_of(cfg), cfg.object)
        cells.setdefault(key, [])
        if m is not None:
            m["_seed"] = cfg.seed
            cells[key].append(m)
    return cells


def _mean_sd(values: Sequence[float]) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if len(v) == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std(ddof=0)), len(v)


def seed_total(values: dict[int, dict[str, float]], objects: Sequence[str]) -> tuple[float, float, int]:
    """A table's "total" cell from ``values[seed][object]``: each seed's mean over the objects,
    then mean and sd (population, ddof 0) over the seeds that have every object (a seed missing
    one would compare a different set of objects), and their number."""
    complete = [v for v in values.values() if all(o in v and np.isfinite(v[o]) for o in objects)]
    return _mean_sd([float(np.mean([v[o] for o in objects])) for v in complete])


def summarise(cells: dict[tuple[str, str], list[dict]], rows: Sequence[str], objects: Sequence[str]) -> dict:
    """{row: {object or "total": {metric: (mean, sd, n)}}}: per object, mean and sd over seeds;
    the total by :func:`seed_total`."""
    out: dict[str, dict[str, dict[str, tuple[float, float, int]]]] = {}
    for row in rows:
        out[row] = {}
        for obj in objects:
            out[row][obj] = {k: _mean_sd([m[k] for m in cells.get((row, obj), [])]) for k in METRICS}
        out[row]["total"] = {}
        for k in METRICS:
            values: dict[int, dict[str, float]] = {}
            for obj in objects:
                for m in cells.get((row, obj), []):
                    values.setdefault(m["_seed"], {})[obj] = m[k]
            out[row]["total"][k] = seed_total(values, objects)
        out[row]["total"]["runs"] = sum(len(cells.get((row, o), [])) for o in objects)
    return out


def _fmt(cell: tuple[float, float, int]) -> str:
    mean, sd, n = cell
    if n == 0:
        return "—"
    return f"{mean:.1f}" if n == 1 else f"{mean:.1f} ± {sd:.1f}"  # one run has no spread


def _paper(paper: dict | None, obj: str, k: int, objects: Sequence[str] = ()) -> str:
    """The paper's value in brackets; its total is the paper's mean over the objects shown (its
    own "total" column when all five are)."""
    if paper is None:
        return ""
    if obj == "total" and objects and set(objects) != set(paper) - {"total"}:
        if not all(o in paper for o in objects):
            return ""
        return f" ({np.mean([paper[o][k] for o in objects]):.1f})"
    return f" ({paper[obj][k]:.1f})" if obj in paper else ""


def section_rows(summary: dict, section: str, rows: Sequence[str], objects: Sequence[str], paper_table: dict,
                 paper_key=lambda row: row, ours_row: str = "ours") -> list[dict]:
    """One section as table rows: per object and total, ``PSNR / F*`` (paper's in brackets), the
    exposed / unexposed PSNR, n, and whether ours is ahead of the row (the paper's ordering)."""
    out = []
    ours = summary.get(ours_row, {}).get("total", {})
    for row in rows:
        s = summary[row]
        paper = paper_table.get(section, {}).get(paper_key(row))
        r = {"section": SECTIONS[section], "row": row, "runs": s["total"]["runs"]}
        for obj in list(objects) + ["total"]:
            r[f"{obj} PSNR"] = _fmt(s[obj]["psnr"]) + _paper(paper, obj, 0, objects)
            r[f"{obj} F*"] = _fmt(s[obj]["fscore10"]) + _paper(paper, obj, 2, objects)
        tot = s["total"]
        r["total PSNR exposed / unexposed"] = f"{_fmt(tot['psnr_exposed'])} / {_fmt(tot['psnr_unexposed'])}"
        if row == ours_row:
            r["ours ahead (PSNR, F*)"] = "—"
        elif s["total"]["psnr"][2] and ours.get("psnr", (0, 0, 0))[2]:
            ahead = [ours[k][0] > s["total"][k][0] for k in ("psnr", "fscore10")]
            r["ours ahead (PSNR, F*)"] = ", ".join("yes" if a else "no" for a in ahead)
        else:
            r["ours ahead (PSNR, F*)"] = "n/a"
        out.append(r)
    return out


def write_markdown(sections: list[tuple[str, list[dict]]], path: Path, title: str, note: str) -> Path:
    """Sections of rows as Markdown tables under their headings."""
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


def write_csv(summaries: dict[str, dict], path: Path) -> Path:
    """Long-form CSV: section, row, object, metric, mean, sd, n."""
    import csv

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["section", "row", "object", "metric", "mean", "sd", "n"])
        for section, summary in summaries.items():
            for row, per_obj in summary.items():
                for obj, cells in per_obj.items():
                    for metric, value in cells.items():
                        if metric == "runs":
                            continue
                        w.writerow([section, row, obj, metric, *value])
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
    from actnerf_lite.experiments.sweeps import run_many

    cfg = config or SweepConfig()
    known = POLICY_NAMES if by == "policy" else MEASURE_ROWS
    rows = tuple(cfg.rows) if cfg.rows else known
    bad = [r for r in rows if r not in known]
    if bad:
        raise ValueError(f"unknown {'policies' if by == 'policy' else 'measures'} {', '.join(bad)}: choose from "
                         f"{', '.join(known)}")
    objects, seeds = _objects(objects, cfg), tuple(cfg.seeds)
    base = replace(base or LoopConfig(), iterations=cfg.iterations)
    out = Path(out_dir)
    root = Path(cfg.runs_root) if cfg.runs_root else out / "runs"
    per_section = {s: section_configs(s, objects, rows, seeds, base, by) for s in sections}
    if run and cfg.run_missing:
        run_many([c for cfgs in per_section.values() for c in cfgs], root, use_ray=cfg.use_ray, address=cfg.address)
    paper = PAPER_TABLE1 if by == "policy" else PAPER_TABLE2
    key = (lambda r: r) if by == "policy" else (lambda r: _PAPER_MEASURE[r])
    row_of = (lambda c: c.policy) if by == "policy" else (lambda c: c.planner.measure)
    ours = "ours" if by == "policy" else "rgb"
    summaries, blocks = {}, []
    for s, cfgs in per_section.items():
        summary = summarise(aggregate(cfgs, root, row_of), rows, objects)
        summaries[s] = summary
        n = base.iterations
        heading = SECTIONS[s] if n == 20 else SECTIONS[s].replace(
            "20 iterations", f"{n} iteration{'s' * (n != 1)} (the paper's numbers: 20)")
        blocks.append((heading, section_rows(summary, s, rows, objects, paper, key, ours)))
    out.mkdir(parents=True, exist_ok=True)
    n_done = sum(summaries[s][r]["total"]["runs"] for s in sections for r in rows)
    n_all = sum(len(c) for c in per_section.values())
    budgeted = [s for s in sections if s in BUDGETS]
    its = (f"{base.iterations} iterations" if len(budgeted) < len(sections) else "")
    if budgeted:
        its += ("; budget rows " if its else "") + (f"up to {max(base.iterations, BUDGET_MAX_ITERATIONS)} iterations, "
                                                   "stopped by the budget")
    note = (f"{n_done} of {n_all} runs finished ({len(seeds)} seed(s), {its}, "
            f"{base.image_size} px, {base.members} members; cells: mean ± sd over seeds, the paper's value in "
            "brackets; F* = F-score x 10, tau 2.5 mm; ActiveNeRF's flip is the protocol's external one, with "
            "the true pose). Runs: `" + str(root) + "`.")
    if name == "table1" and {"iterations_noflip", "iterations_flip"} <= set(per_section):
        blocks.append(("Unexposed PSNR gain of the flip, ours (the paper's Fig. 6 point)",
                       flip_gain_rows(per_section, root, objects)))
    md = write_markdown(blocks, out / f"{name}.md", name, note)
    csv = write_csv(summaries, out / f"{name}.csv")
    figures = save_figures(name, per_section, root, out, row_of)
    return {"markdown": str(md), "csv": str(csv), "figures": figures, "runs_finished": n_done, "runs": n_all,
            "summary": summaries}


def paired_gain(with_flip: dict[int, float], without_flip: dict[int, float]) -> tuple[float, float, int]:
    """Mean and sd (over seeds) of ``with_flip[seed] - without_flip[seed]`` for the seeds both
    have, and their number: the same seed gives both runs the same start, so the pair isolates
    the flip."""
    seeds = sorted(set(with_flip) & set(without_flip))
    return _mean_sd([with_flip[s] - without_flip[s] for s in seeds])


def flip_gain_rows(per_section: dict[str, list[LoopConfig]], root: Path, objects: Sequence[str]) -> list[dict]:
    """Per object: ours' unexposed PSNR with and without grasping (mean ± sd over seeds) and the
    paired gain."""
    rows = []
    for obj in objects:
        vals = {}
        for section in ("iterations_flip", "iterations_noflip"):
            vals[section] = {}
            for cfg in per_section[section]:
                if cfg.object == obj and cfg.policy == "ours" and cfg.planner.measure == "rgb":
                    m = _metrics(cfg, root)
                    if m is not None:
                        vals[section][cfg.seed] = m["psnr_unexposed"]
        gain = paired_gain(vals["iterations_flip"], vals["iterations_noflip"])
        rows.append({"section": "fig6", "object": obj,
                     "unexposed PSNR with flip": _fmt(_mean_sd(list(vals["iterations_flip"].values()))),
                     "without flip": _fmt(_mean_sd(list(vals["iterations_noflip"].values()))),
                     "gain (paired by seed)": "—" if gain[2] == 0 else f"{gain[0]:+.1f} ± {gain[1]:.1f} dB",
                     "seeds": gain[2]})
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
        fig = plot_curves(curve_panels(cfgs, root, row_of), "psnr", f"{name}: {SECTIONS[section]}", path)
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
    return reproduce("table1", ("iterations_noflip", "iterations_flip"), objects, config, out_dir, **kw)


def budget(objects: Sequence[str] | None = None, config: SweepConfig | None = None, out_dir: str | Path = "results",
           **kw) -> dict:
    """The cost-budget rows of Table I: budget 2 without flip, 3 with."""
    return reproduce("budget", ("budget_noflip", "budget_flip"), objects, config, out_dir, **kw)


def table2(objects: Sequence[str] | None = None, config: SweepConfig | None = None, out_dir: str | Path = "results",
           **kw) -> dict:
    """Table II: ours with each uncertainty measure, without grasping (20 iterations, budget 2)."""
    return reproduce("table2", ("iterations_noflip", "budget_noflip"), objects, config, out_dir, by="measure", **kw)
