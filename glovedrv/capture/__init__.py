"""Capture sources: the synthetic camera (:mod:`glovedrv.capture.synthetic`), real cameras,
video files and image folders. Each implements :class:`glovedrv.interfaces.CaptureSource`
and registers itself (a ``glovedrv_register_sources`` hookimpl at the end of its module)."""
