"""The hand and camera profile schemas (strict: unknown keys and wrong types are errors).

The on-disk format is documented in ``docs/profiles.md``; every field here is
listed there with its unit and default. Models are frozen; derive a changed
profile with ``model_copy(update=...)`` or :func:`glovedrv.profile.scale.scaled`.

Every number is finite (NaN and infinity are refused everywhere) and lies in a range that
docs/profiles.md ("Ranges") lists: wide enough for any human hand and any webcam, narrow
enough that nothing downstream can overflow, allocate without bound or divide by nothing.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

SCHEMA_VERSION = 1

# the ranges (docs/profiles.md, "Ranges"); a hand frame coordinate beyond HAND_SPAN_MM is no hand
HAND_SPAN_MM = 500.0
MAX_SEGMENT_MM = 150.0  # one phalanx or metacarpal: its length, or its capsule radius
MAX_OUTLINE_POINTS = 256
MIN_PALM_AREA_MM2 = 100.0  # a palm polygon smaller than 1 cm^2 (or three points on a line) is degenerate
MAX_COEFFICIENT = 100.0  # |synergy polynomial coefficient|
MAX_RESOLUTION_PX = 8192
MIN_RESOLUTION_PX = 16
MAX_DISTORTION = 1.0e4  # |OpenCV distortion coefficient|

PosLen = Annotated[float, Field(gt=0)]
Coord = Annotated[float, Field(ge=-HAND_SPAN_MM, le=HAND_SPAN_MM)]
Vec3 = Annotated[list[Coord], Field(min_length=3, max_length=3)]
Vec2 = Annotated[list[Coord], Field(min_length=2, max_length=2)]
Deg = Annotated[float, Field(ge=-180.0, le=180.0)]
Range = Annotated[list[Deg], Field(min_length=2, max_length=2)]
SegLen = Annotated[float, Field(gt=0, le=MAX_SEGMENT_MM)]
Coefficient = Annotated[float, Field(ge=-MAX_COEFFICIENT, le=MAX_COEFFICIENT)]
Ratio = Annotated[float, Field(ge=0, le=10.0)]
Seconds = Annotated[float, Field(gt=0, le=3600.0)]
Hertz = Annotated[float, Field(gt=0, le=1000.0)]
Bgr = Annotated[list[Annotated[int, Field(ge=0, le=255)]], Field(min_length=3, max_length=3)]
Hsv = Annotated[list[Annotated[int, Field(ge=0, le=255)]], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class FingerSegments(_Strict):
    """Lengths or radii of a long finger's phalanges (L_i3, L_i2, L_i1), mm."""

    proximal: SegLen
    middle: SegLen
    distal: SegLen  # DIP joint to fingertip


class ThumbSegments(_Strict):
    """Lengths or radii of the thumb's links (L03, L02, L01), mm."""

    metacarpal: SegLen  # CM to MP
    proximal: SegLen  # MP to IP
    distal: SegLen  # IP to tip


Splay = Annotated[float, Field(ge=-90.0, le=90.0)]
PolicyName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]


class FingerGeometry(_Strict):
    lengths_mm: FingerSegments
    radii_mm: FingerSegments
    base_mm: Vec3  # MP joint centre in the hand frame
    base_splay_deg: Splay = 0.0  # rest direction in the palm plane, from +y toward the thumb


class ThumbGeometry(_Strict):
    lengths_mm: ThumbSegments
    radii_mm: ThumbSegments
    base_mm: Vec3  # CM joint centre in the hand frame
    base_splay_deg: Splay = 35.0  # rest direction of the metacarpal, from +y toward the thumb side


class Fingers(_Strict):
    thumb: ThumbGeometry
    index: FingerGeometry
    middle: FingerGeometry
    ring: FingerGeometry
    little: FingerGeometry


def polygon_area_mm2(points: list[list[float]]) -> float:
    """Unsigned area of a closed polygon (shoelace formula), mm^2."""
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    n = len(points)
    return abs(sum(xs[i] * ys[(i + 1) % n] - xs[(i + 1) % n] * ys[i] for i in range(n))) / 2.0


class Palm(_Strict):
    # polygon in the hand-frame xy plane
    outline_mm: Annotated[list[Vec2], Field(min_length=3, max_length=MAX_OUTLINE_POINTS)]
    thickness_mm: Annotated[float, Field(gt=0, le=100.0)]  # back of hand (z = back_z_mm) to palm surface
    back_z_mm: Annotated[float, Field(ge=-100.0, le=100.0)] = 0.0  # z of the back-of-hand surface, hand frame

    @model_validator(mode="after")
    def _not_degenerate(self) -> Palm:
        area = polygon_area_mm2(self.outline_mm)
        if area < MIN_PALM_AREA_MM2:
            raise ValueError(f"outline_mm: the polygon encloses {area:.3g} mm^2, less than {MIN_PALM_AREA_MM2:g} "
                             "(repeated or collinear points?)")
        return self


