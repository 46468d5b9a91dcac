"""Reproductions of the paper's tables: a small registry, ``TABLES[name] = (function, config
class)``; ``function(objects, config, out_dir) -> dict``. Tables I and II and the budget rows are
sweeps of active-learning runs (:mod:`actnerf_lite.tables`); Table III is below.

``python -m actnerf_lite reproduce <name>`` runs one of them (``commands/reproduce.py``). Each table
function writes ``<name>.md`` and ``<name>.csv`` into ``out_dir`` and returns a summary dict.

Table III (pose re-acquisition, :func:`table3`): per object, a well-fitted ensemble (ground-truth
views over the whole sphere, :func:`actnerf_lite.training.fit_object`), then ``n_cases`` seeded
post-flip cases and a recovery from the nominal pose with every optimiser, single- and multi-image
(:class:`actnerf_lite.configs.Table3Config`). The cases come from real flips in the workcell
(:func:`real_flip_cases`: random placements, the flip of the default grasp, the intended pose as
the nominal one, 4 recovery captures taken by the arms and segmented; a mug flip lands about 2 cm /
10 deg off) or, with ``case_source="synthetic"``, from seeded errors (:func:`post_flip_cases`: yaw
within +-15 deg, 2 mm to 1 cm, ground-truth renders from 4 known cameras). The
"Combined" row is the recovery's result: the lowest loss over every run, polished by Adam. Success:
tight < 2 deg and < 0.5 cm, loose < 5 deg and < 1 cm.

Measured from real flips (``Table3Config(n_cases=6)``: 6 cases per object, 30 in all, 31 flips;
2 CPU cores at load 5-8, 2341 s): Combined multi-image tight 100 %, loose 100 % (single-image
100 / 100; Powell multi 100 / 100, Nelder-Mead 97 / 100, COBYLA 80 / 97, Adam 93 / 93). The mug's
flips land 10.5-10.8 deg and 2-4 cm off the intended pose, the others within 2.2 deg / 5.5 mm.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite import tables
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.config import fast_or
from actnerf_lite.configs import GSRConfig, SweepConfig, Table3Config
from actnerf_lite.geometry import recovery_cameras
from actnerf_lite.gsr import gsr_table
from actnerf_lite.objects import OBJECT_NAMES
from actnerf_lite.pose_recovery import reacquire
from actnerf_lite.progress import track
from actnerf_lite.protocols import LOOSE, TIGHT, write_table

#: Paper's Table III, (tight %, loose %) per (row, multi-image).
PAPER_TABLE3: dict[tuple[str, bool], tuple[float, float]] = {
    ("nelder-mead", False): (17.9, 30.8), ("nelder-mead", True): (33.3, 59.0),
    ("cobyla", False): (5.1, 7.7), ("cobyla", True): (23.1, 51.3),
    ("powell", False): (51.3, 56.4), ("powell", True): (61.5, 64.1),
    ("combined", False): (51.3, 61.5), ("combined", True): (69.2, 82.1),
}
ROW_NAMES = {"nelder-mead": "Nelder-Mead", "cobyla": "COBYLA", "powell": "Powell",
             "combined": "Combined", "adam": "Adam (iNeRF)"}
TABLE_ROWS = ("nelder-mead", "cobyla", "powell", "combined", "adam")
TABLE_ROOT_Z = 0.40  # table top of the workcell (world frame)
#: Where Table III's post-flip cases come from (:class:`Table3Config`.case_source).
CASE_SOURCES = ("flips", "synthetic")
#: The recovery captures: 64 px (at 32 px a 5 deg turn of the small objects is under a pixel).
CAPTURE_INTR = Intrinsics(64, 64, 45.0)


@dataclass
class PoseCase:
    """One post-flip situation: the intended pose, the true one, and the known cameras."""

    T_nominal: np.ndarray
    T_true: np.ndarray
    T_world_cams: np.ndarray  # (K, 4, 4)
    #: the recovery captures (rgb, mask, T_world_cam) when taken in the workcell (None: render them)
    captures: list | None = None

    @property
    def error(self) -> tuple[float, float]:
        return geo.pose_error(self.T_nominal, self.T_true)


def post_flip_cases(obj, n: int, seed: int, max_yaw_deg: float = 15.0,
                    pos_range_m: tuple[float, float] = (0.002, 0.010), n_cameras: int = 4) -> list[PoseCase]:
    """``n`` seeded post-flip errors: the intended pose is upside down on the table (flipped about
    x), the true one turned by a yaw in +-``max_yaw_deg`` and shifted horizontally."""
    rng = np.random.default_rng(seed)
    T_nom = geo.flip_transform("x")
    T_nom[2, 3] = TABLE_ROOT_Z + obj.height / 2
    cams = recovery_cameras(T_nom[:3, 3], obj.view_radius, n_cameras)
    cases = []
    for _ in range(n):
        yaw = rng.uniform(-max_yaw_deg, max_yaw_deg)
        ang = rng.uniform(0, 2 * np.pi)
        shift = rng.uniform(*pos_range_m) * np.array([np.cos(ang), np.sin(ang), 0.0])
        R = Rotation.from_euler("z", yaw, degrees=True).as_matrix() @ T_nom[:3, :3]
        cases.append(PoseCase(T_nom.copy(), geo.make_pose(R, T_nom[:3, 3] + shift), cams))
    return cases


def real_flip_cases(name: str, n: int, seed: int, image_size: int = 64, max_yaw_deg: float = 45.0,
                    max_offset_m: float = 0.02, n_cameras: int = 4) -> tuple[list[PoseCase], Intrinsics, int]:
    """``n`` post-flip cases from real flips in the workcell: the object put down upright (a yaw
    within +-``max_yaw_deg`` of the workcell's placement, an offset within ``max_offset_m``),
    flipped with the default grasp (:meth:`~actnerf_lite.sim.workcell.Workcell.flip`); the nominal
    pose is the flip's intended one, the true pose the simulator's, and the recovery captures are
    taken by the arms from ``n_cameras`` cameras around the nominal pose and segmented
    (:func:`actnerf_lite.segmentation.segment`), as the loop does. A flip that does not turn the
    object over (or leaves no capture) is redrawn, at most ``3 n`` draws in all. Returns the cases,
    the captures' camera and the number of flips executed."""
    from actnerf_lite.segmentation import segment
    from actnerf_lite.sim.truth import Truth
    from actnerf_lite.sim.workcell import Workcell

    rng = np.random.default_rng(seed)
    wc = Workcell(name, seed=seed, image_size=image_size)
    truth, table_z = Truth(wc), wc.layout.table_top_z
    cases, flips = [], 0
    try:
        while len(cases) < n and flips < 3 * n:
            r, a = max_offset_m * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            wc.reset(yaw_deg=float(rng.uniform(-max_yaw_deg, max_yaw_deg)),
                     offset_xy=(float(r * np.cos(a)), float(r * np.sin(a))))
            res = wc.flip()
            flips += 1
            if res.seconds_sim == 0.0 or truth.object_up_axis()[2] > -0.9:
                continue  # not executed, or not turned over: no re-acquisition case
            T_nom = res.T_world_obj_intended
            wc.set_believed_object_pose(T_nom)  # the moves plan around the intended pose
            cams = recovery_cameras(T_nom[:3, 3], wc.obj.view_radius, n_cameras)
            caps = []
            for T in cams:
                if not wc.move(T).ok:
                    continue
                cap = wc.capture()
                mask = segment(cap.rgb, cap.depth, cap.intr, cap.T_world_cam, table_height=table_z,
                               centre_world=np.array([T_nom[0, 3], T_nom[1, 3], table_z]))
                if mask.sum() >= 4:
                    caps.append((cap.rgb, mask, cap.T_world_cam))
            if caps:
                cases.append(PoseCase(T_nom.copy(), truth.object_pose(), np.stack([c[2] for c in caps]), caps))
    finally:
        wc.close()
    return cases, wc.intr, flips


def render_captures(renderer, T_world_obj: np.ndarray, T_world_cams: np.ndarray) -> list[tuple]:
    """Ground-truth captures ``(rgb, mask, T_world_cam)`` of the object at ``T_world_obj``."""
    views = renderer.render(geo.invert(T_world_obj)[None] @ T_world_cams)
    return [(views.rgb[k], views.mask[k], T_world_cams[k]) for k in range(len(T_world_cams))]


def within(T_est: np.ndarray, T_true: np.ndarray, bound: tuple[float, float]) -> bool:
    rot, trans = geo.pose_error(T_est, T_true)
    return rot < bound[0] and trans < bound[1]


def _row_result(rec, row: str) -> tuple[np.ndarray, float]:
    """The pose one table row takes from a recovery, and that row's seconds: an optimiser's best
    run, or the recovery's own result for "combined" (every run, then the Adam polish)."""
    if row == "combined":
        return rec.T_world_obj, rec.seconds
    runs = [r for r in rec.runs if r.optimiser == row]
    return min(runs, key=lambda r: r.loss).T_world_obj, sum(r.seconds for r in runs)


def table3(objects: tuple[str, ...] | None = None, config: Table3Config | None = None, out_dir: str | Path = ".",
           progress: bool = True) -> dict:
    """Reproduce Table III; writes ``table3.md`` and ``table3.csv`` to ``out_dir``.

    ``objects``: default all five (fast mode: cheezit); ``config``: cases per object, seed and the
    recovery protocol and the training steps of each object's model (:class:`Table3Config`), fitted
    on ground-truth views over the whole sphere; captures are 64 px from 4 cameras.
    """
    from actnerf_lite.training import fit_object
    from actnerf_lite.views import GroundTruthRenderer

    cfg = config if config is not None else Table3Config()
    objects = tuple(objects) if objects else fast_or(OBJECT_NAMES, ("cheezit",))
    for name in objects:
        if name not in OBJECT_NAMES:
            raise ValueError(f"unknown object {name!r}: choose from {', '.join(OBJECT_NAMES)}")
    if cfg.n_cases < 1:
        raise ValueError(f"n_cases must be >= 1, got {cfg.n_cases}")
    if cfg.case_source not in CASE_SOURCES:
        raise ValueError(f"Table3Config.case_source must be one of {CASE_SOURCES}, got {cfg.case_source!r}")
    rows_needed = set(TABLE_ROWS) - {"combined"}
    if not rows_needed <= set(cfg.recovery.optimisers):
        raise ValueError(f"Table III needs every optimiser: the recovery config runs {cfg.recovery.optimisers}, "
                         f"add {sorted(rows_needed - set(cfg.recovery.optimisers))}")
    seed = cfg.seed
    t_start = time.perf_counter()
    hits = {(row, multi, b): 0 for row in TABLE_ROWS for multi in (False, True) for b in ("tight", "loose")}
    secs = {(row, multi): [] for row in TABLE_ROWS for multi in (False, True)}
    per_object: dict[str, dict] = {}
    case_rows: list[dict] = []  # one per (case, single/multi): the combined result in detail
    total = 0
    for oi, name in enumerate(objects):
        k = OBJECT_NAMES.index(name)  # seeds follow the object, so split runs reproduce a full one
        run = fit_object(name, view_set="sphere", n_views=fast_or(24, 16), image_size=fast_or(64, 32),
                         members=fast_or(5, 3), steps=cfg.fit_steps, seed=seed + k, n_validation=1, progress=False)
        run.renderer.close()
        if cfg.case_source == "flips":
            cases, intr, flips = real_flip_cases(name, cfg.n_cases, seed + 1000 * k, image_size=CAPTURE_INTR.width)
            renderer = None
        else:
            cases, intr, flips = post_flip_cases(run.obj, cfg.n_cases, seed + 1000 * k), CAPTURE_INTR, 0
            renderer = GroundTruthRenderer(run.obj, CAPTURE_INTR)
        if not cases:
            raise RuntimeError(f"table3: no flip of {name} turned it over in {flips} tries")
        ok_obj = 0
        for ci, case in enumerate(track(cases, desc=f"table3 {name}", enabled=progress)):
            caps = case.captures if case.captures is not None else render_captures(renderer, case.T_true,
                                                                                   case.T_world_cams)
            for multi in (False, True):
                rec = reacquire(run.ensemble, caps, intr, case.T_nominal,
                                replace(cfg.recovery, multi=multi, seed=seed + ci))
                for row in TABLE_ROWS:
                    T, s = _row_result(rec, row)
                    secs[(row, multi)].append(s)
                    hits[(row, multi, "tight")] += within(T, case.T_true, TIGHT)
                    hits[(row, multi, "loose")] += within(T, case.T_true, LOOSE)
                    if row == "combined" and multi:
                        ok_obj += within(T, case.T_true, TIGHT)
                rot, trans = geo.pose_error(rec.T_world_obj, case.T_true)
                case_rows.append({"object": name, "case": ci, "images": "multi" if multi else "single",
                                  "start_rot_deg": case.error[0], "start_trans_mm": 1000 * case.error[1],
                                  "rot_deg": rot, "trans_mm": 1000 * trans,
                                  "tight": within(rec.T_world_obj, case.T_true, TIGHT),
                                  "loose": within(rec.T_world_obj, case.T_true, LOOSE),
                                  "loss_per_image": rec.loss_per_image, "ok": rec.ok, "seconds": rec.seconds})
        total += len(cases)
        per_object[name] = {"cases": len(cases), "combined_multi_tight_pct": 100.0 * ok_obj / len(cases),
                            "fit_steps": run.report.steps, "flips": flips,
                            "start_rot_deg_max": max(c.error[0] for c in cases),
                            "start_trans_mm_max": 1000 * max(c.error[1] for c in cases)}
        if renderer is not None:
            renderer.close()
        # written after every object, so that a long run leaves a table even when stopped early
        rows = _table3_rows(hits, secs, total)
        done = objects[:oi + 1]
        note = _table3_note(done, total, cfg, per_object, time.perf_counter() - t_start)
        note += " Combined multi-image tight per object: " + ", ".join(
            f"{k} {v['combined_multi_tight_pct']:.0f} %" for k, v in per_object.items()) + "."
        if len(done) < len(objects):
            note += f" PARTIAL: {len(done)} of {len(objects)} objects done."
        paths = write_table(rows, Path(out_dir), "table3", note)
        write_table(case_rows, Path(out_dir), "table3_cases", "Table III, every case: the combined result.")
    seconds = time.perf_counter() - t_start
    comb = next(r for r in rows if r["optimiser"] == "Combined" and r["images"] == "multi")
    return {"table": "table3", "objects": ",".join(objects), "cases": total,
            "combined_multi_tight_pct": comb["tight_pct"], "combined_multi_loose_pct": comb["loose_pct"],
            "seconds": seconds, "markdown": str(paths[0]), "csv": str(paths[1]), "rows": rows,
            "per_object": per_object, "cases_csv": str(Path(out_dir) / "table3_cases.csv")}


def _table3_rows(hits: dict, secs: dict, total: int) -> list[dict]:
    rows = []
    for row in TABLE_ROWS:
        for multi in (False, True):
            paper = PAPER_TABLE3.get((row, multi), (float("nan"), float("nan")))
            rows.append({
                "optimiser": ROW_NAMES[row], "images": "multi" if multi else "single",
                "tight_pct": 100.0 * hits[(row, multi, "tight")] / total,
                "loose_pct": 100.0 * hits[(row, multi, "loose")] / total,
                "paper_tight_pct": paper[0], "paper_loose_pct": paper[1],
                "seconds_per_recovery": float(np.mean(secs[(row, multi)])),
            })
    return rows


def _table3_note(objects, total, cfg: Table3Config, per_object: dict, seconds: float) -> str:
    rc = cfg.recovery
    if cfg.case_source == "flips":
        start = max(v["start_rot_deg_max"] for v in per_object.values()), max(
            v["start_trans_mm_max"] for v in per_object.values())
        cases = (f"{total} post-flip poses from real workcell flips of the default grasp "
                 f"({sum(v['flips'] for v in per_object.values())} flips; intended pose off the true one by up to "
                 f"{start[0]:.1f} deg / {start[1]:.1f} mm), recovery captures taken by the arms and segmented")
    else:
        cases = f"{total} synthetic post-flip poses (yaw error up to 15 deg, position 2-10 mm), rendered captures"
    return (f"Pose re-acquisition success (Table III). Objects: {', '.join(objects)}; {cases}; loss {rc.loss}; "
            f"each scipy optimiser from the "
            f"nominal pose and {rc.n_starts} perturbed starts, {rc.max_evals} evaluations per run; Adam from the "
            f"nominal pose ({rc.adam_steps} steps); Combined: the lowest loss over every run, then "
            f"{rc.polish_steps} Adam steps from it. Tight: < 2 deg and < 0.5 cm; loose: < 5 deg and < 1 cm. "
            f"Seconds per recovery: wall time of that row's runs, 2 CPU cores. Total {seconds:.0f} s.")


#: Registry used by ``python -m actnerf_lite reproduce``: name -> (function, its config class).
#: (The one-line help of each lives in ``commands/reproduce.py``, which must not import this module
#: for ``--help``.)
TABLES: dict[str, tuple[Callable[..., dict], type]] = {
    "table1": (tables.table1, SweepConfig),
    "table2": (tables.table2, SweepConfig),
    "budget": (tables.budget, SweepConfig),
    "table3": (table3, Table3Config),
    "gsr": (gsr_table, GSRConfig),
}
