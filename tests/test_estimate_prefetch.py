"""``glovedrv estimate`` decodes frames ahead on a worker thread: same frames, same order, same errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glovedrv.cli.cmd_estimate import PREFETCH_FRAMES, prefetched
from glovedrv.errors import CaptureError


def test_frames_come_in_order_and_a_bad_file_fails_in_its_place(tmp_path):
    files = []
    for i in range(PREFETCH_FRAMES + 4):
        p = tmp_path / f"f{i:02d}.png"
        if i == 2:
            p.write_bytes(b"not an image")
        elif i == 4:
            cv2.imwrite(str(p), np.zeros((10, 12, 3), np.uint8))  # the wrong size
        else:
            cv2.imwrite(str(p), np.full((6, 8, 3), i, np.uint8))
        files.append(p)
    got = []
    for i, fut in enumerate(prefetched(files, (8, 6))):
        if i in (2, 4):
            with pytest.raises(CaptureError, match=files[i].name):
                fut.result()
            got.append(None)
        else:
            img = fut.result()
            assert img.shape == (6, 8, 3)
            got.append(int(img[0, 0, 0]))
    assert got == [0, 1, None, 3, None, *range(5, PREFETCH_FRAMES + 4)]


def test_decoding_runs_a_bounded_way_ahead_and_stops_when_closed(tmp_path, monkeypatch):
    import glovedrv.cli.cmd_estimate as cmd

    files = []
    for i in range(20):
        p = tmp_path / f"f{i:02d}.png"
        cv2.imwrite(str(p), np.full((6, 8, 3), i, np.uint8))
        files.append(p)
    calls = []
    real = cmd.read_image
    monkeypatch.setattr(cmd, "read_image", lambda path, size: calls.append(path) or real(path, size))
    it = prefetched(files, (8, 6))
    assert int(next(it).result()[0, 0, 0]) == 0
    it.close()  # as the command does when a frame's estimate raises or Ctrl-C arrives
    assert len(calls) <= PREFETCH_FRAMES + 1  # the rest was never read


def test_stored_frames_skip_the_between_frames_work_and_answer_as_the_pipeline_does(tmp_path, monkeypatch, capsys):
    import json

    from glovedrv.cli.main import main
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import EstimationPipeline, build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.profile.io import load_camera_profile, load_hand_profile
    from glovedrv.render import RenderOptions, SyntheticCamera
    from glovedrv.render.motion import load_motion
    from glovedrv.settings import Settings
    from glovedrv.types import Frame

    hand, cam = load_hand_profile("default_right"), load_camera_profile("webcam_640x480")
    motion = load_motion("hidden_motion", hand)
    sc = SyntheticCamera(hand, cam, RenderOptions(seed=0, noise_sigma=2.0))
    files = []
    for i in range(8):
        p = tmp_path / f"f{i:02d}.png"
        cv2.imwrite(str(p), sc.render(motion.pose_at(i * 4 / motion.fps), seq=i).image)
        files.append(p)
    # as the daemon runs it: after_frame between frames
    pipe = build_pipeline(ComponentContext(hand, cam, Settings(policy="best")), collect(get_plugin_manager()))
    pipe.warm_up()
    want = []
    for i, p in enumerate(files):
        est = pipe.process(Frame(image=cv2.imread(str(p)), seq=i, timestamp_ns=int(round(i / cam.fps * 1e9))))
        want.append(est.to_json_dict())
    pipe.close()
    calls = []
    real = EstimationPipeline.after_frame
    monkeypatch.setattr(EstimationPipeline, "after_frame", lambda self: calls.append(1) or real(self))
    assert main(["estimate", "--json", "--profile", "default_right", "--camera", "webcam_640x480",
                 *map(str, files)]) == 0
    got = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert not calls  # stored frames: no idle time between them, the next frame does its own preparation
    assert [{k: v for k, v in g.items() if k != "frame"} for g in got] == want
