"""The hand outline where it meets the image border (a finger cut by the frame, not hidden by the hand)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.types import MaskBuffer

BORDER_STEP_PX = 2  # every this many processing pixels along the border


def border_contact(mask: MaskBuffer, scale: float = 1.0, step: int = BORDER_STEP_PX) -> npt.NDArray[np.float64]:
    """(k, 2) full-resolution pixel positions (u, v) of hand-mask pixels on the image's outermost rows and
    columns, every ``step``-th along each side; ``scale`` = full / processing resolution. Empty (0, 2) when
    the hand is clear of the border."""
    h, w = mask.shape[:2]
    parts = []
    for line, fixed, horizontal in ((mask[0], 0, True), (mask[h - 1], h - 1, True),
                                    (mask[:, 0], 0, False), (mask[:, w - 1], w - 1, False)):
        idx = np.flatnonzero(line[::step]) * step
        if idx.size:
            other = np.full(idx.size, fixed, dtype=np.float64)
            parts.append(np.column_stack([idx, other] if horizontal else [other, idx]).astype(np.float64))
    if not parts:
        return np.empty((0, 2))
    pts = np.concatenate(parts)
    return (pts + 0.5) * scale - 0.5  # a processing pixel's centre in full-resolution pixels
