"""Fitting, uncertainty, metrics and the fit command, on small fixtures (fast mode)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from actnerf_lite.__main__ import main
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.dataset import ViewDataset
from actnerf_lite.ensemble import FitConfig, NerfEnsemble
from actnerf_lite.metrics import density_mesh, evaluate_psnr, fscore, psnr
from actnerf_lite.objects import load_object
from actnerf_lite.training import fit_object, nearest_view_angle_deg


@pytest.fixture(scope="module")
def rubiks_top():
    """A small ensemble trained on views from above only."""
    return fit_object("rubiks", kind="top", n_views=12, res=32, members=4, steps=100,
                      n_validation=32, seed=0, resolution=32, config=FitConfig(batch_rays=2048),
                      progress=False)


def test_fit_reaches_a_psnr_floor_on_seen_views(rubiks_top):
    q = evaluate_psnr(rubiks_top.ensemble, rubiks_top.validation)
    untrained = NerfEnsemble(rubiks_top.obj.box_half_size, 4, rubiks_top.ensemble.resolution, seed=0)
    q0 = evaluate_psnr(untrained, rubiks_top.validation)
    assert q["psnr_exposed"] > 16.0, q
    assert q["psnr_exposed"] > q0["psnr_exposed"] + 4.0, (q, q0)


def test_variance_is_higher_far_from_the_training_views(rubiks_top):
    r = rubiks_top.ensemble.render(rubiks_top.validation.poses, rubiks_top.intr)
    per_view = r.rgb_variance.numpy().reshape(len(r.rgb_variance), -1).mean(1)
    angle = nearest_view_angle_deg(rubiks_top.validation.poses, rubiks_top.train.poses)
    assert per_view[angle >= 40].mean() > 1.5 * per_view[angle <= 15].mean()


def test_warm_start_continues_and_save_load_roundtrips(tmp_path, rubiks_top):
    ens = rubiks_top.ensemble
    before = ens.total_steps
    rep = ens.fit(rubiks_top.dataset, steps=3, progress=False)
    assert rep.steps == 3 and ens.total_steps == before + 3
    ens.save(tmp_path / "m.pt")
    again = NerfEnsemble.load(tmp_path / "m.pt")
    pose = rubiks_top.validation.poses[:2]
    a = ens.render(pose, rubiks_top.intr).rgb
    b = again.render(pose, rubiks_top.intr).rgb
    assert torch.allclose(a, b)


def test_fscore_of_a_mesh_against_itself_and_a_shifted_copy():
    mesh = load_object("cheezit").mesh
    # two independent samplings of one surface: ~1, short of it only by the sampling density
    assert fscore(mesh, mesh, n_points=20000)["fscore"] > 0.95
    shifted = mesh.copy()
    shifted.apply_translation([0.004, 0.0, 0.0])
    far = mesh.copy()
    far.apply_translation([0.02, 0.0, 0.0])
    f_shift = fscore(shifted, mesh, n_points=20000)["fscore"]
    assert f_shift < 0.9
    assert fscore(far, mesh, n_points=20000)["fscore"] < f_shift


def test_fscore_of_the_fitted_model_beats_an_untrained_one(rubiks_top):
    fitted = fscore(density_mesh(rubiks_top.ensemble), rubiks_top.obj.mesh, n_points=20000)["fscore"]
    empty = NerfEnsemble(rubiks_top.obj.box_half_size, 2, 16, seed=0)
    assert fscore(density_mesh(empty), rubiks_top.obj.mesh, n_points=20000)["fscore"] == 0.0
    assert fitted > 0.1


def test_psnr_known_values():
    a = np.zeros((4, 4, 3))
    assert psnr(a, a + 0.1) == pytest.approx(20.0)
    assert psnr(a, a) == float("inf")


def test_dataset_rejects_bad_input():
    intr = Intrinsics(8, 8)
    ds = ViewDataset()
    with pytest.raises(ValueError, match="empty"):
        NerfEnsemble(0.1, 2, 8).fit(ds, steps=1)
    with pytest.raises(ValueError, match="size mismatch"):
        ds.add(np.zeros((8, 7, 3)), np.zeros((8, 8), bool), np.eye(4), intr)
    with pytest.raises(ValueError, match="NaN"):
        ds.add(np.zeros((8, 8, 3)), np.zeros((8, 8), bool), np.full((4, 4), np.nan), intr)
    with pytest.raises(ValueError, match="budget"):
        ds.add(np.zeros((8, 8, 3)), np.zeros((8, 8), bool), np.eye(4), intr)
        NerfEnsemble(0.1, 2, 8).fit(ds)


def test_fit_command_json(tmp_path, capsys):
    code = main(["fit", "--object", "spam", "--views", "6", "--res", "24", "--members", "2",
                 "--seconds", "2", "--out", str(tmp_path), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("psnr", "psnr_exposed", "psnr_unexposed", "fscore", "variance_near", "variance_far",
                "seconds_fit"):
        assert key in result
    assert (tmp_path / "ensemble.pt").exists() and (tmp_path / "validation.png").exists()


@pytest.mark.parametrize("argv, message", [
    (["fit", "--object", "teapot"], "basket"),
    (["fit", "--object", "/no/such/mesh.obj"], "/no/such/mesh.obj"),
    (["fit", "--object", "mug", "--size", "0"], "size"),
    (["fit", "--object", "mug", "--members", "0"], "members"),
])
def test_fit_command_bad_input_gives_a_clear_error(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and message in err and "Traceback" not in err


def test_a_missing_gl_backend_gives_a_clear_error():
    import os
    import subprocess
    import sys

    env = dict(os.environ, MUJOCO_GL="vulkan-please")
    p = subprocess.run([sys.executable, "-m", "actnerf_lite", "fit", "--seconds", "1"], env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "MUJOCO_GL=egl" in p.stderr and "Traceback" not in p.stderr
