"""Property tests on every core parser that takes outside input.

Whatever a pose file, a profile or a YAML text contains, the loader either
returns a valid value or raises ProfileError with a message; it never raises
anything else, never returns NaN angles it did not reject.
"""

from __future__ import annotations

import math

import numpy as np
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from glovedrv.errors import ProfileError
from glovedrv.pose import pose_from_dict
from glovedrv.profile.io import profile_to_dict, read_yaml, validate
from glovedrv.profile.models import CameraProfile, HandProfile

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(-10**400, 10**400),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=4),
                                                   st.dictionaries(st.text(max_size=8), c, max_size=4)),
                      max_leaves=20)
KEYS = ["hand", "angles_deg", "wrist", "thumb", "index", "middle", "ring", "little", "mp_flex", "pip",
        "dip", "mp_abd", "cm_palmar", "cm_radial", "mp", "ip", "position_mm", "rotation_deg"]
pose_like = st.recursive(scalars, lambda c: st.one_of(
    st.lists(c, max_size=4), st.dictionaries(st.sampled_from(KEYS), c, max_size=5)), max_leaves=30)

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(pose_like)
def test_pose_parser_returns_a_pose_or_a_profile_error(data):
    try:
        p = pose_from_dict(data, path="fuzz.yaml")
    except ProfileError as e:
        assert str(e).startswith("fuzz.yaml")
        return
    a = p.angles_deg
    assert a.shape == (5, 4)
    assert not np.isinf(a).any()  # NaN only as "not given"
    assert all(math.isfinite(v) for v in p.wrist.position_mm + p.wrist.rotation_deg)
    assert p.wrist.position_mm[2] > 0


def _paths(base, keep=lambda node: True):
    """Every path into ``base`` (dict keys and list indices, the root included) whose node ``keep`` accepts."""
    paths = []

    def walk(node, path):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, (*path, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, (*path, i))
        if keep(node):
            paths.append(path)

    walk(base, ())
    return paths


def _mutations(base):
    """Hand profiles with one value replaced by a fuzzed one at a random path."""
    return st.tuples(st.sampled_from(_paths(base)), values)


_BASE = None


def _base():
    global _BASE
    if _BASE is None:
        from glovedrv.profile import load_hand_profile

        _BASE = profile_to_dict(load_hand_profile("default_right"))
    return _BASE


@FUZZ
@given(st.data())
def test_hand_profile_mutations_validate_or_raise_with_key(data):
    import copy

    base = copy.deepcopy(_base())
    path, value = data.draw(_mutations(base))
    if not path:
        doc = value
    else:
        doc = base
        node = doc
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = value
    try:
        prof = validate(HandProfile, doc, path="fuzz.yaml")
    except ProfileError as e:
        assert str(e).startswith("fuzz.yaml")
        return
    assert isinstance(prof, HandProfile)


@FUZZ
@given(st.dictionaries(st.sampled_from(["name", "resolution", "intrinsics", "fx", "fy", "cx", "cy", "fps",
                                        "distortion", "kind", "schema_version", "junk"]), values, max_size=8))
def test_camera_profile_validate_or_raise(doc):
    try:
        validate(CameraProfile, doc, path="cam.yaml")
    except ProfileError as e:
        assert str(e).startswith("cam.yaml")


@FUZZ
@given(st.text(max_size=300))
def test_yaml_reader_never_raises_anything_but_profile_error(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("y") / "x.yaml"
    p.write_text(text, encoding="utf-8")
    try:
        read_yaml(p)
    except ProfileError as e:
        assert str(p) in str(e)


def test_yaml_tags_are_refused(tmp_path):
    p = tmp_path / "evil.yaml"
    p.write_text("!!python/object/apply:os.system ['echo pwned']\n")
    try:
        read_yaml(p)
    except ProfileError as e:
        assert "evil.yaml" in str(e)
    else:  # pragma: no cover
        raise AssertionError("a python tag was accepted")
    assert yaml.safe_load("a: 1") == {"a": 1}


# ---------------------------------------------------------------- non-finite and oversized values

HOSTILE = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])

hostile_numbers = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 1e38, -1e38, 1e308, 5e-324, 0.0, -0.0]),
                            st.floats(allow_nan=True, allow_infinity=True),
                            st.integers(-10**30, 10**30))
hostile_values = st.one_of(hostile_numbers, st.lists(hostile_numbers, min_size=0, max_size=6),
                           st.lists(st.lists(hostile_numbers, min_size=2, max_size=2), min_size=0, max_size=300))


