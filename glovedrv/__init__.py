"""glovedrv: one webcam as a data glove (see README.md)."""

from __future__ import annotations


def __getattr__(name: str) -> str:
    """``glovedrv.__version__``: the installed distribution's metadata (one home for the version), read when first
    asked for -- importing ``importlib.metadata`` and scanning the installed distributions is most of what importing
    glovedrv cost, and a process that never asks (the synthetic camera's render process) need not pay it."""
    if name != "__version__":
        raise AttributeError(f"module 'glovedrv' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        found = version("glovedrv")
    except PackageNotFoundError:  # imported from a source tree that was never installed
        found = "0+unknown"
    globals()["__version__"] = found
    return found
