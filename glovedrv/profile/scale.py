"""Hand profiles from hand length and breadth alone, by anthropometric ratios.

Segment lengths are fractions of hand length (wrist crease to middle fingertip)
after Buchholz, Armstrong & Goldstein, "Anthropometric data for describing the
kinematics of the human hand", Ergonomics 35(3):261-273, 1992 (their Table of
segment length / hand length). Widths, joint placement and palm outline are
fractions of hand breadth (across the metacarpal heads) chosen by us to match
typical adult proportions; docs/profiles.md says which is which.
"""

from __future__ import annotations

from glovedrv.profile.models import (
    Anthropometry,
    FingerGeometry,
    Fingers,
    FingerSegments,
    HandProfile,
    Palm,
    ThumbGeometry,
    ThumbSegments,
)

BUCHHOLZ_1992 = (
    "segment lengths: Buchholz, Armstrong & Goldstein 1992, Ergonomics 35(3):261-273 "
    "(segment length / hand length); widths and joint placement: glovedrv's fractions "
    "of hand breadth (docs/profiles.md)"
)

# segment length / hand length: (proximal, middle, distal); thumb: (metacarpal, proximal, distal)
LENGTH_RATIOS: dict[str, tuple[float, float, float]] = {
    "thumb": (0.251, 0.196, 0.158),
    "index": (0.245, 0.143, 0.097),
    "middle": (0.266, 0.170, 0.108),
    "ring": (0.244, 0.165, 0.107),
    "little": (0.204, 0.117, 0.094),
}
# capsule radius / hand breadth, same order
RADIUS_RATIOS: dict[str, tuple[float, float, float]] = {
    "thumb": (0.150, 0.125, 0.115),
    "index": (0.115, 0.103, 0.094),
    "middle": (0.118, 0.106, 0.096),
    "ring": (0.110, 0.099, 0.090),
    "little": (0.095, 0.086, 0.079),
}
# base joint (MP / thumb CM): x / breadth, y / length, z / palm thickness (right hand)
BASE_RATIOS: dict[str, tuple[float, float, float]] = {
    "thumb": (-0.30, -0.115, -0.55),
    "index": (-0.33, 0.218, -0.50),
    "middle": (-0.11, 0.228, -0.50),
    "ring": (0.11, 0.203, -0.50),
    "little": (0.31, 0.158, -0.50),
}
SPLAY_DEG: dict[str, float] = {"thumb": 40.0, "index": 4.0, "middle": 0.0, "ring": -4.0, "little": -9.0}
# palm outline, (x / breadth, y / length), right hand, counter-clockwise from the wrist's thumb side
PALM_RATIOS: list[tuple[float, float]] = [
    (-0.44, -0.228), (0.44, -0.228), (0.49, -0.05), (0.46, 0.12), (0.33, 0.185),
    (0.11, 0.225), (-0.11, 0.245), (-0.33, 0.232), (-0.47, 0.16), (-0.50, 0.02),
]
THICKNESS_PER_BREADTH = 0.30

DEFAULT_HAND_LENGTH_MM = 187.0
DEFAULT_HAND_BREADTH_MM = 84.0


def _r(v: float) -> float:
    return round(float(v), 2)


def anthropometric_profile(hand_length_mm: float, hand_breadth_mm: float, *, hand: str = "right",
                           name: str | None = None, description: str = "") -> HandProfile:
    """Build a complete hand profile scaled from hand length and breadth (mm)."""
    if hand_length_mm <= 0 or hand_breadth_mm <= 0:
        raise ValueError("hand length and breadth must be positive millimetres")
    length, breadth = float(hand_length_mm), float(hand_breadth_mm)
    thickness = THICKNESS_PER_BREADTH * breadth
    sx = -1.0 if hand == "left" else 1.0
    fingers: dict[str, object] = {}
    for f in ("thumb", "index", "middle", "ring", "little"):
        lr, rr, br = LENGTH_RATIOS[f], RADIUS_RATIOS[f], BASE_RATIOS[f]
        base = [_r(sx * br[0] * breadth), _r(br[1] * length), _r(br[2] * thickness)]
        lens = [_r(x * length) for x in lr]
        rads = [_r(x * breadth) for x in rr]
        if f == "thumb":
            fingers[f] = ThumbGeometry(
                lengths_mm=ThumbSegments(metacarpal=lens[0], proximal=lens[1], distal=lens[2]),
                radii_mm=ThumbSegments(metacarpal=rads[0], proximal=rads[1], distal=rads[2]),
                base_mm=base, base_splay_deg=SPLAY_DEG[f])
        else:
            fingers[f] = FingerGeometry(
                lengths_mm=FingerSegments(proximal=lens[0], middle=lens[1], distal=lens[2]),
                radii_mm=FingerSegments(proximal=rads[0], middle=rads[1], distal=rads[2]),
                base_mm=base, base_splay_deg=SPLAY_DEG[f])
    outline = [[_r(sx * x * breadth), _r(y * length)] for x, y in PALM_RATIOS]
    if hand == "left":
        outline.reverse()
    return HandProfile(
        name=name or f"hand_{hand}_{int(round(length))}x{int(round(breadth))}",
        hand=hand,  # type: ignore[arg-type]
        description=description or f"{hand} hand scaled from length {length:g} mm, breadth {breadth:g} mm",
        anthropometry=Anthropometry(hand_length_mm=length, hand_breadth_mm=breadth, source=BUCHHOLZ_1992),
        fingers=Fingers(**fingers),  # type: ignore[arg-type]
        palm=Palm(outline_mm=outline, thickness_mm=_r(thickness)),
    )


def scaled(prof: HandProfile, hand_length_mm: float, hand_breadth_mm: float, *, name: str | None = None) -> HandProfile:
    """Scale an existing profile's geometry to a new hand length and breadth.

    Lengths along the hand (segment lengths, y) scale with length; widths (radii,
    x, thickness, z) with breadth. Ranges, synergies and markers are kept.
    """
    kl = hand_length_mm / prof.anthropometry.hand_length_mm
    kb = hand_breadth_mm / prof.anthropometry.hand_breadth_mm
    data = prof.model_dump(mode="python")
    for g in data["fingers"].values():
        g["lengths_mm"] = {k: _r(v * kl) for k, v in g["lengths_mm"].items()}
        g["radii_mm"] = {k: _r(v * kb) for k, v in g["radii_mm"].items()}
        x, y, z = g["base_mm"]
        g["base_mm"] = [_r(x * kb), _r(y * kl), _r(z * kb)]
    data["palm"]["outline_mm"] = [[_r(x * kb), _r(y * kl)] for x, y in data["palm"]["outline_mm"]]
    data["palm"]["thickness_mm"] = _r(data["palm"]["thickness_mm"] * kb)
    data["anthropometry"]["hand_length_mm"] = float(hand_length_mm)
    data["anthropometry"]["hand_breadth_mm"] = float(hand_breadth_mm)
    if name:
        data["name"] = name
    return HandProfile.model_validate(data)
