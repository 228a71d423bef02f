"""Camera step of setup: the printable ChArUco board, and intrinsics recovered from synthetic board views
(board image warped by the homography K [r1 r2 t], lens distortion applied by remapping) within 1 %."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from glovedrv.cli.main import main
from glovedrv.errors import CaptureError, UsageError
from glovedrv.interfaces import SourceState
from glovedrv.profile.io import load_camera_profile
from glovedrv.profile.store import ProfileStore
from glovedrv.setup.calibration import (
    BoardSpec,
    board_image,
    board_pose,
    calibrate,
    calibrate_from_source,
    detect_board,
    render_board_view,
    select_views,
    write_board_png,
)
from glovedrv.types import Frame

SPEC = BoardSpec()


def _poses(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield board_pose(rng.uniform(-35, 35), rng.uniform(-35, 35), rng.uniform(-25, 25),
                         (rng.uniform(-40, 40), rng.uniform(-30, 30), rng.uniform(380, 520)), SPEC)


def _render(k, size, n, seed, dist=None, noise=1.5):
    b = board_image(SPEC, px_per_mm=4.0)
    return [render_board_view(SPEC, k, size, r, t, distortion=dist, noise_sigma=noise, seed=seed * 100 + i, board=b)
            for i, (r, t) in enumerate(_poses(n, seed))]


def test_board_png_prints_true_size(tmp_path):
    p = write_board_png(tmp_path / "board.png", dpi=300)
    data = p.read_bytes()
    i = data.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert unit == 1 and ppm_x == ppm_y == round(300 / 0.0254)
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    v = detect_board(img, SPEC)
    assert v is not None and len(v.ids) == SPEC.corner_count
    # neighbouring chessboard corners are one square (30 mm = 354.3 px at 300 dpi) apart
    order = np.argsort(v.ids)
    c = v.corners_px[order]
    step = np.linalg.norm(c[1] - c[0])
    assert step == pytest.approx(30.0 / 25.4 * 300, abs=1.0)


@pytest.mark.parametrize("k,size,dist", [
    (np.array([[554.26, 0, 319.5], [0, 554.26, 239.5], [0, 0, 1]]), (640, 480), None),
    (np.array([[700.0, 0, 330.0], [0, 690.0, 228.0], [0, 0, 1]]), (640, 480), [-0.15, 0.05, 0.0, 0.0, 0.0]),
    (np.array([[1000.0, 0, 640.0], [0, 1000.0, 360.0], [0, 0, 1]]), (1280, 720), [0.08, -0.02, 0.001, -0.001, 0]),
], ids=["webcam", "distorted", "hd"])
def test_intrinsics_within_one_percent(k, size, dist):
    views = [detect_board(img, SPEC, name=str(i)) for i, img in enumerate(_render(k, size, 10, seed=3, dist=dist))]
    assert sum(v is not None for v in views) >= 8
    cal = calibrate([v for v in views if v is not None], SPEC)
    assert cal.fx == pytest.approx(k[0, 0], rel=0.01)
    assert cal.fy == pytest.approx(k[1, 1], rel=0.01)
    assert abs(cal.camera_matrix[0, 2] - k[0, 2]) < 0.01 * size[0]
    assert abs(cal.camera_matrix[1, 2] - k[1, 2]) < 0.01 * size[0]
    assert cal.rms_px < 0.5
    if dist is not None:  # radial distortion recovered with its sign (k1, k2 trade off, so no closer check)
        assert np.sign(cal.distortion[0]) == np.sign(dist[0])
    prof = cal.camera_profile("cam", fps=60)
    assert prof.calibrated and prof.resolution == list(size) and prof.fps == 60


def test_cli_board_and_calibrate(tmp_path, capsys):
    assert main(["profile", "board", str(tmp_path / "b.png"), "--dpi", "150"]) == 0
    assert "210 x 150 mm" in capsys.readouterr().out
    k = np.array([[620.0, 0, 315.0], [0, 620.0, 244.0], [0, 0, 1]])
    d = tmp_path / "shots"
    d.mkdir()
    for i, img in enumerate(_render(k, (640, 480), 8, seed=5)):
        cv2.imwrite(str(d / f"v{i:02d}.png"), img)
    cv2.imwrite(str(d / "blank.png"), np.full((480, 640), 120, np.uint8))
    rc = main(["profile", "calibrate", "desk", str(d), "--use", "--device", "2"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "blank.png: board not found" in err and "created camera profile 'desk'" in out
    cam = load_camera_profile("desk")
    assert cam.intrinsics.fx == pytest.approx(620.0, rel=0.01) and cam.calibrated and cam.device == 2
    assert ProfileStore().current().camera == "desk"
    # again without --force: refused, the profile kept
    assert main(["profile", "calibrate", "desk", str(d)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_too_few_views(tmp_path, capsys):
    k = np.array([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]])
    views = [detect_board(img, SPEC) for img in _render(k, (640, 480), 3, seed=1)]
    with pytest.raises(CaptureError, match="only 3 usable board views"):
        calibrate([v for v in views if v], SPEC)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((480, 640), np.uint8))
    assert main(["profile", "calibrate", "c", str(blank)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("glovedrv profile: only 0 usable board views")
    assert main(["profile", "calibrate", "c", str(tmp_path / "missing")]) == 2
    assert "missing: no such image" in capsys.readouterr().err
    assert not ProfileStore().user_path("c", "camera").exists()


def test_mixed_sizes_refused():
    k = np.array([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]])
    a = detect_board(_render(k, (640, 480), 1, seed=2)[0], SPEC, name="a")
    b = detect_board(_render(k, (800, 600), 1, seed=2)[0], SPEC, name="b")
    with pytest.raises(CaptureError, match="differs"):
        calibrate([a, b], SPEC)


def test_select_views_drops_near_duplicates():
    k = np.array([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]])
    imgs = _render(k, (640, 480), 3, seed=4)
    views = [detect_board(i, SPEC) for i in imgs]
    again = detect_board(imgs[0], SPEC)  # the same pose seen twice (a board held still)
    kept = select_views([views[0], again, None, views[1], views[2]])
    assert len(kept) == 3 and kept[0] is views[0] and all(v is not again for v in kept)


@pytest.mark.parametrize("kw,word", [
    ({"squares_x": 2}, "3x3"),
    ({"marker_mm": 35.0}, "marker side"),
    ({"dictionary": "DICT_NOPE"}, "unknown ArUco dictionary"),
    ({"squares_x": 12, "squares_y": 10}, "needs 60 markers"),
])
def test_board_spec_validation(kw, word):
    with pytest.raises(UsageError, match=word):
        BoardSpec(**kw)


@dataclass
class FakeBoardCamera:
    """Test double of a CaptureSource: each rendered view held still for `repeat` frames, then the end."""

    images: list
    repeat: int = 4
    name: str = "fake-board-camera"
    _i: int = 0

    @property
    def state(self) -> SourceState:
        return SourceState.ENDED if self._i >= len(self.images) * self.repeat else SourceState.STREAMING

    def read(self, timeout_s: float = 1.0):
        if self.state is SourceState.ENDED:
            return None
        img = self.images[self._i // self.repeat]
        f = Frame(image=cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), seq=self._i, timestamp_ns=self._i * 33_000_000)
        self._i += 1
        return f


def test_calibrate_from_a_live_source():
    k = np.array([[580.0, 0, 318.0], [0, 580.0, 242.0], [0, 0, 1]])
    imgs = _render(k, (640, 480), 9, seed=7)
    cam = FakeBoardCamera(imgs + [np.full((480, 640), 90, np.uint8)])
    cal = calibrate_from_source(cam, SPEC, views=20, min_change_px=5.0)
    assert cal.views_used == 9  # the held-still repeats and the empty frame were not used
    assert cal.fx == pytest.approx(580.0, rel=0.01)
    cam = FakeBoardCamera(imgs, repeat=1)
    assert calibrate_from_source(cam, SPEC, views=6).views_used == 6  # stops once it has enough
    assert cam._i == 6
