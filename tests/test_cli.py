"""The command line: --help is instant (no torch, no MuJoCo) for every command; the user-mesh flags; bad input
is one line on the terminal."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from actnerf_lite.__main__ import COMMANDS, build_parser, main

PROBE = ("import sys, runpy; sys.argv = ['actnerf_lite'] + sys.argv[1:]\n"
         "try:\n    runpy.run_module('actnerf_lite', run_name='__main__')\nexcept SystemExit:\n    pass\n"
         "heavy = sorted(m for m in ('torch', 'mujoco', 'mink', 'scipy', 'trimesh') if m in sys.modules)\n"
         "print('HEAVY', ','.join(heavy))")


@pytest.mark.parametrize("argv", [["--help"]] + [[name, "--help"] for name in COMMANDS])
def test_help_imports_neither_torch_nor_mujoco(argv):
    p = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=60)
    assert "usage:" in p.stdout, p.stderr
    heavy = p.stdout.strip().splitlines()[-1]
    assert heavy == "HEAVY", f"`python -m actnerf_lite {' '.join(argv)}` imported {heavy[6:]}"


# ---------------------------------------------------------------------------------------- user meshes, bad input
def test_run_and_fit_take_a_size_and_an_up_axis():
    from actnerf_lite.cli_flags import config_from_args
    from actnerf_lite.configs import LoopConfig

    parser = build_parser()
    args = parser.parse_args(["fit", "--object", "chair.obj", "--size", "0.15", "--up-axis", "y"])
    assert (args.object, args.size, args.up_axis) == ("chair.obj", 0.15, "y")
    assert (parser.parse_args(["fit"]).size, parser.parse_args(["fit"]).up_axis) == (None, "z")
    cfg = config_from_args(parser.parse_args(["run", "--object", "chair.obj", "--size", "0.15", "--up-axis", "y"]),
                           LoopConfig)
    assert (cfg.object, cfg.object_size, cfg.up_axis) == ("chair.obj", 0.15, "y")
    assert config_from_args(parser.parse_args(["run"]), LoopConfig) == LoopConfig()
    for command in ("run", "fit"):
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--up-axis", "x"])


def test_run_takes_every_mask_source_the_loop_knows():
    from actnerf_lite.cli_flags import config_from_args
    from actnerf_lite.configs import LoopConfig

    parser = build_parser()
    for masks in ("classical", "sim", "none"):  # none: the whole captures train (Fig. 6 without S)
        assert config_from_args(parser.parse_args(["run", "--masks", masks]), LoopConfig).masks == masks
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "--masks", "grounded-sam"])


class Stop(ValueError):
    """Raised by the stand-ins below once they have seen what the command passes on."""


def test_the_flags_reach_the_loop_and_the_fit_and_a_mesh_in_other_units_asks_for_size(tmp_path, monkeypatch,
                                                                                         capsys):
    import actnerf_lite.active.loop
    import actnerf_lite.nerf.training
    from actnerf_lite.active.loop import default_run_dir
    from actnerf_lite.configs import LoopConfig
    from actnerf_lite.objects import load_object

    seen = {}

    def loop(cfg, out, **kw):
        seen["run"] = cfg
        raise Stop("stopped")

    def fit_object(obj, **kw):
        seen["fit"] = (obj, kw)
        raise Stop("stopped")

    monkeypatch.setattr(actnerf_lite.active.loop, "ActiveLearningLoop", loop)
    monkeypatch.setattr(actnerf_lite.nerf.training, "fit_object", fit_object)
    mesh = str(load_object("spam", size=15.0).export(tmp_path / "huge"))  # a 15 cm can written in centimetres
    for command in ("run", "fit"):
        assert main([command, "--object", mesh, "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: {mesh} is 15 m across in its own units") and "--size" in err
        assert "\n" not in err and command not in seen
        assert main([command, "--object", mesh, "--size", "0.15", "--up-axis", "y", "--out", str(tmp_path / "r")]) == 2
        assert capsys.readouterr().err.strip() == "error: stopped"
    cfg = seen["run"]
    assert (cfg.object, cfg.object_size, cfg.up_axis) == (mesh, 0.15, "y")
    assert seen["fit"] == (mesh, {**seen["fit"][1], "size": 0.15, "up_axis": "y"})
    # the run folder's name does not change: a default run is where it always was
    assert default_run_dir(LoopConfig()) == Path("runs/cheezit_ours_flip_s0")
    assert default_run_dir(cfg) == default_run_dir(LoopConfig(object=mesh)) == Path("runs/mesh_ours_flip_s0")


def test_counts_and_sizes_are_checked_with_messages_that_match_the_rule():
    from dataclasses import replace

    from actnerf_lite.active.loop import check_config
    from actnerf_lite.configs import LoopConfig

    cfg = LoopConfig()
    assert check_config(replace(cfg, iterations=0)).iterations == 0  # the start alone is a run
    bad = {"iterations": (-1, "iterations must be an integer >= 0 (0: only the start), got -1"),
           "members": (0, "members must be an integer >= 1, got 0"),
           "initial_views": (2.5, "initial_views must be an integer >= 1, got 2.5"),
           "object_size": (-0.1, "object_size must be a positive number of metres (largest extent), got -0.1"),
           "up_axis": ("x", "up_axis must be 'z' or 'y' (the mesh file's up direction), got 'x'")}
    for name, (value, message) in bad.items():
        with pytest.raises(ValueError) as e:
            check_config(replace(cfg, **{name: value}))
        assert str(e.value) == message


def test_a_bad_count_on_the_command_line_is_one_line(tmp_path, capsys):
    assert main(["run", "--iterations", "-1", "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err == "error: iterations must be an integer >= 0 (0: only the start), got -1\n"
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(not Path("/etc/passwd").is_file(), reason="needs a text file that is no mesh")
@pytest.mark.parametrize("command", ["run", "fit"])
def test_a_file_that_is_no_mesh_is_one_line_on_the_terminal(tmp_path, command):
    p = subprocess.run([sys.executable, "-m", "actnerf_lite", command, "--object", "/etc/passwd",
                        "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.splitlines() == ["error: /etc/passwd is not a mesh file this kit can read: the kit accepts one of "
                                     "basket, cheezit, mug, rubiks, spam or a textured .obj (its .mtl and texture "
                                     "image next to it)"]


# ---------------------------------------------------------------------------------- flags made from the configs
def _other_value(value, hint):
    """A value of a field's type unlike ``value`` (what the round trip below sets)."""
    import typing

    from actnerf_lite.cli_flags import _unwrap

    base, _ = _unwrap(hint)
    if base is bool:
        return not value
    if base is int:
        return (value or 0) + 3
    if base is float:
        return (value or 0.0) + 0.25
    if typing.get_origin(base) is tuple:
        item = typing.get_args(base)[0]
        n = len(value) if value else 1
        return tuple(item(k + 2) if item is not str else f"s{k}" for k in range(n))
    return "other"


