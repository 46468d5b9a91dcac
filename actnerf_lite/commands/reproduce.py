"""``python -m actnerf_lite reproduce TABLE``: re-run one of the paper's tables (see
:mod:`actnerf_lite.experiments`), writing ``TABLE.md`` and ``TABLE.csv`` into ``--out``."""
from __future__ import annotations

import argparse
import os
from dataclasses import fields

from actnerf_lite.configs import Table3Config, default_text

#: The tables ``reproduce`` knows: name -> one-line help (the functions live in
#: :data:`actnerf_lite.experiments.TABLES`, imported only when one runs).
TABLE_HELP: dict[str, str] = {
    "table3": "pose re-acquisition success per optimiser, single vs multi-image (Table III)",
}

HELP = "reproduce a table of the paper (" + ", ".join(TABLE_HELP) + "), writing Markdown and CSV"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("table", choices=sorted(TABLE_HELP), help="; ".join(f"{k}: {v}" for k, v in TABLE_HELP.items()))
    parser.add_argument("--fast", action="store_true", help="small smoke version (same as ACTNERF_FAST=1)")
    parser.add_argument("--objects", nargs="+", default=None, metavar="NAME",
                        help="objects to use (default: all five; fast: cheezit)")
    parser.add_argument("--out", default="results", help="output folder (default: results)")
    parser.add_argument("--cases", type=int, default=None,
                        help=f"cases per object (table3; {default_text(Table3Config, 'n_cases')})")
    parser.add_argument("--seed", type=int, default=None, help=f"seed ({default_text(Table3Config, 'seed')})")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def run(args: argparse.Namespace) -> dict:
    if args.fast:
        os.environ["ACTNERF_FAST"] = "1"
    from actnerf_lite.experiments import TABLES

    fn, config_cls = TABLES[args.table]
    given = {"n_cases": args.cases, "seed": args.seed}
    names = {f.name for f in fields(config_cls)}
    unused = sorted(k for k, v in given.items() if v is not None and k not in names)
    if unused:
        raise ValueError(f"{args.table} has no setting {', '.join(unused)}")
    config = config_cls(**{k: v for k, v in given.items() if v is not None})
    result = fn(objects=tuple(args.objects) if args.objects else None, config=config, out_dir=args.out)
    if not getattr(args, "json", False):
        for key in ("rows", "per_object", "cases_csv"):
            result.pop(key, None)
        with open(result["markdown"]) as fh:
            print(fh.read())
    return result
