"""Package structure: imports run only down the stage order (imports inside functions included), no
import cycle, every module imports on its own, and the flip builds on the workcell's public
primitives only."""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import actnerf_lite

ROOT = Path(actnerf_lite.__file__).parent


def module_imports() -> dict[str, set[str]]:
    """{module: kit modules it imports anywhere in its source}."""
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = ("actnerf_lite",) + p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    graph = {m: set() for m in mods}
    for m, p in mods.items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            graph[m] |= {n for n in names if n in mods and n != m and not m.startswith(n + ".")}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        path.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                return path[path.index(v):] + [v]
            if v not in state and (cycle := visit(v)):
                return cycle
        path.pop()
        state[u] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m)):
            return cycle
    return None


#: The stages, lowest first: a module may import its own stage and the ones before it. "core" is the
#: package's top-level modules (geometry, cameras, configs, seeds, constants, run folders, plots).
STAGES = ("core", "objects", "nerf", "perception", "robot", "active", "experiments", "teach", "commands")


def stage_of(module: str) -> str:
    """The stage a module belongs to: its subpackage, "core" for a top-level module, "commands" for
    the ``python -m`` entry point."""
    parts = module.split(".")
    if module == "actnerf_lite.__main__":
        return "commands"
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in STAGES) else "core"


def imports_up_the_stages(graph: dict[str, set[str]]) -> list[str]:
    """Every import from a lower stage into a higher one, as "importer -> imported"."""
    return sorted(f"{m} -> {d}" for m, deps in graph.items() if m != "actnerf_lite" for d in deps
                  if STAGES.index(stage_of(d)) > STAGES.index(stage_of(m)))


def test_imports_run_only_down_the_stage_order():
    graph = module_imports()
    assert {stage_of(m) for m in graph} == set(STAGES), "every stage has modules, and no module is outside them"
    assert stage_of("actnerf_lite.nerf.ensemble") == "nerf" and stage_of("actnerf_lite.geometry") == "core"
    assert imports_up_the_stages(graph) == []
    # the checker sees an upward import when there is one
    bad = dict(graph)
    bad["actnerf_lite.nerf.ensemble"] = graph["actnerf_lite.nerf.ensemble"] | {"actnerf_lite.active.loop"}
    assert imports_up_the_stages(bad) == ["actnerf_lite.nerf.ensemble -> actnerf_lite.active.loop"]


def test_perception_does_not_import_the_simulator():
    graph = module_imports()
    perception = [m for m in graph if stage_of(m) == "perception"]
    assert "actnerf_lite.perception.grasping" in perception
    for m in perception:
        assert not any(d.startswith("actnerf_lite.robot") for d in graph[m]), m


def test_no_import_cycle_in_the_package():
    graph = module_imports()
    assert "actnerf_lite.robot.scene" in graph["actnerf_lite.robot.workcell"]
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]  # the finder finds one


# Imports each module first, alone: the kit's modules are dropped from sys.modules before each one
# (third-party libraries stay loaded, so the whole walk costs one torch import). A cycle at module
# level shows up here as an ImportError from a partially initialised module, whichever module
# Python happens to reach first in the test process.
IMPORT_EACH = """
import importlib, json, sys, traceback
failed = {}
for name in json.loads(sys.argv[1]):
    for k in [k for k in sys.modules if k == "actnerf_lite" or k.startswith("actnerf_lite.")]:
        del sys.modules[k]
    try:
        importlib.import_module(name)
    except Exception:
        failed[name] = traceback.format_exc(limit=-3)
print(json.dumps(failed))
"""


def test_every_module_imports_first_and_alone():
    names = sorted(module_imports())
    assert len(names) > 40 and "actnerf_lite.robot.flip" in names and "actnerf_lite.commands.run" in names
    env = dict(os.environ, PYTHONPATH=str(ROOT.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", IMPORT_EACH, json.dumps(names)], capture_output=True, text=True,
                         env=env, cwd=ROOT.parent, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    failed = json.loads(out.stdout.strip().splitlines()[-1])
    assert failed == {}, "\n".join(f"{k}:\n{v}" for k, v in failed.items())


def test_flip_uses_only_the_workcells_public_primitives():
    tree = ast.parse((ROOT / "robot" / "flip.py").read_text())
    private = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_"):
            base = node.value
            is_wc = (isinstance(base, ast.Name) and base.id == "wc") or (
                isinstance(base, ast.Attribute) and base.attr == "wc")
            if is_wc:
                private.append(node.attr)
    assert private == []
    graph = module_imports()
    assert "actnerf_lite.robot.workcell" not in graph["actnerf_lite.robot.flip"]
    workcell_top = ast.parse((ROOT / "robot" / "workcell.py").read_text()).body
    top_imports = {n.module for n in workcell_top if isinstance(n, ast.ImportFrom)}
    assert "actnerf_lite.robot.flip" not in top_imports
