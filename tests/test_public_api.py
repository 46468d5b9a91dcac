"""The package's public API: every name a script imports from ``actnerf_lite`` resolves, lazily."""
import subprocess
import sys

import pytest

import actnerf_lite


@pytest.mark.parametrize("name", sorted(actnerf_lite.PUBLIC_API))
def test_every_public_name_resolves_to_its_stage_module(name):
    value = getattr(actnerf_lite, name)
    assert getattr(value, "__module__", actnerf_lite.PUBLIC_API[name]).startswith(actnerf_lite.PUBLIC_API[name])


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        actnerf_lite.Nope  # noqa: B018


def test_importing_the_package_loads_neither_torch_nor_mujoco():
    code = "import sys, actnerf_lite; print('torch' in sys.modules, 'mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]
