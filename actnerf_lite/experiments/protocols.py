"""Pieces shared by the evaluation protocols (Table III and the grasp success rate): the success
bounds on a recovered pose and the writer of result tables (the recovery captures' cameras are
:func:`actnerf_lite.geometry.recovery_cameras`)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

#: Table III's success bounds on a recovered pose: (degrees, metres).
TIGHT = (2.0, 0.005)
LOOSE = (5.0, 0.010)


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
        if np.isnan(v):
            return "—"  # no value, e.g. a row the paper does not have
        return f"{v:.1f}" if abs(v) >= 1 or v == 0 or not np.isfinite(v) else f"{v:.3g}"

    lines = [f"# {name}", "", note, "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    md_path = out_dir / f"{name}.md"
    md_path.write_text("\n".join(lines) + "\n")
    return md_path, csv_path
