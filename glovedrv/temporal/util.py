"""A cheap :func:`fast_replace` for the per-frame value objects (the temporal strategies copy many)."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

Arr = npt.NDArray[np.float64]
T = TypeVar("T")

_PLAIN: dict[type, frozenset[str] | None] = {}


def _plain_fields(cls: type) -> frozenset[str] | None:
    """The init fields of a dataclass that :func:`fast_replace` may copy, or None (use dataclasses.replace)."""
    got = _PLAIN.get(cls, False)
    if got is False:
        ok = dataclasses.is_dataclass(cls) and not hasattr(cls, "__post_init__") and "__slots__" not in cls.__dict__
        if ok:  # fields() leaves out InitVar pseudo-fields, __dataclass_fields__ does not
            fields = dataclasses.fields(cls)
            ok = all(f.init for f in fields) and len(fields) == len(cls.__dataclass_fields__)  # type: ignore[attr-defined]
        got = _PLAIN[cls] = frozenset(f.name for f in dataclasses.fields(cls)) if ok else None
    return got  # type: ignore[return-value]


def fast_replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace(obj, **changes)`` without its per-call introspection (~1 us instead of 2-4 us).

    Only for plain dataclasses (no ``__post_init__``, no ``__slots__``, no init=False / InitVar fields),
    where replace amounts to a copy of the instance dict; anything else goes through ``dataclasses.replace``.
    """
    names = _plain_fields(type(obj))
    if names is None or not names.issuperset(changes):
        return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    new = object.__new__(type(obj))
    d = new.__dict__
    d.update(obj.__dict__)
    d.update(changes)
    return new
