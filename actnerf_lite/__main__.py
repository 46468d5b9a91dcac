"""Command line: ``python -m actnerf_lite COMMAND [options]``; ``--help`` on every command.

Each command lives in ``actnerf_lite/commands/<name>.py`` and exposes ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args)``. ``run`` returns a dict of results; with ``--json``
the last line printed is that dict as one JSON object. Building the parser imports neither torch
nor MuJoCo (each command imports what it needs inside ``run``), so ``--help`` answers at once.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from actnerf_lite.config import GLBackendError, check_mujoco_gl

#: command name -> module under actnerf_lite.commands
COMMANDS = {
    "run": "run",
    "fit": "fit",
    "bench": "bench",
    "workcell": "workcell",
    "plan": "plan",
    "reproduce": "reproduce",
    "teach": "teach",
    "docs": "docs",
}


def _load(name: str):
    try:
        return importlib.import_module(f"actnerf_lite.commands.{COMMANDS[name]}")
    except ModuleNotFoundError as exc:
        if exc.name == f"actnerf_lite.commands.{COMMANDS[name]}":
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    entry = Path(sys.argv[0]).name  # "actnerf-lite" from the installed entry point, "__main__.py" from -m
    prog = entry if entry and entry != "__main__.py" else "python -m actnerf_lite"
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        mod = _load(name)
        if mod is None:
            continue
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def emit(result: dict, as_json: bool) -> None:
    """Print a result: a readable table, or (``--json``) one JSON object as the last line."""
    if as_json:
        print(json.dumps(result, default=float))
        return
    for key, value in result.items():
        if isinstance(value, float):
            value = f"{value:.4g}"
        print(f"{key:>28}: {value}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 1
    try:
        check_mujoco_gl()
        result = args._module.run(args)
    except (ValueError, FileNotFoundError, FileExistsError, KeyError, GLBackendError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"error: {msg}", file=sys.stderr)
        return 2
    if result is not None:
        emit(result, getattr(args, "json", False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
