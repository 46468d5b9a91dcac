"""The reachability map over the view shell: the grid, its trilinear interpolation, the map of
each arm (:class:`ReachMap`: computed by IK once per layout and object size, cached under
``~/.cache/actnerf_lite``) and the reach queries the workcell answers from it, and the reachable
share of evenly spread shell views (what the benchmark and the ``workcell reach`` command report).
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.configs import WorkcellConfig
from actnerf_lite.robot.arms import arm_list
from actnerf_lite.robot.ik import IKResult
from actnerf_lite.robot.scene import ARM_NAMES, Layout, cache_dir, object_rest_position

#: Bump when anything that changes reachability results changes (IK, collision rules, margins).
REACH_MAP_VERSION = 4
#: While building the map, a pose whose first two IK starts end this far off is out of reach.
MAP_GIVE_UP_M = 0.04


@dataclass
class ReachGrid:
    """The view-shell grid of a reachability map: camera positions at (radius, elevation,
    azimuth) around ``center``, each looking at ``center``."""

    center: np.ndarray
    radii: np.ndarray
    elevations_deg: np.ndarray
    azimuths_deg: np.ndarray  # [0, 360), uniform step, wraps around

    def poses(self) -> np.ndarray:
        """All grid poses, shape (R, E, A, 4, 4)."""
        r, e, a = np.meshgrid(self.radii, np.radians(self.elevations_deg), np.radians(self.azimuths_deg),
                              indexing="ij")
        eye = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1) * r[..., None]
        eye = eye.reshape(-1, 3) + self.center
        return geo.look_at(eye, self.center).reshape(r.shape + (4, 4))

    def coords(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fractional grid coordinates (radius, elevation, azimuth index) of positions (N, 3)."""
        d = positions - self.center
        r = np.linalg.norm(d, axis=1)
        el = geo.elevation_deg(positions, self.center)
        az = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0
        fr = np.interp(r, self.radii, np.arange(len(self.radii)), left=-1, right=-1)
        fe = np.interp(el, self.elevations_deg, np.arange(len(self.elevations_deg)), left=-1, right=-1)
        fa = az / (self.azimuths_deg[1] - self.azimuths_deg[0])
        return fr, fe, fa


