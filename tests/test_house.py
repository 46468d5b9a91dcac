"""The house's size limits: no god class, no long function, no crowded folder.

``python tests/test_house.py`` prints the report (modules per folder, the largest classes and
functions); the tests hold the limits, so a class that grows past them fails here first.
"""
from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "actnerf_lite"
MAX_CLASS_LINES = 300
MAX_FUNCTION_LINES = 80
MAX_MODULES_PER_FOLDER = 16


def definitions() -> list[tuple[str, str, int]]:
    """Every class and function (methods included) of the package as (kind, "module:Name", lines)."""
    out = []
    for p in sorted(ROOT.rglob("*.py")):
        rel = p.relative_to(ROOT.parent).with_suffix("").as_posix().replace("/", ".")
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                kind = "class" if isinstance(node, ast.ClassDef) else "function"
                out.append((kind, f"{rel}:{node.name}", node.end_lineno - node.lineno + 1))
    return out


def modules_per_folder() -> Counter:
    """{folder relative to the package ("." for the top level): number of modules}, __init__ not counted."""
    return Counter(p.parent.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.py") if p.name != "__init__.py")


def largest(kind: str, n: int = 5) -> list[tuple[str, int]]:
    return [(name, lines) for k, name, lines in sorted(definitions(), key=lambda d: -d[2]) if k == kind][:n]


def test_no_class_is_a_god_class():
    too_big = [(name, lines) for kind, name, lines in definitions() if kind == "class" and lines > MAX_CLASS_LINES]
    assert too_big == []


def test_no_function_is_too_long():
    too_long = [(name, lines) for kind, name, lines in definitions()
                if kind == "function" and lines > MAX_FUNCTION_LINES]
    assert too_long == []


def test_no_folder_is_crowded_and_the_counter_counts():
    counts = modules_per_folder()
    assert counts["nerf"] >= 5 and counts["robot"] >= 5  # the stages are there
    assert max(counts.values()) <= MAX_MODULES_PER_FOLDER, counts


def report() -> str:
    lines = ["modules per folder:"]
    lines += [f"  {folder:<22} {n}" for folder, n in sorted(modules_per_folder().items())]
    for kind in ("class", "function"):
        lines.append(f"largest {kind}es:" if kind == "class" else "largest functions:")
        lines += [f"  {lines_:>4}  {name}" for name, lines_ in largest(kind)]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
