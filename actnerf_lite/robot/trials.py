"""Trials of the workcell's actions (the ``workcell flip`` command, the benchmark, the tests):
flips over random placements, and seeded moves over the view shell with the object's true
displacement (a move must never disturb it)."""
from __future__ import annotations

from contextlib import contextmanager
from typing import Callable

import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.robot.truth import Truth
from actnerf_lite.robot.workcell import Workcell


def move_trials(object_name: str, moves: int = 100, seed: int = 0, r_min: float = 0.28, r_max: float = 0.45,
                min_elev_deg: float = 5.0, max_elev_deg: float = 85.0, workcell: Workcell | None = None) -> dict:
    """``moves`` seeded moves, one after the other, to random look-at poses between ``r_min`` and
    ``r_max`` from the object's centre that the reachability map accepts (either arm), from a
    reset workcell. Reports per move the arm, ok/reason and the object's true displacement from
    where it stood before the first move (mm, deg), and the maxima."""
    if moves < 1:
        raise ValueError(f"moves must be at least 1, got {moves}")
    wc = workcell if workcell is not None else Workcell(object_name, seed=seed)
    wc.reset()
    truth = Truth(wc)
    T0 = truth.object_pose()
    c = wc.believed_object_pose[:3, 3]
    rng = np.random.default_rng(seed)
    poses = np.zeros((0, 4, 4))
    while len(poses) < moves:
        cand = geo.look_at(geo.sample_shell(4 * moves, r_min, r_max, rng, min_elev_deg, max_elev_deg, center=c), c)
        poses = np.concatenate([poses, cand[wc.reachable(cand)]])
    rows = []
    for T in poses[:moves]:
        mr = wc.move(T)
        rot, pos = geo.pose_error(T0, truth.object_pose())
        rows.append({"ok": bool(mr.ok), "arm": mr.arm, "reason": mr.reason, "object_shift_mm": 1000 * pos,
                     "object_turn_deg": rot, "seconds_wall": mr.seconds_wall, "seconds_sim": mr.seconds_sim})
    return {
        "object": wc.object_name, "moves": moves, "seed": seed,
        "ok_rate": float(np.mean([r["ok"] for r in rows])),
        "stopped_by_touch": int(sum("touched the object" in r["reason"] for r in rows)),
        "arms_used": sorted({r["arm"] for r in rows if r["ok"]}),
        "max_object_shift_mm": float(max(r["object_shift_mm"] for r in rows)),
        "max_object_turn_deg": float(max(r["object_turn_deg"] for r in rows)),
        "seconds_wall_per_move": float(np.mean([r["seconds_wall"] for r in rows])),
        "per_move": rows,
    }


def flip_trials(object_name: str, trials: int = 10, seed: int = 0, max_yaw_deg: float = 15.0,
                max_offset_m: float = 0.01, workcell: Workcell | None = None) -> dict:
    """Flip the object from ``trials`` random placements (yaw within +-``max_yaw_deg``, position
    offsets within +-``max_offset_m`` per axis), each with the default grasp: success rate,
    per-trial errors against the intended pose, and timings."""
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    wc = workcell if workcell is not None else Workcell(object_name, seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(trials):
        yaw = float(rng.uniform(-max_yaw_deg, max_yaw_deg))
        off = rng.uniform(-max_offset_m, max_offset_m, size=2)
        wc.reset(yaw_deg=yaw, offset_xy=tuple(off))
        r = wc.flip()
        rows.append({"trial": i, "yaw_deg": round(yaw, 2), "offset_mm": np.round(off * 1000, 1).tolist(),
                     "ok": bool(r.ok), "reason": r.reason, "arm": r.arm,
                     "rot_err_deg": float(r.rot_err_deg), "pos_err_m": float(r.pos_err_m),
                     "seconds_wall": float(r.seconds_wall), "seconds_sim": float(r.seconds_sim)})
    ok = [r for r in rows if r["ok"]]
    return {
        "object": wc.object_name, "trials": trials, "seed": seed,
        "success_rate": len(ok) / trials,
        "seconds_wall_per_flip": float(np.mean([r["seconds_wall"] for r in rows])),
        "seconds_sim_per_flip": float(np.mean([r["seconds_sim"] for r in rows])),
        "rot_err_deg_median": float(np.median([r["rot_err_deg"] for r in ok])) if ok else float("nan"),
        "pos_err_m_median": float(np.median([r["pos_err_m"] for r in ok])) if ok else float("nan"),
        "per_trial": rows,
    }



@contextmanager
def occluding_captures(wc: Workcell, when: Callable[[], bool], frac: float = 0.55):
    """Occlusion studies: while active, every capture for which ``when()`` is true is taken with the
    other arm placed between the camera and the object (:func:`place_arm_between`), which is put
    back right after the image, so the physics never sees it."""
    import mujoco

    original = wc.capture

    def capture(arm: str | None = None):
        if not when():
            return original(arm)
        arm = arm or wc.active_arm
        qpos, qvel = wc.data.qpos.copy(), wc.data.qvel.copy()
        place_arm_between(wc, arm, frac)
        try:
            return original(arm)
        finally:
            wc.data.qpos[:], wc.data.qvel[:] = qpos, qvel
            mujoco.mj_forward(wc.model, wc.data)

    wc.capture = capture
    try:
        yield wc
    finally:
        del wc.capture


def place_arm_between(wc: Workcell, capturing_arm: str, frac: float = 0.55) -> bool:
    """Occlusion studies: put the other arm's camera on the line from the object's believed centre
    to ``capturing_arm``'s camera, ``frac`` of the way out, by IK and without a path (the moves'
    checks would park it), so that its hand and links hide part of the object from that camera.
    Returns whether the IK reached the point."""
    import mujoco

    other = "right" if capturing_arm == "left" else "left"
    c = wc.believed_object_pose[:3, 3]
    p = c + frac * (wc.camera_pose(capturing_arm)[:3, 3] - c)
    res = wc.solve_ik(other, geo.look_at(p[None], c)[0])
    wc.data.qpos[wc.arms[other].qpos] = res.q
    mujoco.mj_forward(wc.model, wc.data)
    return bool(res.pos_err_m < 0.005)
