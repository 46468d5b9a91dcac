"""The command line: --help is instant (no torch, no MuJoCo) for every command."""
from __future__ import annotations

import subprocess
import sys

import pytest

from actnerf_lite.__main__ import COMMANDS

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
