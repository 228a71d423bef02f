"""Capture sources: the synthetic camera (:mod:`glovedrv.capture.synthetic`), real cameras,
video files and image folders. Each implements :class:`glovedrv.interfaces.CaptureSource`
and is registered by a built-in plugin (``glovedrv/builtin/capture_*.py``)."""