def interpolate_map(grid: ReachGrid, table: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of a 0/1 map (R, E, A) at positions; NaN outside the grid."""
    fr, fe, fa = grid.coords(positions)
    out = np.full(len(positions), np.nan)
    inside = (fr >= 0) & (fe >= 0)
    if not inside.any():
        return out
    fr, fe, fa = fr[inside], fe[inside], fa[inside]
    nr, ne, na = table.shape
    r0 = np.minimum(np.floor(fr).astype(int), nr - 2)
    e0 = np.minimum(np.floor(fe).astype(int), ne - 2)
    a0 = np.floor(fa).astype(int) % na
    wr, we, wa = fr - r0, fe - e0, fa - np.floor(fa)
    val = np.zeros(len(fr))
    for dr in (0, 1):
        for de in (0, 1):
            for da in (0, 1):
                w = (wr if dr else 1 - wr) * (we if de else 1 - we) * (wa if da else 1 - wa)
                val += w * table[r0 + dr, e0 + de, (a0 + da) % na]
    out[inside] = val
    return out


class ReachMap:
    """Which camera poses each arm reaches with the margins, from a precomputed map over the view
    shell around the object at rest.

    ``solve(arm, T, seeds, give_up_m, T_obj)`` is the workcell's clearance-checked wrist IK
    (``T_obj=None``: the object at its believed pose), ``seed_postures(arm, p)`` its IK starts;
    the map is swept with the object at ``placement`` (upright at the table centre, turned by
    ``placement_yaw_deg``) and the other arm parked."""

    def __init__(self, obj, layout: Layout, placement: np.ndarray, placement_yaw_deg: float,
                 solve: Callable[..., IKResult], seed_postures: Callable[[str, np.ndarray], list[np.ndarray]]):
        self.obj, self.layout = obj, layout
        self.placement, self.placement_yaw_deg = placement, placement_yaw_deg
        self.solve, self.seed_postures = solve, seed_postures
        self._maps: tuple[ReachGrid, dict[str, np.ndarray]] | None = None

    def reachable(self, poses_world: np.ndarray, arm: str = "either", max_ik: int = 0) -> np.ndarray:
        """Which camera poses (N, 4, 4) some arm (or the given one) can reach with the margins.

        Looks poses up in the map. Poses between reachable and unreachable cells, or that do not
        look at the object's centre, are settled by IK (from the seed postures, so the answer does
        not depend on where the arms are), the most doubtful first, for up to ``max_ik`` poses in
        all; the rest by the interpolated map. Deterministic. Poses inside/below the table are
        unreachable (False); NaN raises."""
        P = geo.check_finite_pose(poses_world, "poses_world").reshape(-1, 4, 4)
        arms = arm_list(arm)
        if int(max_ik) < 0:
            raise ValueError(f"max_ik must be a count >= 0, got {max_ik}")
        grid, maps = self.maps()
        pos = P[:, :3, 3]
        gaze_ok = geo.angle_between_deg(-P[:, :3, 2], grid.center - pos) < 5.0
        out = np.zeros(len(P), bool)
        valid = self.layout.above_table(pos)
        budget = int(max_ik)
        for a in arms:
            p = interpolate_map(grid, maps[a], pos)
            p[~gaze_ok] = np.nan
            sure = np.isfinite(p) & ((p == 0) | (p == 1))
            out |= valid & sure & (p == 1)
            todo = np.flatnonzero(valid & ~sure & ~out)
            todo = todo[np.argsort(np.abs(np.nan_to_num(p[todo], nan=0.5) - 0.5), kind="stable")]  # doubtful first
            for i in todo:
                if budget > 0:
                    budget -= 1
                    seeds = self.seed_postures(a, P[i, :3, 3])
                    out[i] = self.solve(a, P[i], seeds=seeds, give_up_m=MAP_GIVE_UP_M).ok
                else:
                    out[i] = np.isfinite(p[i]) and p[i] >= 0.5
        return out

    def maps(self) -> tuple[ReachGrid, dict[str, np.ndarray]]:
        """The map (grid, {arm: bool (R, E, A)}), from the cache or computed once per layout and
        object size (the coarser grid of ``ACTNERF_FAST=1`` takes a fraction of the time;
        ``benchmarks/timings/bench_workcell.py`` times it)."""
        if self._maps is None:
            center = object_rest_position(self.obj, self.layout)
            dr, de, da = WorkcellConfig().reach_steps
            grid = ReachGrid(center, np.round(np.arange(0.20, 0.701, dr), 3),
                             np.arange(-10.0, 90.1, de), np.arange(0.0, 360.0, da))
            key = hashlib.sha1(json.dumps([self.layout.key(), REACH_MAP_VERSION, center.round(4).tolist(),
                                           self.placement_yaw_deg,
                                           list(np.asarray(self.obj.extents).round(4).tolist()),
                                           grid.radii.tolist(), grid.elevations_deg.tolist(),
                                           grid.azimuths_deg.tolist()]).encode()).hexdigest()[:16]
            path = os.path.join(cache_dir(), f"reach_{key}.npz")
            if os.path.exists(path):
                with np.load(path, allow_pickle=False) as f:
                    maps = {a: f[a] for a in ARM_NAMES}
            else:
                maps = {a: self._compute(a, grid) for a in ARM_NAMES}
                os.makedirs(os.path.dirname(path), exist_ok=True)
                tmp = path + f".{os.getpid()}.tmp.npz"
                np.savez_compressed(tmp, **maps)
                os.replace(tmp, path)
            self._maps = (grid, maps)
        return self._maps

    def _compute(self, arm: str, grid: ReachGrid) -> np.ndarray:
        """Sweep the grid (azimuth innermost, warm-starting from the previous solution), with the
        object upright at the grid centre and the other arm parked."""
        poses = grid.poses()
        ok = np.zeros(poses.shape[:3], bool)
        for i in range(poses.shape[0]):
            for j in range(poses.shape[1]):
                warm = None
                for k in range(poses.shape[2]):
                    T = poses[i, j, k]
                    if not self.layout.above_table(T[None, :3, 3])[0]:
                        continue
                    starts = self.seed_postures(arm, T[:3, 3])
                    res = self.solve(arm, T, seeds=starts if warm is None else [warm] + starts,
                                     give_up_m=MAP_GIVE_UP_M, T_obj=self.placement)
                    ok[i, j, k] = res.ok
                    warm = res.q if res.ok else None
        return ok


def view_shell(center: np.ndarray, radius: float, n: int = 300, min_elev_deg: float = 10.0,
               max_elev_deg: float = 90.0) -> np.ndarray:
    """``n`` camera poses spread evenly over the upper view shell (elevation band) around
    ``center``, each looking at it: the set the reachable share is reported on."""
    eyes = geo.hemisphere_fibonacci(n, radius, min_elev_deg, max_elev_deg) + np.asarray(center, float)
    return geo.look_at(eyes, center)


def reachable_share(wc, radius: float, n: int = 300, method: str = "ik") -> dict[str, float]:
    """Share of the view shell at ``radius`` around the believed object centre of the workcell
    ``wc`` reachable by each arm and by either: ``method="ik"`` solves IK (+ clearance check) for
    every pose, ``"map"`` asks the reachability map (:meth:`Workcell.reachable`, no IK)."""
    if method not in ("ik", "map"):
        raise ValueError(f"unknown method {method!r}: use 'ik' (exact) or 'map' (the cached map)")
    poses = view_shell(wc.believed_object_pose[:3, 3], radius, n)
    if method == "ik":
        per_arm = {a: np.array([wc.solve_ik(a, T).ok for T in poses]) for a in ARM_NAMES}
    else:
        per_arm = {a: wc.reachable(poses, a) for a in ARM_NAMES}
    out = {a: float(v.mean()) for a, v in per_arm.items()}
    out["either"] = float(np.mean(per_arm["left"] | per_arm["right"]))
    return out