def _check_range(name: str, r: list[float]) -> None:
    if r[0] > r[1]:
        raise ValueError(f"{name}: min {r[0]} > max {r[1]} (write [min, max])")


class ThumbLimits(_Strict):
    cm_palmar: Range = [0.0, 90.0]
    cm_radial: Range = [0.0, 60.0]
    mp: Range = [0.0, 60.0]
    ip: Range = [0.0, 80.0]

    @model_validator(mode="after")
    def _ordered(self) -> ThumbLimits:
        for k in ("cm_palmar", "cm_radial", "mp", "ip"):
            _check_range(k, getattr(self, k))
        return self


class FingerLimits(_Strict):
    mp_flex: Range = [0.0, 90.0]
    mp_abd: Range = [-25.0, 25.0]
    pip: Range = [0.0, 100.0]
    dip: Range = [0.0, 80.0]

    @model_validator(mode="after")
    def _ordered(self) -> FingerLimits:
        for k in ("mp_flex", "mp_abd", "pip", "dip"):
            _check_range(k, getattr(self, k))
        return self


class Limits(_Strict):
    """Joint ranges (Table 2.2, docs/method.md §1), degrees."""

    thumb: ThumbLimits = ThumbLimits()
    index: FingerLimits = FingerLimits()
    middle: FingerLimits = FingerLimits()
    ring: FingerLimits = FingerLimits()
    little: FingerLimits = FingerLimits()


class AbductionNarrowing(_Strict):
    """eq. 2.1: |mp_abd| <= max_abd - slope * (mp_flex - start), for mp_flex >= start."""

    start_deg: Annotated[float, Field(ge=0.0, le=180.0)] = 60.0
    slope: Ratio = 0.5


Cubic3 = Annotated[list[Coefficient], Field(min_length=3, max_length=3)]
Cubic4 = Annotated[list[Coefficient], Field(min_length=4, max_length=4)]


class Synergies(_Strict):
    """Joint synergies (docs/method.md §2), with where each constant came from.

    - ``dip_per_pip``: eq. 2.2, DIP = k * PIP (thesis: 2/3).
    - ``ip_per_mp``: eq. 2.3, thumb IP = k * MP (thesis: 4/3).
    - ``mp_from_pip``: eq. 3.3, MP = a PIP^3 + b PIP^2 + c PIP (coefficients [a, b, c]).
    - ``thumb_mp_from_cm``: eq. 4.6, thumb MP = a CM^3 + b CM^2 + c CM.
    - ``thumb_radial_from_total``: eq. 4.8, CM radial = a T^3 + b T^2 + c T + d.
    """

    dip_per_pip: Ratio = 2.0 / 3.0
    ip_per_mp: Ratio = 4.0 / 3.0
    mp_from_pip: Cubic3 = [-0.00012, 0.018, 0.3]
    thumb_mp_from_cm: Cubic3 = [1.8107e-4, -0.024444, 1.4]
    thumb_radial_from_total: Cubic4 = [0.0, 0.0, 0.15, 10.0]
    source: str = "placeholders (docs/synergies.md)"


# back-of-hand marker id when a profile gives none: two hands in one view are told apart by it
DEFAULT_MARKER_ID = {"right": 0, "left": 1}

DIP_FROM_PIP_RANGE = (0.0, 1.2)  # DIP / PIP slopes seen on real hands: 0.2..1.0 (docs/profiles.md)
MP_FROM_PIP_RANGE = (0.0, 1.6)  # MP / PIP slopes seen on real hands: 0.3..1.5


class FingerCoupling(_Strict):
    """One long finger's own coupling, slopes through 0 (deg per deg): along the grasp synergy, MP flexion
    = mp_from_pip * PIP (``glovedrv setup`` fits it from the calibration fist) and DIP = dip_from_pip * PIP
    (null: the shared ``synergies.dip_per_pip``; setup leaves it so, the dorsal view does not carry it)."""

    dip_from_pip: Annotated[float, Field(ge=DIP_FROM_PIP_RANGE[0], le=DIP_FROM_PIP_RANGE[1])] | None = None
    mp_from_pip: Annotated[float, Field(ge=MP_FROM_PIP_RANGE[0], le=MP_FROM_PIP_RANGE[1])]


class Coupling(_Strict):
    """Per-finger couplings; a finger left null uses ``synergies`` (the same for every finger)."""

    index: FingerCoupling | None = None
    middle: FingerCoupling | None = None
    ring: FingerCoupling | None = None
    little: FingerCoupling | None = None
    source: str = ""


CURL_SPAN_MIN_DEG = 10.0


