"""Bounded reads of table-set metadata, calibration board images and the background image.

Each is read through :func:`glovedrv.bounded.read_bounded` (regular files only, at most a limit);
images have their header's size claim checked before anything is decoded. A FIFO must be refused
without waiting for a writer: each read runs in a thread, and a generous join bound turns a hang
into a failure rather than a stuck suite.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from test_estimation_tables import make_set
from test_reliability_hostile import _png_claiming

from glovedrv.errors import CaptureError, TableError, UsageError
from glovedrv.estimation import tables as tmod
from glovedrv.estimation.tables import arrays_path, load_tables, save_tables

HANG_BOUND_S = 30.0  # only a failure bound: a refusal takes milliseconds


def _raises_in_time(fn: Callable[[], Any], kind: type[BaseException]) -> str:
    """The message of the ``kind`` error ``fn()`` raises; fails if it returns or has not answered in time."""
    out: dict[str, BaseException | None] = {}

    def run() -> None:
        try:
            fn()
            out["error"] = None
        except BaseException as e:  # noqa: BLE001 - handed to the test thread
            out["error"] = e

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(HANG_BOUND_S)
    assert "error" in out, f"still reading after {HANG_BOUND_S} s (blocked on a FIFO?)"
    err = out["error"]
    assert isinstance(err, kind), f"expected {kind.__name__}, got {err!r}"
    return str(err)


def _unblock_fifo(path: Path) -> None:
    """Open the FIFO's write end once, so a reader blocked in open() (the defect) returns and its thread ends."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    except OSError:
        return  # no reader waiting: nothing to release
    os.close(fd)


# ---------------------------------------------------------------- table-set metadata


@pytest.fixture()
def table_dir(tmp_path, hand) -> Path:
    return save_tables(make_set(hand), tmp_path / "set")


def test_table_metadata_that_is_a_fifo_is_refused_without_waiting(table_dir):
    meta = table_dir / tmod.META_FILE
    meta.unlink()
    os.mkfifo(meta)
    try:
        for fn in (lambda: load_tables(table_dir), lambda: arrays_path(table_dir)):
            msg = _raises_in_time(fn, TableError)
            assert str(meta) in msg and "FIFO" in msg, msg
    finally:
        _unblock_fifo(meta)


def test_table_metadata_that_is_a_device_is_refused(table_dir):
    meta = table_dir / tmod.META_FILE
    meta.unlink()
    meta.symlink_to("/dev/zero")
    for fn in (lambda: load_tables(table_dir), lambda: arrays_path(table_dir)):
        msg = _raises_in_time(fn, TableError)
        assert str(meta) in msg and "not a regular file" in msg, msg


def test_table_metadata_is_bounded_by_what_arrives_not_by_what_stat_says(table_dir, monkeypatch):
    """A /proc file reports size 0 whatever it holds: the limit must count the bytes read."""
    proc = Path("/proc/self/smaps")
    if not proc.exists():
        pytest.skip("no /proc/self/smaps on this system")
    monkeypatch.setattr(tmod, "MAX_META_BYTES", 4096)
    meta = table_dir / tmod.META_FILE
    meta.unlink()
    meta.symlink_to(proc)
    for fn in (lambda: load_tables(table_dir), lambda: arrays_path(table_dir)):
        msg = _raises_in_time(fn, TableError)
        assert str(meta) in msg and "limit" in msg, msg


def test_a_bounded_table_set_still_loads(table_dir, hand):
    ts = load_tables(table_dir, hand)
    assert ts.stacks and arrays_path(table_dir).is_file()


# ---------------------------------------------------------------- calibration board images


def test_calibration_images_are_header_checked_before_decoding(tmp_path):
    from glovedrv.setup.calibration import load_images

    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png_claiming(60000, 60000))
    msg = _raises_in_time(lambda: load_images([bomb]), CaptureError)
    assert str(bomb) in msg and "60000x60000" in msg, msg


def test_a_fifo_among_calibration_images_is_refused_without_waiting(tmp_path):
    from glovedrv.setup.calibration import load_images

    good = tmp_path / "a.png"
    cv2.imwrite(str(good), np.full((48, 64, 3), 200, np.uint8))
    fifo = tmp_path / "b.png"
    os.mkfifo(fifo)
    try:
        msg = _raises_in_time(lambda: load_images([tmp_path]), CaptureError)
        assert str(fifo) in msg and "FIFO" in msg, msg
    finally:
        _unblock_fifo(fifo)
    fifo.unlink()
    (name, img), = load_images([tmp_path])
    assert name == str(good) and img.shape == (48, 64) and img.dtype == np.uint8  # grayscale, as before
    assert int(img[0, 0]) == 200


# ---------------------------------------------------------------- the front end's background image


def _front_end(hand, camera, background: Path):
    from glovedrv.features.frontend import FrontEnd

    return FrontEnd(hand, camera, {"background_image": str(background)})


def test_a_background_image_bomb_is_refused_before_decoding(tmp_path, hand, camera):
    bomb = tmp_path / "empty_scene.png"
    bomb.write_bytes(_png_claiming(20000, 20000))
    msg = _raises_in_time(lambda: _front_end(hand, camera, bomb), UsageError)
    assert "background_image" in msg and str(bomb) in msg and "20000x20000" in msg, msg


def test_a_background_image_that_is_a_fifo_is_refused_without_waiting(tmp_path, hand, camera):
    fifo = tmp_path / "empty_scene.png"
    os.mkfifo(fifo)
    try:
        msg = _raises_in_time(lambda: _front_end(hand, camera, fifo), UsageError)
        assert "background_image" in msg and "FIFO" in msg, msg
    finally:
        _unblock_fifo(fifo)


def test_a_real_background_image_is_still_learned(tmp_path, hand, camera):
    f = tmp_path / "empty_scene.png"
    cv2.imwrite(str(f), np.full((camera.height, camera.width, 3), 30, np.uint8))
    fe = _front_end(hand, camera, f)
    bg = fe.segmenter.background
    assert bg is not None and bg.ndim == 3 and int(bg[0, 0, 0]) == 30
