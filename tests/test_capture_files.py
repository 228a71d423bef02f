"""Image-folder and video-file sources: order, timestamps, truth, bad input, plugin registration."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from glovedrv.capture.images import ImageFolderSource, natural_key
from glovedrv.capture.video import VideoFileSource
from glovedrv.errors import CaptureError, UsageError
from glovedrv.hookspecs import ComponentContext
from glovedrv.interfaces import CaptureSource, SourceState


def img(value: int, size=(640, 480)) -> np.ndarray:
    return np.full((size[1], size[0], 3), value, np.uint8)


def test_images_in_natural_order_with_truth_and_skips(camera, tmp_path):
    for i in (1, 2, 10):
        cv2.imwrite(str(tmp_path / f"frame_{i}.png"), img(i))
    cv2.imwrite(str(tmp_path / "frame_3.png"), img(3, (320, 240)))  # wrong size: skipped
    (tmp_path / "frame_4.png").write_bytes(b"not a png")  # unreadable: skipped
    (tmp_path / "notes.txt").write_text("ignored")
    (tmp_path / "truth.jsonl").write_text(json.dumps({"frame": "frame_10.png", "seq": 2}) + "\n")
    with ImageFolderSource(tmp_path, camera) as src:
        assert isinstance(src, CaptureSource)
        frames = []
        while (f := src.read()) is not None:
            frames.append(f)
        assert src.state is SourceState.ENDED
    assert [f.name for f in frames] == ["frame_1.png", "frame_2.png", "frame_10.png"]
    assert [int(f.image[0, 0, 0]) for f in frames] == [1, 2, 10]
    assert [f.seq for f in frames] == [0, 1, 2]
    assert src.skipped == 2
    # timestamps follow the files (skipped ones keep their slot) at the camera profile's fps
    assert frames[2].timestamp_ns == round(4 / camera.fps * 1e9)
    assert frames[2].truth == {"frame": "frame_10.png", "seq": 2} and frames[0].truth is None


def test_images_loop_and_single_file(camera, tmp_path):
    cv2.imwrite(str(tmp_path / "a.jpg"), img(50))
    with ImageFolderSource(tmp_path / "a.jpg", camera, loop=True) as src:
        frames = [src.read() for _ in range(3)]
    assert [f.seq for f in frames] == [0, 1, 2]
    assert frames[0].timestamp_ns < frames[1].timestamp_ns < frames[2].timestamp_ns


def test_images_all_bad_loop_ends(camera, tmp_path):
    (tmp_path / "x.png").write_bytes(b"junk")
    with ImageFolderSource(tmp_path, camera, loop=True) as src:
        assert src.read() is None and src.state is SourceState.ENDED


@pytest.mark.parametrize("make,match", [
    (lambda p: p / "missing", "no such file"),
    (lambda p: p, "no png"),
    (lambda p: (p / "x.txt").write_text("x") and p / "x.txt", "not an image"),
])
def test_images_open_errors(camera, tmp_path, make, match):
    with pytest.raises(CaptureError, match=match):
        ImageFolderSource(make(tmp_path), camera).open()


def write_video(path, frames, size=(640, 480), fps=25.0) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for v in frames:
        w.write(img(v, size))
    w.release()


def test_video_frames_timestamps_and_end(camera, tmp_path):
    p = tmp_path / "clip.avi"
    write_video(p, [10, 60, 110, 160])
    src = VideoFileSource(p, camera)
    src.open()
    assert src.fps == pytest.approx(25.0)
    frames = []
    while (f := src.read()) is not None:
        frames.append(f)
    assert src.state is SourceState.ENDED
    assert [f.seq for f in frames] == [0, 1, 2, 3]
    assert [f.timestamp_ns for f in frames] == [0, 40_000_000, 80_000_000, 120_000_000]
    assert abs(int(frames[2].image.mean()) - 110) < 4
    src.close()
    assert src.state is SourceState.CLOSED


def test_video_loops(camera, tmp_path):
    p = tmp_path / "clip.avi"
    write_video(p, [10, 200])
    with VideoFileSource(p, camera, loop=True) as src:
        frames = [src.read() for _ in range(5)]
    assert all(f is not None for f in frames)
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    assert frames[4].timestamp_ns > frames[3].timestamp_ns  # monotonic across the loop


def test_video_open_errors(camera, tmp_path):
    with pytest.raises(CaptureError, match="no such file"):
        VideoFileSource(tmp_path / "none.avi", camera).open()
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"\x00" * 1000)
    with pytest.raises(CaptureError, match="cannot decode"):
        VideoFileSource(junk, camera).open()
    small = tmp_path / "small.avi"
    write_video(small, [1, 2], size=(320, 240))
    with pytest.raises(CaptureError, match="320x240.*640x480"):
        VideoFileSource(small, camera).open()


def test_video_bad_frames_mid_stream_are_skipped(camera, tmp_path):
    class Cap:
        def __init__(self, path) -> None:
            self.items = [img(1), np.zeros((480, 640), np.uint8), None, img(4)]  # bad type, undecodable

        def isOpened(self):  # noqa: N802 - cv2 API
            return True

        def get(self, prop):
            return {cv2.CAP_PROP_FRAME_WIDTH: 640, cv2.CAP_PROP_FRAME_HEIGHT: 480, cv2.CAP_PROP_FPS: 10,
                    cv2.CAP_PROP_FRAME_COUNT: 4}.get(prop, 0)

        def read(self):
            if not self.items:
                return False, None
            item = self.items.pop(0)
            return (item is not None), item

        def set(self, *a):
            return False

        def release(self):
            pass

    p = tmp_path / "fake.avi"
    p.write_bytes(b"x")
    with VideoFileSource(p, camera, capture_factory=Cap) as src:
        a, b = src.read(), src.read()
        assert src.read() is None
    assert (a.seq, b.seq) == (0, 1) and int(b.image[0, 0, 0]) == 4 and src.skipped == 2
    assert b.timestamp_ns == 300_000_000  # frame index 3 at 10 fps


def test_natural_key():
    assert sorted(["f10.png", "f9.png", "F1.png"], key=natural_key) == ["F1.png", "f9.png", "f10.png"]


def test_builtin_plugin_registers_sources_and_front_end(hand, camera, tmp_path):
    from glovedrv.capture import camera as camera_mod
    from glovedrv.capture import images, video
    from glovedrv.features import frontend

    got: dict[str, object] = {}
    for mod in (camera_mod, video, images):
        mod.glovedrv_register_sources(lambda name, f: got.__setitem__(name, f))
    assert set(got) == {"camera", "video", "images"}
    ctx = ComponentContext(hand, camera, {"loop": True, "capture": {"backoff_max_s": 1.0}})
    cv2.imwrite(str(tmp_path / "a.png"), img(5))
    src = got["images"](str(tmp_path), ctx)
    assert isinstance(src, CaptureSource) and src.loop
    cam = got["camera"]("3", ctx)
    assert cam.device == 3 and cam.policy.backoff_max_s == 1.0
    assert got["camera"]("", ctx).device == 0  # profile has no device: index 0
    with pytest.raises(UsageError, match="capture.nope"):
        got["camera"]("0", ComponentContext(hand, camera, {"capture": {"nope": 1}}))
    with pytest.raises(UsageError, match="video:PATH"):
        got["video"]("", ctx)
    ext: dict[str, object] = {}
    frontend.glovedrv_register_feature_extractors(lambda name, f: ext.__setitem__(name, f))
    fe = ext["default"](ComponentContext(hand, camera, {"frontend": {"denoise.scale": 1}}))
    assert fe.name == "default" and fe.settings.denoise.scale == 1


def test_plugin_manager_collects_them(hand, camera):
    from glovedrv.plugins import collect, get_plugin_manager

    reg = collect(get_plugin_manager(strict=True))
    for scheme in ("camera", "video", "images", "synthetic"):
        assert reg.provided_by[("source", scheme)] == f"glovedrv.capture.{scheme}"
    assert reg.provided_by[("extractor", "default")] == "glovedrv.features.frontend"
    fe = reg.extractors["default"](ComponentContext(hand, camera, {}))
    assert fe.name == "default"
