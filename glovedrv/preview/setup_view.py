"""The setup wizard's camera steps on the live-view page: the framing check and colour picking by clicking.

``glovedrv setup NAME --preview [PORT]`` serves the page while the user frames the hand: each frame
shows the back-of-hand marker, where the open hand's fingertips would be, and the checks (marker
found, distance, facing the camera, every fingertip inside the image). The user picks a finger on
the page and clicks its marker in the image; the colour under the click (the median of a small
patch) becomes that marker's nominal colour (``markers.tips.<finger>.color_bgr``), which the
colour step then learns its range around. "Done" on the page ends the step.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from glovedrv.features.aruco import MarkerDetector, camera_matrix
from glovedrv.features.overlay import draw_overlay
from glovedrv.joints import FINGERS
from glovedrv.preview.hub import Click, PreviewHub
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import BGRBuffer, Features, MarkerPose

log = logging.getLogger(__name__)

DISTANCE_MM = (250.0, 700.0)  # where the marker and the tips are detected reliably at 640x480
MAX_TILT_DEG = 35.0  # back of the hand to the camera within this angle
EDGE_MARGIN_PX = 12
PICK_RADIUS_PX = 3  # a click samples the (2r+1)^2 patch around it
PROMPT = ("Hold your open hand flat, back of the hand to the camera, all markers in view, until every check is "
          "ticked. Then pick each marker's colour: choose the finger below and click its marker in the image. "
          "Press Done to go on.")


@dataclass(frozen=True)
class FramingCheck:
    ok: bool
    checks: tuple[tuple[bool, str], ...]  # (passed, what it says)
    tips_px: np.ndarray  # (5, 2) where the flat open hand's tips are at this marker pose (NaN: no marker)


def framing_check(marker: MarkerPose | None, hand: HandProfile, camera: CameraProfile,
                  image_size: tuple[int, int]) -> FramingCheck:
    """Is the hand where setup can use it: marker seen, 250-700 mm away, facing the camera, all tips in view?"""
    from glovedrv.setup.colors import expected_tips_px

    w, h = image_size
    aruco = hand.markers.aruco
    if marker is None:
        return FramingCheck(False, ((False, f"back-of-hand marker not found ({aruco.dictionary} id {aruco.id}): "
                                            "show the back of the hand to the camera, well lit"),),
                            np.full((5, 2), np.nan))
    d = marker.distance_mm
    lo, hi = DISTANCE_MM
    checks = [(True, f"back-of-hand marker found at {d:.0f} mm"),
              (lo <= d <= hi, f"distance {d:.0f} mm (keep {lo:.0f}-{hi:.0f} mm" +
               ("; move the hand back)" if d < lo else "; move the hand closer)" if d > hi else ")"))]
    tilt = float(np.degrees(np.arccos(np.clip(-marker.rotation[2, 2], -1.0, 1.0))))
    checks.append((tilt <= MAX_TILT_DEG, f"back of the hand {tilt:.0f} deg from facing the camera "
                                         f"(at most {MAX_TILT_DEG:.0f})"))
    tips = expected_tips_px(hand, marker, camera_matrix(camera, w))
    m = EDGE_MARGIN_PX
    out = [f for f, (x, y) in zip(FINGERS, tips, strict=True) if not (m <= x < w - m and m <= y < h - m)]
    checks.append((not out, "every fingertip in view" if not out else
                   f"{', '.join(out)} outside the image: move the hand toward the middle"))
    return FramingCheck(all(ok for ok, _ in checks), tuple(checks), tips)


def pick_colour(image: BGRBuffer, x_px: float, y_px: float, radius_px: int = PICK_RADIUS_PX) -> list[int]:
    """The median BGR colour of the patch around (x, y) (clipped to the image)."""
    h, w = image.shape[:2]
    xi, yi = int(round(min(max(x_px, 0), w - 1))), int(round(min(max(y_px, 0), h - 1)))
    patch = image[max(yi - radius_px, 0):yi + radius_px + 1, max(xi - radius_px, 0):xi + radius_px + 1]
    return [int(v) for v in np.median(patch.reshape(-1, 3), axis=0)]


def with_picked_colours(hand: HandProfile, picked: dict[str, list[int]]) -> HandProfile:
    """A copy of ``hand`` whose tip markers have the picked nominal colours (and no learned range yet)."""
    tips = hand.markers.tips
    upd = {f: getattr(tips, f).model_copy(update={"color_bgr": list(c), "hsv_range": None}) for f, c in picked.items()}
    return hand.model_copy(update={"markers": hand.markers.model_copy(update={"tips": tips.model_copy(update=upd)})})


def draw_framing(image: BGRBuffer, marker: MarkerPose | None, fc: FramingCheck, hand: HandProfile,
                 camera: CameraProfile, picked: dict[str, list[int]]) -> BGRBuffer:
    """The marker and its axes, the expected fingertips (green inside, red outside), a banner with the verdict."""
    h, w = image.shape[:2]
    feats = Features(0, 0, (w, h), marker, np.full((5, 2), np.nan), np.zeros(5, bool), None)
    out = draw_overlay(image, feats, camera, hand)
    m = EDGE_MARGIN_PX
    for f, (x, y) in zip(FINGERS, fc.tips_px, strict=True):
        if not np.isfinite([x, y]).all():
            continue
        inside = m <= x < w - m and m <= y < h - m
        col = (0, 200, 0) if inside else (0, 0, 255)
        c = (int(np.clip(x, 0, w - 1)), int(np.clip(y, 0, h - 1)))
        cv2.circle(out, c, 14, col, 1, cv2.LINE_AA)
        label = f[0].upper() + (" ok" if f in picked else "")
        cv2.putText(out, label, (c[0] + 16, c[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
    text, col = ("framing OK", (0, 200, 0)) if fc.ok else ("adjust the hand", (0, 0, 255))
    cv2.putText(out, text, (8, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.8, col, 2, cv2.LINE_AA)
    return out


def run_camera_steps(frames: Iterable[Any], hand: HandProfile, camera: CameraProfile, hub: PreviewHub, *,
                     say: Callable[[str], None], pace_fps: float = 0.0) -> HandProfile:
    """Show ``frames`` (glovedrv.types.Frame) with the framing check until the page says "done" (or the frames
    end); returns ``hand`` with the colours picked by clicks. ``pace_fps`` > 0 paces stored frames."""
    md = MarkerDetector(hand, camera)
    picked: dict[str, list[int]] = {}
    prev = None
    shown: BGRBuffer | None = None
    fc = None
    next_t = time.monotonic()
    for fr in frames:
        if hub.closed:  # the server went down (the wizard is ending)
            break
        marker = md.detect(cv2.cvtColor(fr.image, cv2.COLOR_BGR2GRAY), prev)
        prev = marker if marker is not None else prev
        size = (fr.image.shape[1], fr.image.shape[0])
        fc = framing_check(marker, hand, camera, size)
        done = _take_clicks(hub, shown, picked, say)
        if done:
            break
        if hub.publish_image(draw_framing(fr.image, marker, fc, hand, camera, picked)):
            shown = fr.image  # a click refers to the image the page shows
        nxt = next((f for f in FINGERS if f not in picked), FINGERS[0])
        hub.publish_state({"mode": "setup", "seq": fr.seq, "prompt": PROMPT, "profile": hand.name,
                           "checks": [{"ok": ok, "text": t} for ok, t in fc.checks],
                           "pick": {"fingers": list(FINGERS), "current": nxt, "picked": picked},
                           "image": {"seq": fr.seq, "width": size[0], "height": size[1]}})
        if pace_fps > 0:
            next_t += 1.0 / pace_fps
            hub.click_waiting(max(0.0, next_t - time.monotonic()))  # paced; a click wakes it early
    if fc is not None and not fc.ok:
        say("  warning: the last frame's framing check failed: " +
            "; ".join(t for ok, t in fc.checks if not ok))
    say(f"camera steps: {len(picked)} marker colour(s) picked on the page" +
        (f" ({', '.join(picked)})" if picked else ""))
    return with_picked_colours(hand, picked) if picked else hand


def _take_clicks(hub: PreviewHub, shown: BGRBuffer | None, picked: dict[str, list[int]],
                 say: Callable[[str], None]) -> bool:
    """Apply the clicks waiting; True when one was "done"."""
    while True:
        c: Click | None = hub.wait_click(0)
        if c is None:
            return False
        if c.action == "done":
            return True
        if c.action != "click" or shown is None:
            continue
        finger = c.finger or next((f for f in FINGERS if f not in picked), FINGERS[0])
        picked[finger] = pick_colour(shown, c.x_px, c.y_px)
        say(f"  {finger}: marker colour BGR {picked[finger]} picked at ({c.x_px:.0f}, {c.y_px:.0f})")


def camera_steps(opts: Any, hand: HandProfile, camera: CameraProfile, say: Callable[[str], None]) -> HandProfile:
    """The wizard's entry (``SetupOptions.preview`` = port): serve the page, show ``opts.source`` until "done"."""
    from glovedrv.preview.server import PreviewServer

    with PreviewServer(opts.preview) as srv:
        say(f"camera steps: open {srv.url} in a browser (framing check, colour picking); press Done there")
        if opts.source.startswith("synthetic"):
            from itertools import cycle

            from glovedrv.setup.wizard import synthetic_setup_frames

            frames = list(synthetic_setup_frames(hand, camera, opts.frames, seed=opts.seed))
            return run_camera_steps(cycle(frames), hand, camera, srv.hub, say=say, pace_fps=camera.fps)
        from glovedrv.hookspecs import ComponentContext
        from glovedrv.plugins import collect, get_plugin_manager

        source = collect(get_plugin_manager()).source(opts.source, ComponentContext(hand, camera, {"loop": True}))
        source.open()
        try:
            return run_camera_steps(_live_frames(source), hand, camera, srv.hub, say=say)
        finally:
            source.close()