class CurlRange(_Strict):
    """A finger's flexion sum (long fingers MP + PIP + DIP, thumb CM palmar + MP + IP), degrees, at the
    user's open hand (curl 0) and fist (curl 1), as the estimator reports them."""

    open_deg: Annotated[float, Field(ge=-90.0, le=360.0)]
    fist_deg: Annotated[float, Field(ge=-90.0, le=360.0)]

    @model_validator(mode="after")
    def _ordered(self) -> CurlRange:
        if self.fist_deg < self.open_deg + CURL_SPAN_MIN_DEG:
            raise ValueError(f"fist_deg {self.fist_deg} must exceed open_deg {self.open_deg} by at least "
                             f"{CURL_SPAN_MIN_DEG:g} (re-run the calibration with a tighter fist)")
        return self


class CurlRanges(_Strict):
    """Per finger 0..1 curl range of the OSC / OpenGloves mappings; null = the joint limits' sums."""

    thumb: CurlRange | None = None
    index: CurlRange | None = None
    middle: CurlRange | None = None
    ring: CurlRange | None = None
    little: CurlRange | None = None


class ArucoMarker(_Strict):
    dictionary: str = "DICT_4X4_50"
    id: Annotated[int, Field(ge=0, le=65535)] = DEFAULT_MARKER_ID["right"]  # a left hand's default: see HandProfile
    side_mm: Annotated[float, Field(ge=1.0, le=200.0)] = 30.0
    center_mm: Vec3 = [0.0, 0.0, 0.0]  # marker centre in the hand frame (on the back of the hand)


class HsvRange(_Strict):
    """OpenCV HSV bounds (H 0..179, S and V 0..255); low H > high H wraps around red."""

    low: Hsv
    high: Hsv


class TipMarker(_Strict):
    color_bgr: Bgr  # the marker's nominal colour (what the renderer paints)
    hsv_range: HsvRange | None = None  # learned by setup; None = derived from color_bgr


class TipMarkers(_Strict):
    radius_mm: Annotated[float, Field(gt=0, le=30.0)] = 7.0
    thumb: TipMarker = TipMarker(color_bgr=[255, 0, 255])  # magenta
    index: TipMarker = TipMarker(color_bgr=[0, 200, 0])  # green
    middle: TipMarker = TipMarker(color_bgr=[255, 60, 0])  # blue
    ring: TipMarker = TipMarker(color_bgr=[255, 255, 0])  # cyan
    little: TipMarker = TipMarker(color_bgr=[0, 230, 255])  # yellow


class Markers(_Strict):
    aruco: ArucoMarker = ArucoMarker()
    tips: TipMarkers = TipMarkers()


class Skin(_Strict):
    color_bgr: Bgr = [120, 150, 205]


class Anthropometry(_Strict):
    hand_length_mm: Annotated[float, Field(ge=20.0, le=400.0)]  # wrist crease to middle fingertip
    hand_breadth_mm: Annotated[float, Field(ge=10.0, le=250.0)]  # across the metacarpal heads
    source: str = ""


class ContinuationSettings(_Strict):
    """docs/method.md §5 (docs/temporal.md): history length and the ill-posedness test of the correlation cubics."""

    history_frames: Annotated[int, Field(ge=4, le=64)] = 8  # n: frames kept per finger
    min_frames: Annotated[int, Field(ge=2, le=64)] = 4  # fewer -> continuation gives no answer
    equal_tol_deg: Annotated[float, Field(ge=0, le=90.0)] = 0.05  # a frame this close to the previous is not added
    min_joint_std_deg: Annotated[float, Field(ge=0, le=90.0)] = 1.5  # a joint varying less is "fixed" (Fig. 2.9)
    min_abs_correlation: Annotated[float, Field(ge=0, le=1)] = 0.7  # |Pearson r| below -> uncorrelated (Fig. 2.8)
    max_condition: Annotated[float, Field(gt=1, le=1.0e15)] = 1.0e6  # normal-matrix condition number above -> ill-posed
    max_age_s: Seconds = 1.0  # hidden longer than this -> history stale
    max_extrapolation_s: Seconds = 0.25  # cubics are not evaluated farther ahead
    history: Literal["all", "observed"] = "all"  # all output frames (thesis) or only frames with the tip seen


class ShadowSettings(_Strict):
    """docs/method.md §6 (docs/temporal.md): occluders and the pattern-4 IK acceptance."""

    ik_accept_mm: Annotated[float, Field(gt=0, le=HAND_SPAN_MM)] = 12.0  # IK tip within this of the ray point
    margin_mm: Annotated[float, Field(ge=0, le=MAX_SEGMENT_MM)] = 0.0  # added to every capsule radius
    own_finger: bool = False  # also count the finger's own proximal phalanx (thesis: False)
    palm: bool = False  # also count the palm slab as an occluder (thesis: False)
    ray_projection: bool = True  # pattern 4: nearest-phalanx ray + IK (thesis); False: keep the previous pose