def _argv(flag: str, value) -> list[str]:
    if isinstance(value, bool):
        return [flag if value else "--no-" + flag[2:]]
    return [flag, *map(str, value)] if isinstance(value, tuple) else [flag, str(value)]


def test_every_loop_setting_nested_ones_too_can_be_set_on_the_command_line_and_round_trips():
    import functools

    from actnerf_lite.cli_flags import config_fields, config_from_args
    from actnerf_lite.commands.run import FLAGS
    from actnerf_lite.configs import LoopConfig

    parser = build_parser()
    default = LoopConfig()
    paths = list(config_fields(LoopConfig))
    assert any("." in path for path, *_ in paths)  # the nested stages' settings are there
    for path, f, hint, _ in paths:
        old = functools.reduce(getattr, path.split("."), default)
        choices = FLAGS.get(path, {}).get("choices") or f.metadata.get("choices")
        value = next(c for c in choices if c != old) if choices else _other_value(old, hint)
        flag = FLAGS.get(path, {}).get("option_strings", ["--" + path.replace("_", "-")])[0]
        cfg = config_from_args(parser.parse_args(["run", *_argv(flag, value)]), LoopConfig)
        assert functools.reduce(getattr, path.split("."), cfg) == value, path
        # ... and nothing else changed
        head, _, name = path.rpartition(".")
        back = functools.reduce(getattr, head.split("."), cfg) if head else cfg
        assert replace_field(cfg, path, old) == default, path
        assert getattr(back, name) == value


