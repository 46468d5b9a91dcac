"""Table III's post-flip cases from real workcell flips: the true pose is the simulator's (turned
over), the captures are the arms' (segmented masks that cover the object where the truth says it
is), and a fast table3 run on one real-flip case reports every row."""
from __future__ import annotations

import numpy as np
import pytest

from actnerf_lite.cameras import project_points
from actnerf_lite.configs import RecoveryConfig, Table3Config
from actnerf_lite.experiments import TABLE_ROWS, real_flip_cases, table3
from actnerf_lite.objects import load_object


def test_real_flip_cases_are_turned_over_and_seen_by_the_arms():
    (case,), intr, flips = real_flip_cases("rubiks", 1, seed=5, image_size=32)
    assert flips >= 1 and intr.width == 32
    assert case.T_true[:3, 2] @ [0.0, 0.0, 1.0] < -0.9  # the simulator's pose: upside down
    assert case.T_nominal[:3, 2] @ [0.0, 0.0, 1.0] < -0.99  # the intended pose too
    rot, pos = case.error
    assert rot < 20.0 and pos < 0.05  # a flip lands near where it was meant to
    obj = load_object("rubiks")
    # the object rests on the table: the true centre is half its height above the table top
    assert case.T_true[2, 3] == pytest.approx(case.T_nominal[2, 3], abs=0.005)
    assert 1 <= len(case.captures) <= 4 and len(case.T_world_cams) == len(case.captures)
    for rgb, mask, T_world_cam in case.captures:
        assert rgb.shape == (32, 32, 3) and mask.shape == (32, 32) and mask.any()
        u, v = project_points(case.T_true[None, :3, 3], T_world_cam, intr)[0]  # the true centre, seen
        assert mask[int(v), int(u)]
        side_px = intr.focal * obj.extents[0] / np.linalg.norm(T_world_cam[:3, 3] - case.T_true[:3, 3])
        assert 0.5 * side_px ** 2 < mask.sum() < 3.0 * side_px ** 2  # about the cube's size in the image


def test_table3_from_one_real_flip_fast(tmp_path):
    small = RecoveryConfig(optimisers=("nelder-mead", "cobyla", "powell", "adam"), n_starts=1, max_evals=20,
                           adam_steps=10, polish_steps=5)
    cfg = Table3Config(n_cases=1, fit_steps=60, recovery=small)
    out = table3(("rubiks",), cfg, tmp_path, progress=False)
    assert out["cases"] == 1 and out["per_object"]["rubiks"]["flips"] >= 1
    assert {r["optimiser"] for r in out["rows"]} == {"Nelder-Mead", "COBYLA", "Powell", "Combined", "Adam (iNeRF)"}
    assert len(out["rows"]) == 2 * len(TABLE_ROWS)
    assert all(r["tight_pct"] in (0.0, 100.0) and r["loose_pct"] >= r["tight_pct"] for r in out["rows"])
    assert "real workcell flips" in (tmp_path / "table3.md").read_text()
    with pytest.raises(ValueError, match="case_source"):
        table3(("rubiks",), Table3Config(n_cases=1, case_source="dream"), tmp_path)