class FilterSettings(_Strict):
    """One Euro output filter (Casiez et al. 2012), per joint, in degrees and seconds."""

    enabled: bool = True
    min_cutoff_hz: Hertz = 1.5
    beta: Annotated[float, Field(ge=0, le=100.0)] = 0.05  # cutoff increase per deg/s of joint speed
    d_cutoff_hz: Hertz = 1.0


class HoldSettings(_Strict):
    """Hand left the frame (no marker): hold the last pose, confidence decaying, then report no hand."""

    half_life_s: Seconds = 0.15
    no_hand_after_s: Seconds = 0.5


class TemporalSettings(_Strict):
    """Hidden fingers over time and output smoothing (glovedrv.temporal, docs/temporal.md)."""

    continuation: ContinuationSettings = ContinuationSettings()
    shadow: ShadowSettings = ShadowSettings()
    filter: FilterSettings = FilterSettings()
    hold: HoldSettings = HoldSettings()


class HandProfile(_Strict):
    """A user's hand: geometry, ranges, synergies and markers (docs/profiles.md)."""

    schema_version: Literal[1] = SCHEMA_VERSION
    kind: Literal["hand"] = "hand"
    name: str
    hand: Literal["right", "left"]
    description: str = ""
    anthropometry: Anthropometry
    fingers: Fingers
    palm: Palm
    limits_deg: Limits = Limits()
    abduction_narrowing: AbductionNarrowing = AbductionNarrowing()
    synergies: Synergies = Synergies()
    coupling: Coupling = Coupling()  # per-finger DIP / MP couplings (setup's calibration)
    curl_range: CurlRanges = CurlRanges()  # per-finger 0..1 curl range of the sinks (setup's calibration)
    markers: Markers = Markers()
    skin: Skin = Skin()
    tables: str | None = None  # table-set directory (relative to the profile file) or None
    policy: PolicyName | None = None  # combiner policy by name (glovedrv_register_policies); None: best
    temporal: TemporalSettings = TemporalSettings()  # glovedrv.temporal settings (docs/temporal.md)

    @model_validator(mode="before")
    @classmethod
    def _side_marker_id(cls, data: object) -> object:
        """A profile that gives no ``markers.aruco.id`` gets its side's default (right 0, left 1)."""
        if not isinstance(data, dict) or data.get("hand") != "left":
            return data
        markers = data.get("markers", {})
        aruco = markers.get("aruco", {}) if isinstance(markers, dict) else None
        if not isinstance(aruco, dict) or "id" in aruco:
            return data
        return {**data, "markers": {**markers, "aruco": {**aruco, "id": DEFAULT_MARKER_ID["left"]}}}


class Intrinsics(_Strict):
    fx: Annotated[float, Field(gt=0, le=1.0e5)]  # px
    fy: Annotated[float, Field(gt=0, le=1.0e5)]
    cx: float  # px, within the image (checked by CameraProfile)
    cy: float


DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)  # what OpenCV takes: (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]])


class CameraProfile(_Strict):
    """A camera: resolution, intrinsics, distortion (docs/profiles.md)."""

    schema_version: Literal[1] = SCHEMA_VERSION
    kind: Literal["camera"] = "camera"
    name: str
    description: str = ""
    resolution: Annotated[list[Annotated[int, Field(ge=MIN_RESOLUTION_PX, le=MAX_RESOLUTION_PX)]],
                          Field(min_length=2, max_length=2)]
    fps: Annotated[float, Field(gt=0, le=1000.0)] = 30.0
    intrinsics: Intrinsics
    distortion: Annotated[list[Annotated[float, Field(ge=-MAX_DISTORTION, le=MAX_DISTORTION)]],
                          Field(max_length=14)] = [0.0, 0.0, 0.0, 0.0, 0.0]
    device: str | int | None = None  # default device for `--source camera`
    calibrated: bool = False

    @model_validator(mode="after")
    def _consistent(self) -> CameraProfile:
        if len(self.distortion) not in DISTORTION_LENGTHS:
            raise ValueError(f"distortion: {len(self.distortion)} coefficients; OpenCV takes "
                             f"{', '.join(map(str, DISTORTION_LENGTHS[1:]))} (or none)")
        w, h = self.resolution
        c = self.intrinsics
        if not (0 <= c.cx <= w and 0 <= c.cy <= h):
            raise ValueError(f"intrinsics: the principal point ({c.cx:g}, {c.cy:g}) lies outside the "
                             f"{w}x{h} image")
        return self

    @property
    def width(self) -> int:
        return self.resolution[0]

    @property
    def height(self) -> int:
        return self.resolution[1]
