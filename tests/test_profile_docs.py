"""docs/profiles.md documents every key of both profile schemas (a new key without a doc row fails here)."""

from __future__ import annotations

import re
import types
import typing
from pathlib import Path

from pydantic import BaseModel

from glovedrv.profile.models import CameraProfile, HandProfile

DOC = Path(__file__).resolve().parents[1] / "docs" / "profiles.md"
LONG = ("index", "middle", "ring", "little")


def _submodel(ann) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        for a in typing.get_args(ann):
            if isinstance(a, type) and issubclass(a, BaseModel):
                return a
    return None


def _keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, field in model.model_fields.items():
        key = prefix + name
        out.append(key)
        sub = _submodel(field.annotation)
        if sub is not None:
            out += _keys(sub, key + ".")
    return out


def _doc_form(key: str) -> str:
    parts = key.split(".")
    if parts[0] in ("fingers", "limits_deg", "coupling") and len(parts) > 1 and parts[1] in LONG:
        parts[1] = "<finger>"
    if parts[0] == "curl_range" and len(parts) > 1 and parts[1] in (*LONG, "thumb"):
        parts[1] = "<finger>"
    if parts[:2] == ["markers", "tips"] and len(parts) > 2 and parts[2] in (*LONG, "thumb"):
        parts[2] = "<finger>"
    return ".".join(parts)


def _documented() -> set[str]:
    return set(re.findall(r"^\| `([^`]+)`", DOC.read_text(encoding="utf-8"), flags=re.M))


def test_every_hand_key_documented():
    keys = {_doc_form(k) for k in _keys(HandProfile)}
    leaves = {k for k in keys if not any(o.startswith(k + ".") for o in keys)}
    missing = sorted(k for k in leaves if k not in _documented())
    assert not missing, f"docs/profiles.md has no row for: {missing}"


def test_every_camera_key_documented():
    keys = set(_keys(CameraProfile))
    leaves = {k for k in keys if not any(o.startswith(k + ".") for o in keys)}
    missing = sorted(k for k in leaves if k not in _documented())
    assert not missing, f"docs/profiles.md has no row for: {missing}"


def test_no_stale_rows():
    known = {_doc_form(k) for k in _keys(HandProfile)} | set(_keys(CameraProfile))
    commands = {r for r in _documented() if " " in r or r.startswith(("create", "list", "show", "use", "delete",
                                                                       "export", "import", "validate"))}
    stale = sorted(r for r in _documented() - commands if r not in known)
    assert not stale, f"docs/profiles.md documents keys the schema does not have: {stale}"
