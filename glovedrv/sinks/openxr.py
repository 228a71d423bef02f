"""glovedrv pose -> the 26 joints of OpenXR ``XR_EXT_hand_tracking`` (positions, hand frame, mm).

``XrHandJointEXT`` order (:data:`OPENXR_JOINTS`): palm, wrist, then thumb
metacarpal/proximal/distal/tip, then each long finger metacarpal/proximal/
intermediate/distal/tip. Each OpenXR joint sits at the *proximal* end of the
bone it names, so (docs/opengloves.md has the table):

- thumb: METACARPAL = CM joint, PROXIMAL = MP, DISTAL = IP, TIP = tip;
- long finger: PROXIMAL = MP, INTERMEDIATE = PIP, DISTAL = DIP, TIP = tip;
  METACARPAL (the carpometacarpal joint) is not in the thesis model: it is put
  on the line from the wrist to the finger's MP, :data:`METACARPAL_FRACTION`
  of the way from the wrist (an approximation; CMC joints barely move);
- WRIST: below the middle finger's MP (same x and z), on the palm outline's
  proximal edge (its smallest y);
- PALM: the centre of the middle finger's metacarpal bone, as the extension
  defines it (midpoint of MIDDLE_METACARPAL and MIDDLE_PROXIMAL).

Positions are in the glovedrv hand frame (docs/conventions.md: +y toward the
fingers, +x across the hand, +z out of the back of the hand), millimetres.
``WristPose.rotation_matrix()`` and ``position_mm`` take them to the camera
frame; an OpenXR runtime wants metres in its own space.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS, AnglesDeg
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.profile.models import HandProfile

_FINGER_BONES = ("METACARPAL", "PROXIMAL", "INTERMEDIATE", "DISTAL", "TIP")
_XR_FINGER = {"index": "INDEX", "middle": "MIDDLE", "ring": "RING", "little": "LITTLE"}

OPENXR_JOINTS: tuple[str, ...] = (
    "XR_HAND_JOINT_PALM_EXT", "XR_HAND_JOINT_WRIST_EXT",
    *(f"XR_HAND_JOINT_THUMB_{b}_EXT" for b in ("METACARPAL", "PROXIMAL", "DISTAL", "TIP")),
    *(f"XR_HAND_JOINT_{_XR_FINGER[f]}_{b}_EXT" for f in FINGERS[1:] for b in _FINGER_BONES),
)
assert len(OPENXR_JOINTS) == 26

# glovedrv joint point (kinematics.JOINT_POINT_NAMES) that each OpenXR joint is placed at.
OPENXR_FROM_GLOVEDRV: dict[str, str] = {
    "XR_HAND_JOINT_PALM_EXT": "middle metacarpal midpoint (derived)",
    "XR_HAND_JOINT_WRIST_EXT": "palm outline, proximal edge (derived)",
    "XR_HAND_JOINT_THUMB_METACARPAL_EXT": "thumb.cm",
    "XR_HAND_JOINT_THUMB_PROXIMAL_EXT": "thumb.mp",
    "XR_HAND_JOINT_THUMB_DISTAL_EXT": "thumb.ip",
    "XR_HAND_JOINT_THUMB_TIP_EXT": "thumb.tip",
    **{f"XR_HAND_JOINT_{_XR_FINGER[f]}_{b}_EXT": p for f in FINGERS[1:] for b, p in zip(
        _FINGER_BONES, ("wrist->mp (derived)", f"{f}.mp", f"{f}.pip", f"{f}.dip", f"{f}.tip"), strict=True)},
}

METACARPAL_FRACTION = 0.15  # long-finger CMC joints: this far from the wrist toward the MP joint

JointsXr = npt.NDArray[np.float64]  # (26, 3) or (N, 26, 3), hand frame, mm, OPENXR_JOINTS order


def openxr_joint_positions_mm(angles_deg: AnglesDeg, prof: HandProfile,
                              geom: HandGeometry | None = None) -> JointsXr:
    """Positions of the 26 OpenXR hand joints for ``(5, 4)`` or ``(N, 5, 4)`` angles (degrees)."""
    g = geom if geom is not None else HandGeometry.from_profile(prof)
    a = np.asarray(angles_deg, dtype=float)
    single = a.ndim == 2
    pts = forward(a[None] if single else a, g)  # (N, 5, 4, 3): base, 2nd, 3rd joint, tip
    n = pts.shape[0]
    wrist_y = min(p[1] for p in prof.palm.outline_mm)
    middle_mp = pts[:, 2, 0]
    wrist = middle_mp.copy()
    wrist[:, 1] = wrist_y
    out = np.empty((n, 26, 3))
    out[:, 1] = wrist
    out[:, 2:6] = pts[:, 0]
    mps = pts[:, 1:, 0]  # (N, 4, 3)
    metacarpal = wrist[:, None] + METACARPAL_FRACTION * (mps - wrist[:, None])
    for k in range(4):
        s = 6 + 5 * k
        out[:, s] = metacarpal[:, k]
        out[:, s + 1:s + 5] = pts[:, k + 1]
    out[:, 0] = 0.5 * (out[:, 11] + out[:, 12])  # palm: centre of the middle metacarpal
    return out[0] if single else out


def openxr_joint_dict(angles_deg: AnglesDeg, prof: HandProfile) -> dict[str, list[float]]:
    """``{XR_HAND_JOINT_..._EXT: [x, y, z] mm}`` for one pose (JSON-friendly)."""
    p = openxr_joint_positions_mm(angles_deg, prof)
    return {name: [round(float(v), 3) for v in p[i]] for i, name in enumerate(OPENXR_JOINTS)}