def replace_field(cfg, path: str, value):
    from dataclasses import replace

    head, _, rest = path.partition(".")
    if not rest:
        return replace(cfg, **{head: value})
    return replace(cfg, **{head: replace_field(getattr(cfg, head), rest, value)})


def test_the_old_spellings_still_work():
    from actnerf_lite.cli_flags import config_from_args
    from actnerf_lite.configs import LoopConfig, PlannerConfig

    parser = build_parser()
    cfg = config_from_args(parser.parse_args(
        ["run", "--object", "mug", "--policy", "random", "--iterations", "2", "--seed", "1", "--no-flip",
         "--measure", "entropy", "--steps-per-iteration", "7", "--oracle-pose", "--no-refine-pose",
         "--min-views-before-flip", "3", "--budget", "2"]), LoopConfig)
    assert (cfg.object, cfg.policy, cfg.iterations, cfg.seed, cfg.flip, cfg.steps_per_iteration) == (
        "mug", "random", 2, 1, False, 7)
    assert (cfg.planner.measure, cfg.oracle_pose, cfg.refine_pose, cfg.min_views_before_flip, cfg.budget) == (
        "entropy", True, False, 3, 2.0)
    from actnerf_lite.commands.plan import planner_config

    pc = planner_config(parser.parse_args(["plan", "--candidates", "30", "--k", "2", "--no-flip", "--lam", "0.5",
                                           "--refine", "none", "--score-image-size", "9"]))
    assert pc == PlannerConfig(n_candidates=30, k=2, allow_flip=False, lam=0.5, refine="none", score_image_size=9)
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "--measure", "depth"])  # ours' measures of Table II only


def test_help_lists_every_setting_with_its_doc_and_both_defaults(monkeypatch):
    import re

    from actnerf_lite.cli_flags import config_fields, field_doc
    from actnerf_lite.commands.run import FLAGS

    monkeypatch.setenv("COLUMNS", "1000")  # one line per flag
    text = build_parser()._subparsers._group_actions[0].choices["run"].format_help()
    text = re.sub(r"\s+", " ", text)
    from actnerf_lite.configs import LoopConfig

    for path, f, _, owner in config_fields(LoopConfig):
        flag = FLAGS.get(path, {}).get("option_strings", ["--" + path.replace("_", "-")])[0]
        assert flag in text, path
        doc = FLAGS.get(path, {}).get("help") or field_doc(owner, f.name)
        assert " ".join(doc.split()) in text, path
    assert "--planner.k K diverse candidates refined per branch (default 10, fast 4)" in text
    assert "--iterations ITERATIONS default 20, fast 3" in text
    assert field_doc(LoopConfig, "eval_every") == "0: only the start and the end"
    from actnerf_lite.configs import FitConfig

    assert field_doc(FitConfig, "lr").startswith("Adam's learning rate")  # stated once, on the base class


def test_a_flag_of_another_table_is_refused(tmp_path, capsys):
    assert main(["reproduce", "table1", "--no-run", "--out", str(tmp_path), "--table3.fit-steps", "5"]) == 2
    assert capsys.readouterr().err == "error: table1 does not take --table3.fit-steps\n"


def test_run_follows_the_protocol_it_is_given_and_flags_beside_it_win(monkeypatch):
    import actnerf_lite.active.loop

    seen = []

    def loop(cfg, out, **kw):
        seen.append(cfg)
        raise Stop("stopped")

    monkeypatch.setattr(actnerf_lite.active.loop, "ActiveLearningLoop", loop)
    for argv in (["run"], ["run", "--protocol", "paper"], ["run", "--protocol", "paper", "--refine-pose"]):
        assert main(argv + ["--out", "unused"]) == 2
    kit, paper, mixed = seen
    assert (kit.refine_pose, kit.activenerf.loss) == (True, "stable")
    assert (paper.refine_pose, paper.min_views_before_flip, paper.activenerf.loss) == (False, 0, "activenerf")
    assert (mixed.refine_pose, mixed.min_views_before_flip) == (True, 0)
