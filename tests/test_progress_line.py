"""The loop's per-iteration progress line (``loop.describe``): what it prints for each policy."""
from __future__ import annotations

from actnerf_lite.active.loop import describe

SECONDS = {"grasp": 0.5, "decide": 1.0, "move_capture": 0.5, "flip_recovery": 0.0, "train": 2.0, "evaluate": 0.0}


def record(**kw) -> dict:
    """A move record as the loop writes it (iterations.jsonl), with ``kw`` on top."""
    rec = {"iteration": 4, "kind": "move", "arm": "left", "U": 1.926, "Gamma": 0.245, "L": -1.681,
           "cumulative_cost": 0.87, "grasp": {"flip_possible": True, "score": 129.2, "threshold": 100.0},
           "seconds": dict(SECONDS)}
    rec.update(kw)
    return rec


def test_ours_prints_u_l_and_the_grasp_score_against_the_threshold():
    line = describe(record(), 20)
    assert line.startswith("it  4/20 move left ")
    assert "U  1.926" in line and "L -1.681" in line and "cost  0.87" in line
    assert "G_s  129 >= 100" in line and "too few views" not in line
    assert line.endswith("4.0 s")


def test_a_baseline_prints_no_uncertainty_and_no_nan():
    line = describe(record(U=float("nan"), L=float("nan"), grasp={"flip_possible": False, "score": 68.0,
                                                                    "threshold": 100.0}), 20)
    assert "nan" not in line.lower() and " U " not in line and " L " not in line
    assert "G_s   68 <  100" in line


def test_the_grasp_line_says_when_the_flip_waits_for_views_and_when_no_grasp_scored():
    waiting = describe(record(grasp={"flip_possible": True, "score": 150.0, "threshold": 100.0,
                                     "waiting_for_views": True}), 20)
    assert "G_s  150 >= 100 (too few views to flip)" in waiting
    none = describe(record(grasp={"flip_possible": False, "score": float("nan"), "threshold": 100.0}), 20)
    assert "G_s -" in none and "nan" not in none.lower()
    after_flip = describe({k: v for k, v in record().items() if k != "grasp"}, 20)  # no grasp check is left
    assert "G_s" not in after_flip


def test_a_flip_prints_its_pose_error_and_the_start_its_views():
    flip = describe(record(kind="flip", flip={"ok": True, "true_rot_err_deg": 0.4547, "true_pos_err_m": 0.00056}), 20)
    assert "flip ok (pose error 0.45 deg / 0.6 mm)" in flip
    start = describe({"iteration": 0, "kind": "start", "views": 5, "seconds": dict(SECONDS),
                      "psnr": {"psnr": 19.4, "psnr_exposed": 20.12, "psnr_unexposed": 18.69}}, 20)
    assert start.startswith("it  0/20 start: 5 views") and "PSNR 19.40 dB (exposed 20.12, unexposed 18.69)" in start
