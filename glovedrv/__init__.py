"""glovedrv: one webcam as a data glove (see README.md)."""

__version__ = "0.1.0"
