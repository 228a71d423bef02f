"""Joint names and the flat order of the 20 angles (docs/conventions.md).

Internally a hand's angles are a ``(5, 4) float64`` array in degrees, rows in
:data:`FINGERS` order, columns in each finger's joint order; a batch is
``(N, 5, 4)``. The flat order used by binary formats is ``angles.reshape(-1)``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
LONG_FINGERS: tuple[str, ...] = FINGERS[1:]
THUMB_JOINTS: tuple[str, ...] = ("cm_palmar", "cm_radial", "mp", "ip")
FINGER_JOINTS: tuple[str, ...] = ("mp_flex", "mp_abd", "pip", "dip")
JOINTS: dict[str, tuple[str, ...]] = {
    f: (THUMB_JOINTS if f == "thumb" else FINGER_JOINTS) for f in FINGERS
}
FLAT_NAMES: tuple[str, ...] = tuple(f"{f}.{j}" for f in FINGERS for j in JOINTS[f])

# Column indices (same column meaning for all long fingers; thumb has its own).
CM_PALMAR, CM_RADIAL, T_MP, T_IP = 0, 1, 2, 3
MP_FLEX, MP_ABD, PIP, DIP = 0, 1, 2, 3

AnglesDeg = npt.NDArray[np.float64]  # (5, 4) or (N, 5, 4), degrees, the standard joint order


def finger_index(name: str) -> int:
    """Row of ``name`` in an angle array; ``KeyError`` names the bad finger."""
    try:
        return FINGERS.index(name)
    except ValueError:
        raise KeyError(f"unknown finger {name!r} (expected one of {', '.join(FINGERS)})") from None


def angles_to_dict(angles: AnglesDeg, ndigits: int | None = 3) -> dict[str, dict[str, float]]:
    """``(5, 4)`` array -> ``{finger: {joint: degrees}}`` as in a pose file."""
    a = np.asarray(angles, dtype=float)
    if a.shape != (5, 4):
        raise ValueError(f"angles must have shape (5, 4), got {a.shape}")
    out: dict[str, dict[str, float]] = {}
    for i, f in enumerate(FINGERS):
        out[f] = {
            j: (round(float(a[i, k]), ndigits) if ndigits is not None else float(a[i, k]))
            for k, j in enumerate(JOINTS[f])
        }
    return out


def angles_from_mapping(
    data: Mapping[str, Mapping[str, float]], *, fill: float = np.nan
) -> AnglesDeg:
    """``{finger: {joint: deg}}`` -> ``(5, 4)`` array; absent joints become ``fill``.

    Raises ``KeyError`` naming an unknown finger or joint.
    """
    a = np.full((5, 4), fill, dtype=float)
    for f, joints in data.items():
        i = finger_index(f)
        for j, v in joints.items():
            if j not in JOINTS[f]:
                raise KeyError(f"{f}.{j}: unknown joint (expected one of {', '.join(JOINTS[f])})")
            a[i, JOINTS[f].index(j)] = float(v)
    return a
