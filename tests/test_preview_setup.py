"""The setup's camera steps on the live view, without a browser: framing verdicts, colour picks, board detections."""

from __future__ import annotations

import json

import cv2
import numpy as np
from test_profile_calibration import SPEC, FakeBoardCamera, _render

from glovedrv.features.aruco import MarkerDetector
from glovedrv.preview.hub import Click, PreviewHub
from glovedrv.preview.setup_view import board_publisher, framing_check, pick_colour, run_camera_steps
from glovedrv.setup.calibration import calibrate_from_source
from glovedrv.setup.wizard import synthetic_setup_frames
from glovedrv.types import MarkerPose


def _marker(frame, hand, camera):
    return MarkerDetector(hand, camera).detect(cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY), None)


def test_framing_check_says_what_to_change(hand, camera):
    frame = next(iter(synthetic_setup_frames(hand, camera, 1, seed=3)))
    m = _marker(frame, hand, camera)
    good = framing_check(m, hand, camera, (640, 480))
    assert good.ok and len(good.checks) == 4 and np.isfinite(good.tips_px).all()
    far = framing_check(MarkerPose(m.rotation, m.position_mm * 2.0, m.corners_px), hand, camera, (640, 480))
    assert not far.ok and any(not ok and "move the hand closer" in t for ok, t in far.checks)
    shifted = MarkerPose(m.rotation, m.position_mm + np.array([350.0, 0, 0]), m.corners_px)
    side = framing_check(shifted, hand, camera, (640, 480))
    assert any(not ok and "outside the image" in t for ok, t in side.checks)
    none = framing_check(None, hand, camera, (640, 480))
    assert not none.ok and hand.markers.aruco.dictionary in none.checks[0][1]


def test_clicks_pick_colours_from_the_image_shown_and_done_ends(hand, camera):
    frame = next(iter(synthetic_setup_frames(hand, camera, 1, seed=3)))
    tx, ty = frame.truth["tips_px"]["little"]
    hub = PreviewHub()
    said: list[str] = []
    n = 0

    def frames():
        nonlocal n
        while True:
            n += 1
            if n == 3:  # the page has shown a frame by now: click the little finger's marker, then done
                hub.post_click(Click(tx, ty, "little"))
            if n == 4:
                hub.post_click(Click(0, 0, None, "done"))
            yield frame

    with hub.watching("image"), hub.watching("state"):
        out = run_camera_steps(frames(), hand, camera, hub, say=said.append)
    assert n == 4 and hub.images_encoded == 3
    assert out.markers.tips.little.color_bgr == pick_colour(frame.image, tx, ty)
    assert out.markers.tips.thumb == hand.markers.tips.thumb
    state = json.loads(hub.latest_state())
    assert state["mode"] == "setup" and state["pick"]["picked"] == {"little": out.markers.tips.little.color_bgr}
    assert "little" in said[-1]


def test_board_detections_are_shown_live_during_calibration():
    k = np.array([[580.0, 0, 318.0], [0, 580.0, 242.0], [0, 0, 1]])
    cam = FakeBoardCamera(_render(k, (640, 480), 6, seed=7), repeat=1)
    hub = PreviewHub()
    states = []
    show = board_publisher(hub, 6)

    def spy(frame, view, kept):
        show(frame, view, kept)
        states.append(json.loads(hub.latest_state()))

    with hub.watching("image"), hub.watching("state"):
        cal = calibrate_from_source(cam, SPEC, views=6, on_frame=spy)
    assert cal.views_used == 6 and hub.images_encoded == len(states) == 6
    assert [s["checks"][1]["text"] for s in states][-1] == "6 of 6 views kept" and states[-1]["checks"][1]["ok"]
    assert all(s["checks"][0]["ok"] for s in states)  # the board was found in every frame
