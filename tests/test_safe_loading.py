"""Untrusted files: nothing in the repo unpickles (torch.load only with weights_only=True, np.load
never with allow_pickle=True, no pickle module), so opening someone else's file cannot run code."""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from actnerf_lite.objects.views import GroundTruthViews

REPO = Path(__file__).resolve().parents[1]
PICKLERS = ("pickle", "dill", "joblib")
SOURCES = [p for d in ("actnerf_lite", "benchmarks", "data_gen") for p in (REPO / d).rglob("*.py")]


def unsafe_loads(source: str) -> list[str]:
    """The calls in ``source`` that could unpickle: torch.load without weights_only=True, np.load
    with allow_pickle=True, and any use of pickle / dill / joblib."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            found += [f"line {node.lineno}: import {m}" for m in mods if m.split(".")[0] in PICKLERS]
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "load"):
            continue
        owner = node.func.value.id if isinstance(node.func.value, ast.Name) else ""
        true = {k.arg for k in node.keywords if isinstance(k.value, ast.Constant) and k.value.value is True}
        if owner == "torch" and "weights_only" not in true:
            found.append(f"line {node.lineno}: torch.load without weights_only=True")
        if owner == "np" and "allow_pickle" in true:
            found.append(f"line {node.lineno}: np.load(allow_pickle=True)")
    return found


def test_the_scanner_finds_each_unsafe_load():
    bad = ("import pickle\nimport torch\nimport numpy as np\n"
           "torch.load('m.pt')\ntorch.load('m.pt', weights_only=False)\nnp.load('a.npz', allow_pickle=True)\n")
    assert len(unsafe_loads(bad)) == 4
    assert unsafe_loads("torch.load('m.pt', map_location='cpu', weights_only=True)\nnp.load('a.npz')\n") == []


def test_nothing_in_the_repo_unpickles():
    assert len(SOURCES) > 40
    found = {str(p.relative_to(REPO)): f for p in SOURCES if (f := unsafe_loads(p.read_text()))}
    assert found == {}


def test_saved_views_holding_objects_are_refused(tmp_path):
    path = tmp_path / "views.npz"
    np.savez(path, rgb=np.array([{"payload": 1}], dtype=object), intr=np.array([8, 8, 45.0]))
    with pytest.raises(ValueError, match="allow_pickle"):
        GroundTruthViews.load(path)
