"""The reachability map over the view shell: the grid, its trilinear interpolation, and the
reachable share of evenly spread shell views (what the benchmark and the ``workcell reach``
command report). The map itself is computed and cached by
:meth:`actnerf_lite.robot.workcell.Workcell.reach_map`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actnerf_lite import geometry as geo
from actnerf_lite.robot.scene import ARM_NAMES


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