def _numbers(node):
    if isinstance(node, dict):
        for v in node.values():
            yield from _numbers(v)
    elif isinstance(node, list):
        for v in node:
            yield from _numbers(v)
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield node


def _numeric_paths(base):
    """The paths of every number and every list (as a whole) in ``base``."""
    return _paths(base, lambda n: isinstance(n, list) or (isinstance(n, (int, float)) and not isinstance(n, bool)))


def _put(doc, path, value):
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


@HOSTILE
@given(st.data())
def test_an_accepted_hand_profile_holds_only_finite_bounded_numbers(data):
    import copy

    doc = copy.deepcopy(_base())
    for _ in range(data.draw(st.integers(1, 3))):
        # paths of the document as it now is: an earlier mutation may have replaced a list by a number
        paths = _numeric_paths(doc)
        if not paths:
            break
        _put(doc, data.draw(st.sampled_from(paths)), data.draw(hostile_values))
    try:
        prof = validate(HandProfile, doc, path="fuzz.yaml")
    except ProfileError as e:
        assert str(e).startswith("fuzz.yaml") and "\n" not in str(e)
        return
    numbers = list(_numbers(profile_to_dict(prof)))
    assert all(math.isfinite(v) and abs(v) <= 1e15 for v in numbers)
    assert 3 <= len(prof.palm.outline_mm) <= 256


@HOSTILE
@given(st.data())
def test_an_accepted_camera_profile_has_a_sane_resolution_and_finite_distortion(data):
    from glovedrv.profile import load_camera_profile

    doc = profile_to_dict(load_camera_profile("webcam_640x480"))
    for _ in range(data.draw(st.integers(1, 3))):
        _put(doc, data.draw(st.sampled_from(_numeric_paths(doc))), data.draw(hostile_values))
    try:
        cam = validate(CameraProfile, doc, path="cam.yaml")
    except ProfileError as e:
        assert str(e).startswith("cam.yaml")
        return
    assert all(16 <= v <= 8192 for v in cam.resolution)
    assert all(math.isfinite(v) for v in _numbers(profile_to_dict(cam)))
    assert 0 <= cam.intrinsics.cx <= cam.width and 0 <= cam.intrinsics.cy <= cam.height


@HOSTILE
@given(st.dictionaries(st.sampled_from(["index", "thumb", "middle"]), st.dictionaries(
    st.sampled_from(["mp_flex", "pip", "dip", "mp_abd", "cm_palmar", "mp", "ip"]), hostile_numbers, max_size=4),
    max_size=3), st.one_of(st.none(), st.dictionaries(st.sampled_from(["position_mm", "rotation_deg"]),
                                                      st.lists(hostile_numbers, max_size=4), max_size=2)))
def test_a_pose_with_non_finite_or_huge_numbers_is_refused_or_finite(angles, wrist):
    doc = {"hand": "right", "angles_deg": angles, **({"wrist": wrist} if wrist is not None else {})}
    try:
        p = pose_from_dict(doc, path="pose.yaml")
    except ProfileError as e:
        assert str(e).startswith("pose.yaml")
        return
    assert not np.isinf(p.angles_deg).any()
    assert all(math.isfinite(v) for v in p.wrist.position_mm + p.wrist.rotation_deg)


# ---------------------------------------------------------------- image headers


def _png_header(width: int, height: int) -> bytes:
    import struct
    import zlib

    body = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + body + struct.pack(">I", zlib.crc32(b"IHDR" + body))


@HOSTILE
@given(st.binary(max_size=400))
def test_header_size_never_raises(data):
    from glovedrv.capture.images import header_size

    for blob in (data, b"\xff\xd8" + data, b"BM" + data, _png_header(1, 1)[:16] + data):
        size = header_size(blob)
        assert size is None or (isinstance(size[0], int) and isinstance(size[1], int))


@HOSTILE
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.binary(max_size=200))
def test_read_image_refuses_every_claimed_size_but_the_expected_one_before_decoding(tmp_path_factory, w, h, tail):
    from glovedrv.capture.images import read_image
    from glovedrv.errors import CaptureError

    p = tmp_path_factory.mktemp("img") / "x.png"
    p.write_bytes(_png_header(w, h) + tail)
    try:
        img = read_image(p, (640, 480))
    except CaptureError as e:
        assert str(e).startswith(str(p)) and "\n" not in str(e)
        return
    assert img.shape == (480, 640, 3)  # only a well-formed 640x480 PNG can get here
