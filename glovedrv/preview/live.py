"""The daemon's side of the preview: a frame observer that hands the newest frame to a worker thread.

``Daemon.add_observer(DaemonPreview(hub))`` -- the observer runs on the pipeline thread after the
frame's datagrams were sent. With no page open it returns at once (one attribute test). With a
page open it copies what the next frame would overwrite (the front end's mask) and puts the
frame, its features and its estimate into a latest-wins slot; the ``glovedrv-preview`` thread
takes the newest one and does the work: forward kinematics of the estimate (the 3D view), the
overlay and its JPEG encoding (at most ``image_fps`` per second), the statistics and the JSON. A
frame that comes while the worker is still on an earlier one is skipped (``skipped``): the preview
never queues work or latency behind the stream, and the worker only ever starts right after a
datagram, in the gap before the next frame, instead of competing with the pipeline for the
interpreter.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from glovedrv.daemon.capture import CapturedFrame
from glovedrv.daemon.slot import LatestSlot
from glovedrv.daemon.stats import Window
from glovedrv.joints import FINGERS
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.preview.hub import PreviewHub
from glovedrv.preview.overlay import VIEW_UNKNOWN, draw_preview, tip_views
from glovedrv.profile.models import HandProfile
from glovedrv.types import Estimate, Features, Frame

log = logging.getLogger(__name__)

IMAGE_FPS = 15.0  # JPEGs per second at most (the page's image; the state follows every frame)
STATS_INTERVAL_S = 0.25  # the percentiles are recomputed this often


@dataclass(frozen=True)
class _Item:
    frame: Frame
    features: Features | None
    estimate: Estimate
    daemon: Any


def hand_model(hand: HandProfile) -> dict[str, Any]:
    """What the page's 3D view needs besides the joints: the palm outline (hand frame, mm) and the side."""
    return {"side": hand.hand, "palm_mm": [[float(x), float(y)] for x, y in hand.palm.outline_mm],
            "back_z_mm": float(hand.palm.back_z_mm)}


def daemon_stats(daemon: Any) -> dict[str, Any]:
    """fps, latency capture -> estimate (p50 / p99), and each sink's state and latency."""
    now = time.monotonic_ns()
    return {"fps": round(daemon.fps.rate(now), 2), "estimates": daemon.processed,
            "latency_ms": daemon.ready_ms.summary(), "pipeline_ms": daemon.pipeline_ms.summary(),
            "source": getattr(daemon.source, "name", "?"),
            "sinks": [{"name": w.name, "state": w.state, "sent": w.sent, "latency_ms": w.latency_ms.summary()}
                      for w in daemon.workers]}


def estimate_state(est: Estimate, joints_mm: Any, views: list[str]) -> dict[str, Any]:
    """The estimate as the page shows it: the stream's JSON form, each finger's view, the 3D joints."""
    out = est.to_json_dict()
    for i, f in enumerate(FINGERS):
        out["fingers"][f]["view"] = views[i]
    out["joints_mm"] = joints_mm.round(2).tolist() if joints_mm is not None else None
    return out


class DaemonPreview:
    """Frame observer + worker thread feeding ``hub``; use as a context manager around the daemon's run."""

    def __init__(self, hub: PreviewHub, *, image_fps: float = IMAGE_FPS) -> None:
        self.hub = hub
        self.image_interval_ns = int(1e9 / image_fps) if image_fps > 0 else 0
        self.slot: LatestSlot[_Item] = LatestSlot()
        self.handed = 0  # frames given to the worker
        self.skipped = 0  # frames not shown because the worker was still busy with an earlier one
        self._busy = False
        self.published = 0
        self.image_seq = -1
        self._next_image_ns = 0
        self._stats: dict[str, Any] = {}
        self._stats_at_ns = 0
        self._geom: tuple[int, HandGeometry] | None = None
        self.work_cpu_ms = Window()  # the worker's CPU time per frame it showed (overlay, JPEG, FK, JSON)
        self._thread = threading.Thread(target=self._run, name="glovedrv-preview", daemon=True)

    # ------------------------------------------------------------ the observer (pipeline thread)

    def __call__(self, daemon: Any, item: CapturedFrame, est: Estimate) -> None:
        if not self.hub.watched:
            return
        if self._busy:  # still on an earlier frame: skip this one rather than start it while the next is processed
            self.skipped += 1
            return
        feats = getattr(daemon.pipeline, "last_features", None)
        if feats is not None and feats.mask is not None:  # the front end may reuse it for the next frame
            feats = dataclasses.replace(feats, mask=feats.mask.copy())
        self.handed += 1
        self.slot.put(_Item(item.frame, feats, est, daemon))

    # ------------------------------------------------------------ the worker

    def __enter__(self) -> DaemonPreview:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.slot.close()
        self._thread.join(2.0)

    def _run(self) -> None:
        while True:
            it = self.slot.take(0.5)
            if it is None:
                if self.slot.closed:
                    return
                continue
            c0 = time.thread_time_ns()
            self._busy = True
            try:
                self.publish(it)
                self.work_cpu_ms.add((time.thread_time_ns() - c0) / 1e6)
            except Exception:  # noqa: BLE001 - the preview must never take the daemon down
                log.exception("preview: frame %d could not be shown", it.estimate.seq)
            finally:
                self._busy = False

    def _geometry(self, hand: HandProfile) -> HandGeometry:
        if self._geom is None or self._geom[0] != id(hand):
            self._geom = (id(hand), HandGeometry.from_profile(hand))
        return self._geom[1]

    def publish(self, it: _Item) -> None:
        est, daemon, hub = it.estimate, it.daemon, self.hub
        ctx = getattr(daemon, "ctx", None)
        img = it.frame.image
        size = (img.shape[1], img.shape[0])
        joints = views = tips = None
        if ctx is not None:
            joints = forward(est.angles_deg, self._geometry(ctx.hand))
            views, tips = tip_views(it.features, joints, ctx.camera, size)
        now = time.monotonic_ns()
        if hub.image_watchers and now >= self._next_image_ns:
            self._next_image_ns = now + self.image_interval_ns
            shown = draw_preview(img, it.features, est, ctx.camera, ctx.hand, views, tips) if ctx is not None \
                else img
            if hub.publish_image(shown):
                self.image_seq = est.seq
        if now >= self._stats_at_ns:
            self._stats = daemon_stats(daemon)
            self._stats_at_ns = now + int(STATS_INTERVAL_S * 1e9)
        state = {"mode": "daemon", "estimate": estimate_state(est, joints, views or [VIEW_UNKNOWN] * 5),
                 "model": hand_model(ctx.hand) if ctx is not None else None,
                 "profile": ctx.hand.name if ctx is not None else None,
                 "image": {"seq": self.image_seq, "width": size[0], "height": size[1]},
                 "stats": self._stats}
        if hub.publish_state(state):
            self.published += 1
