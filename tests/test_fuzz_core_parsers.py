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


def _mutations(base):
    """Hand profiles with one value replaced by a fuzzed one at a random path."""
    paths = []

    def walk(node, path):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, (*path, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, (*path, i))
        paths.append(path)

    walk(base, ())
    return st.tuples(st.sampled_from(paths), values)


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
