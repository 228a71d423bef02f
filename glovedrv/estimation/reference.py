"""The thesis's printed tables loaded into the table-set format.

They ship in the package (``glovedrv/data/reference/thesis_tables.yaml``, found with
:mod:`importlib.resources`); ``glovedrv tables plot --reference`` names another file of the
same layout. Each printed table is 12 x 12 cells: rows by
hand area (x 1e7 px mm^2, first row the LARGEST), columns by hull perimeter (x 1e3
px mm, first column the smallest); ``area_edges`` / ``perimeter_edges`` are the 11
boundaries between cells, the outer cells open-ended. Here rows are flipped to
ascending area, values scaled to plain px mm^2 / px mm (normalisation ``thesis``),
cell centres are the midpoints of the edges, the outer cells one step further out.
Zeros of the TF table mark "no data" (the file says so): they get count 0, every
other printed cell count 1.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.errors import ProfileError, TableError
from glovedrv.estimation.tables import KINDS, TableSet, TableStack, build_meta, make_stack
from glovedrv.resources import data_path

AREA_SCALE = 1e7
PERIMETER_SCALE = 1e3


def default_reference_path() -> Path:
    """The copy of the thesis tables shipped in the package."""
    return data_path("reference", "thesis_tables.yaml")


def _centres(edges: Any, path: str, key: str, n: int) -> np.ndarray:
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or len(e) != n - 1 or not np.all(np.isfinite(e)):
        raise TableError(f"{path}: {key}: must be {n - 1} finite numbers (boundaries between {n} cells)")
    d = np.diff(e)
    if not (np.all(d > 0) or np.all(d < 0)):
        raise TableError(f"{path}: {key}: must be strictly monotonic")
    step = float(np.mean(d))
    inner = 0.5 * (e[:-1] + e[1:])
    return np.concatenate([[e[0] - step / 2], inner, [e[-1] + step / 2]])


def _table(entry: Any, path: str, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if not isinstance(entry, dict) or "values" not in entry:
        raise TableError(f"{path}: {name}: expected a mapping with area_edges, perimeter_edges, values")
    vals = np.asarray(entry["values"], dtype=float)
    if vals.ndim != 2 or not np.all(np.isfinite(vals)):
        raise TableError(f"{path}: {name}.values: must be a rectangular table of numbers")
    na, np_ = vals.shape
    area = _centres(entry.get("area_edges"), path, f"{name}.area_edges", na) * AREA_SCALE
    per = _centres(entry.get("perimeter_edges"), path, f"{name}.perimeter_edges", np_) * PERIMETER_SCALE
    if area[0] > area[-1]:  # printed largest area first: flip to ascending
        area, vals = area[::-1].copy(), vals[::-1].copy()
    if per[0] > per[-1]:
        per, vals = per[::-1].copy(), vals[:, ::-1].copy()
    # the printed axes are evenly spaced up to rounding: re-space exactly so the format's check holds
    area = np.linspace(area[0], area[-1], na)
    per = np.linspace(per[0], per[-1], np_)
    return area, per, vals, np.ones_like(vals)


def load_reference(path: str | PathLike[str] | None = None) -> TableSet:
    """The thesis tables as a :class:`TableSet` (normalisation ``thesis``, no profile)."""
    from glovedrv.profile.io import read_yaml

    p = Path(path) if path is not None else default_reference_path()
    try:
        data = read_yaml(p)
    except ProfileError as e:
        raise TableError(f"{e} (give the thesis tables with --reference PATH)") from None
    if not isinstance(data, dict):
        raise TableError(f"{p}: expected a mapping of tables")
    tf: list[tuple[float, tuple[np.ndarray, ...]]] = []
    asp: list[tuple[float, tuple[np.ndarray, ...]]] = []
    for name, entry in data.items():
        if not isinstance(entry, dict):
            continue
        if "thumb_total_angle_deg" in entry:
            area, per, vals, cnt = _table(entry, str(p), name)
            cnt = np.where(vals == 0, 0.0, 1.0)  # 0 = no data in the printed TF table
            tf.append((float(entry["thumb_total_angle_deg"]), (area, per, vals, cnt)))
        elif "aspect" in entry:
            asp.append((float(entry["aspect"]), _table(entry, str(p), name)))
    if not tf and not asp:
        raise TableError(f"{p}: no tables found (expected entries with thumb_total_angle_deg or aspect)")
    stacks: dict[str, TableStack] = {}
    for kind, items in (("total_flexion", tf), ("thumb_total", asp)):
        if not items:
            continue
        items.sort(key=lambda it: it[0])
        shapes = {it[1][2].shape for it in items}
        if len(shapes) != 1:
            raise TableError(f"{p}: {kind} tables have different shapes {sorted(shapes)}")
        stacks[kind] = make_stack(kind, (KINDS[kind][0],), (np.array([it[0] for it in items]),),
                                  np.stack([it[1][0] for it in items]), np.stack([it[1][1] for it in items]),
                                  np.stack([it[1][2] for it in items]), np.stack([it[1][3] for it in items]))
    meta = build_meta("thesis_reference", None, "thesis",
                      {"method": "thesis_reference", "source": str(p),
                       "note": "transcribed from the thesis's figures; its own camera and hand"}, stacks)
    return TableSet(meta, stacks, None)
