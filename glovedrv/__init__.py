"""glovedrv: one webcam as a data glove (see README.md)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("glovedrv")  # the installed distribution's metadata: one home for the version
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"