def _live_frames(source: Any) -> Iterable[Any]:
    from glovedrv.interfaces import SourceState

    while True:
        fr = source.read(1.0)
        if fr is not None:
            yield fr
        elif source.state in (SourceState.ENDED, SourceState.FAILED, SourceState.CLOSED):
            return


def board_publisher(hub: PreviewHub, views_wanted: int) -> Callable[[Any, Any, int], None]:
    """``on_frame`` for :func:`glovedrv.setup.calibration.calibrate_from_source`: the board's detected
    corners drawn on each frame, with how many distinct views are kept so far."""

    def show(frame: Any, view: Any, kept: int) -> None:
        if hub.image_watchers:
            img = frame.image.copy()
            if view is not None:
                cv2.aruco.drawDetectedCornersCharuco(img, view.corners_px.reshape(-1, 1, 2),
                                                     view.ids.reshape(-1, 1), (0, 255, 0))
            cv2.putText(img, f"views {kept}/{views_wanted}", (8, img.shape[0] - 12), cv2.FONT_HERSHEY_SIMPLEX,
                        0.8, (0, 200, 0) if view is not None else (0, 0, 255), 2, cv2.LINE_AA)
            hub.publish_image(img)
        found = view is not None
        hub.publish_state({"mode": "setup", "seq": frame.seq, "image": {"seq": frame.seq,
                                                                        "width": frame.image.shape[1],
                                                                        "height": frame.image.shape[0]},
                           "prompt": "Camera calibration: show the printed ChArUco board, tilting and moving it "
                                     "between views, until enough views are kept.",
                           "checks": [{"ok": found, "text": f"board found: {len(view.ids)} corners" if found else
                                       "board not found in this frame"},
                                      {"ok": kept >= views_wanted, "text": f"{kept} of {views_wanted} views kept"}]})

    return show
