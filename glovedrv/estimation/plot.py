"""Heat maps of table sets as PNG, drawn with OpenCV (no matplotlib dependency).

Each table is drawn as the thesis prints them: rows by area, the LARGEST area at the
top; columns by hull perimeter, the smallest at the left. Colour: viridis over a fixed
value range per kind (TF 0..400 pt, T 0..230 deg), so tables compare by colour; cells
filled from neighbours (no sample) carry a small grey dot. Tables with tilt axes are
drawn at the key nearest pitch 0, roll 0.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.estimation.tables import TableSet, TableStack

CELL_PX = 18
VALUE_RANGE = {"total_flexion": (0.0, 400.0), "thumb_total": (0.0, 230.0)}
KEY_LABEL = {"total_flexion": "T={:g} deg", "thumb_total": "aspect {:g}"}
FONT = cv2.FONT_HERSHEY_SIMPLEX
Img = npt.NDArray[np.uint8]


def _fmt(v: float) -> str:
    a = abs(v)
    if a >= 1e6:
        return f"{v:.3g}"
    return f"{v:.0f}" if a >= 100 else f"{v:.3g}"


def table_image(stack: TableStack, k: int, title: str) -> Img:
    """One table (index ``k``) as a BGR image with a title and axis ranges."""
    lo, hi = VALUE_RANGE[stack.kind]
    v = stack.values[k][::-1]  # largest area first, as printed in the thesis
    cnt = stack.counts[k][::-1]
    na, np_ = v.shape
    g = np.clip((v - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    heat = cv2.applyColorMap(g, cv2.COLORMAP_VIRIDIS)
    heat = cv2.resize(heat, (np_ * CELL_PX, na * CELL_PX), interpolation=cv2.INTER_NEAREST)
    for i, j in zip(*np.nonzero(cnt <= 0), strict=True):
        cv2.circle(heat, (int(j * CELL_PX + CELL_PX // 2), int(i * CELL_PX + CELL_PX // 2)), 2, (160, 160, 160), -1)
    pad_l, pad_t, pad_b = 64, 26, 30
    img = np.full((heat.shape[0] + pad_t + pad_b, heat.shape[1] + pad_l + 8, 3), 255, np.uint8)
    img[pad_t:pad_t + heat.shape[0], pad_l:pad_l + heat.shape[1]] = heat
    black = (0, 0, 0)
    cv2.putText(img, title, (4, 17), FONT, 0.45, black, 1, cv2.LINE_AA)
    a_ax, p_ax = stack.area[k], stack.perimeter[k]
    cv2.putText(img, _fmt(a_ax[-1]), (2, pad_t + 12), FONT, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, _fmt(a_ax[0]), (2, pad_t + heat.shape[0] - 2), FONT, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, "A", (2, pad_t + heat.shape[0] // 2), FONT, 0.45, black, 1, cv2.LINE_AA)
    y = pad_t + heat.shape[0] + 13
    cv2.putText(img, _fmt(p_ax[0]), (pad_l, y), FONT, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, _fmt(p_ax[-1]), (pad_l + heat.shape[1] - 40, y), FONT, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, "P", (pad_l + heat.shape[1] // 2, y + 12), FONT, 0.45, black, 1, cv2.LINE_AA)
    return img


def _mosaic(images: list[Img], cols: int) -> Img:
    h = max(i.shape[0] for i in images)
    w = max(i.shape[1] for i in images)
    rows = (len(images) + cols - 1) // cols
    out = np.full((rows * h, cols * w, 3), 255, np.uint8)
    for n, im in enumerate(images):
        r, c = divmod(n, cols)
        out[r * h:r * h + im.shape[0], c * w:c * w + im.shape[1]] = im
    return out


def _neutral_indices(stack: TableStack) -> list[int]:
    """Table indices along the kind's own key at the tilt keys nearest 0."""
    shape = stack.key_shape
    fixed = [int(np.argmin(np.abs(g))) for g in stack.key_grid[1:]]
    return [int(np.ravel_multi_index((i, *fixed), shape)) for i in range(shape[0])]


def _legend(kind: str, width: int) -> Img:
    lo, hi = VALUE_RANGE[kind]
    bar = cv2.applyColorMap(np.linspace(0, 255, max(width - 80, 10)).astype(np.uint8)[None, :],
                            cv2.COLORMAP_VIRIDIS)
    bar = cv2.resize(bar, (bar.shape[1], 12), interpolation=cv2.INTER_NEAREST)
    img = np.full((30, width, 3), 255, np.uint8)
    img[4:16, 40:40 + bar.shape[1]] = bar
    cv2.putText(img, f"{lo:g}", (4, 15), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{hi:g}", (44 + bar.shape[1], 15), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "grey dot: cell filled from neighbours", (40, 28), FONT, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def plot_set(ts: TableSet, out_dir: str | Path, *, prefix: str = "", cols: int = 6) -> list[Path]:
    """Write one mosaic PNG per kind of ``ts`` into ``out_dir``; returns the files."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for kind, st in ts.stacks.items():
        idx = _neutral_indices(st)
        keys = st.keys
        imgs = [table_image(st, k, KEY_LABEL[kind].format(round(float(keys[k, 0]), 3))) for k in idx]
        written.append(_write_mosaic(imgs, min(cols, len(imgs)), kind, out / f"{prefix}{kind}.png"))
    return written


def _write_mosaic(imgs: list[np.ndarray], cols: int, kind: str, path: Path) -> Path:
    """Tiles in ``cols`` columns with the kind's colour legend below, written as a PNG."""
    m = _mosaic(imgs, cols)
    m = np.vstack([m, _legend(kind, m.shape[1])])
    if not cv2.imwrite(str(path), m):
        raise OSError(f"cannot write {path}")
    return path


def plot_comparison(ts: TableSet, ref: TableSet, out_dir: str | Path) -> list[Path]:
    """Side by side: each thesis table beside this set's table at the nearest key (tilt 0)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for kind, rst in ref.stacks.items():
        st = ts.stacks.get(kind)
        if st is None:
            continue
        mine = _neutral_indices(st)
        pairs = []
        for rk in range(rst.shape[0]):
            key = float(rst.keys[rk, 0])
            near = mine[int(np.argmin(np.abs(st.key_grid[0] - key)))]
            pairs.append(table_image(rst, rk, "thesis " + KEY_LABEL[kind].format(key)))
            pairs.append(table_image(st, near, "model " + KEY_LABEL[kind].format(round(float(st.keys[near, 0]), 3))))
        written.append(_write_mosaic(pairs, 2, kind, out / f"compare_{kind}.png"))
    return written
