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
    parser = build_parser()
    for command in ("run", "fit"):
        args = parser.parse_args([command, "--object", "chair.obj", "--size", "0.15", "--up-axis", "y"])
        assert (args.object, args.size, args.up_axis) == ("chair.obj", 0.15, "y")
        assert (parser.parse_args([command]).size, parser.parse_args([command]).up_axis) == (None, "z")
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--up-axis", "x"])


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
