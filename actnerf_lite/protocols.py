"""Pieces shared by the evaluation protocols (Table III, the grasp success rate, the loop's pose
recovery): the cameras of the recovery captures and the writer of result tables."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from actnerf_lite import geometry as geo

#: Table III's success bounds on a recovered pose: (degrees, metres).
TIGHT = (2.0, 0.005)
LOOSE = (5.0, 0.010)


def recovery_cameras(center: np.ndarray, radius: float, n: int = 4, elev_deg: float = 35.0,
                     azimuth0_deg: float = 20.0) -> np.ndarray:
    """``n`` cameras evenly around ``center`` at one elevation, looking at it (K, 4, 4)."""
    az = np.radians(azimuth0_deg + 360.0 * np.arange(n) / n)
    e = np.radians(elev_deg)
    eyes = center + radius * np.stack([np.cos(az) * np.cos(e), np.sin(az) * np.cos(e), np.full(n, np.sin(e))], 1)
    return geo.look_at(eyes, center)


def write_table(rows: list[dict], out_dir: Path, name: str, note: str = "") -> tuple[Path, Path]:
    """Write rows (dicts with the same keys) as ``<name>.md`` and ``<name>.csv``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = list(rows[0])
    csv_path = out_dir / f"{name}.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)

    def fmt(v):
        if not isinstance(v, float):
            return str(v)
        return f"{v:.1f}" if abs(v) >= 1 or v == 0 or not np.isfinite(v) else f"{v:.3g}"

    lines = [f"# {name}", "", note, "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    md_path = out_dir / f"{name}.md"
    md_path.write_text("\n".join(lines) + "\n")
    return md_path, csv_path
