"""The glovedrv daemon: run loop, capture thread, sink workers, statistics, control channel (docs/daemon.md)."""

from glovedrv.daemon.capture import CapturedFrame, CaptureThread
from glovedrv.daemon.control import ControlServer, ControlUnavailable, request, runtime_dir, socket_path
from glovedrv.daemon.runner import Components, Daemon, DaemonConfig, Pipeline
from glovedrv.daemon.sinkworker import SinkPolicy, SinkWorker
from glovedrv.daemon.slot import LatestSlot

__all__ = [
    "CaptureThread", "CapturedFrame", "Components", "ControlServer", "ControlUnavailable", "Daemon",
    "DaemonConfig", "LatestSlot", "Pipeline", "SinkPolicy", "SinkWorker", "request", "runtime_dir", "socket_path",
]
