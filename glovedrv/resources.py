"""Files that ship inside the package: built-in profiles and motions, table sets, reference tables.

Everything is found through :mod:`importlib.resources`, so a wheel install, an editable install
and a source checkout all read the same files (``glovedrv/data/...``); nothing is looked up
relative to a source tree. glovedrv installs as plain files (never zipped), so each resource is a
real directory or file on disk.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path


def data_path(*parts: str) -> Path:
    """``glovedrv/data/<parts...>`` of the installed package, as a filesystem path (it may not exist)."""
    node = resources.files("glovedrv").joinpath("data", *parts)
    return Path(os.fspath(node))  # type: ignore[arg-type]  # a Path for any file-system install
