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
