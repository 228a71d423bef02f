"""`glovedrv print marker|board`: the PDF renders (pdftoppm) with the markers at their stated size +-1 %."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from glovedrv.cli.main import main
from glovedrv.setup.printsheet import PAPERS_MM

RENDER_DPI = 200


def _pdftoppm() -> str:
    exe = shutil.which("pdftoppm")
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("pdftoppm is missing in CI (.ci/run installs poppler-utils)")
        pytest.skip("pdftoppm not installed here (apt-get install poppler-utils)")
    return exe


def _render(pdf: Path, dpi: int = RENDER_DPI) -> np.ndarray:
    out = pdf.with_suffix("")
    subprocess.run([_pdftoppm(), "-r", str(dpi), "-gray", "-png", "-singlefile", str(pdf), str(out)], check=True,
                   timeout=60)
    img = cv2.imread(str(out) + ".png", cv2.IMREAD_GRAYSCALE)
    assert img is not None
    return img


def _sides_mm(img: np.ndarray, dictionary: str, dpi: float) -> dict[int, list[float]]:
    """Marker id -> the mean side (mm) of each detected copy."""
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)))
    corners, ids, _ = det.detectMarkers(img)
    assert ids is not None, f"no {dictionary} marker found"
    out: dict[int, list[float]] = {}
    for c, i in zip(corners, ids.ravel(), strict=True):
        q = c.reshape(4, 2)
        side_px = float(np.mean(np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1)))
        out.setdefault(int(i), []).append(side_px * 25.4 / dpi)
    return out


@pytest.mark.parametrize("paper", ["a4", "letter"])
def test_marker_pdf_has_the_profile_marker_at_true_size(tmp_path, paper, capsys):
    pdf = tmp_path / "marker.pdf"
    assert main(["print", "marker", "--out", str(pdf), "--paper", paper, "--profile", "default_right"]) == 0
    assert "DICT_4X4_50 id 0, black square 30 mm" in capsys.readouterr().out
    img = _render(pdf)
    w_mm, h_mm = PAPERS_MM[paper]
    assert abs(img.shape[1] - w_mm / 25.4 * RENDER_DPI) <= 1.5 and abs(img.shape[0] - h_mm / 25.4 * RENDER_DPI) <= 1.5
    sides = _sides_mm(img, "DICT_4X4_50", RENDER_DPI)
    assert list(sides) == [0] and len(sides[0]) == 2  # the marker and its spare
    for s in sides[0]:
        print(f"{paper}: marker side {s:.3f} mm (stated 30 mm)")
        assert abs(s - 30.0) <= 0.01 * 30.0


def test_marker_sheet_follows_the_profile(tmp_path):
    from glovedrv.profile.io import load_hand_profile

    data = load_hand_profile("default_right").model_dump(mode="json")
    data["name"] = "big_marker"
    data["markers"]["aruco"].update({"dictionary": "DICT_6X6_50", "id": 7, "side_mm": 40.0})
    prof = tmp_path / "big_marker.yaml"
    prof.write_text(yaml.safe_dump(data))
    pdf = tmp_path / "m.pdf"
    assert main(["print", "marker", "--out", str(pdf), "--profile", str(prof)]) == 0
    sides = _sides_mm(_render(pdf), "DICT_6X6_50", RENDER_DPI)
    assert list(sides) == [7] and all(abs(s - 40.0) <= 0.4 for s in sides[7])


@pytest.mark.parametrize("paper", ["a4", "letter"])
def test_board_pdf_has_its_markers_at_true_size(tmp_path, paper):
    pdf = tmp_path / "board.pdf"
    assert main(["print", "board", "--out", str(pdf), "--paper", paper]) == 0
    img = _render(pdf)
    assert img.shape[1] > img.shape[0]  # landscape
    sides = _sides_mm(img, "DICT_5X5_50", RENDER_DPI)
    assert sorted(sides) == list(range(17))  # 7x5 squares: 17 markers in the white ones
    all_sides = [s for v in sides.values() for s in v]
    print(f"{paper}: board marker sides {min(all_sides):.3f}..{max(all_sides):.3f} mm (stated 22 mm)")
    assert all(abs(s - 22.0) <= 0.01 * 22.0 for s in all_sides)


def test_png_carries_its_resolution_and_true_size(tmp_path):
    png = tmp_path / "marker.png"
    assert main(["print", "marker", "--out", str(png), "--dpi", "150"]) == 0
    raw = png.read_bytes()
    i = raw.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", raw[i + 4:i + 13])
    assert unit == 1 and round(ppm_x * 0.0254) == 150 == round(ppm_y * 0.0254)
    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    assert all(abs(s - 30.0) <= 0.3 for s in _sides_mm(img, "DICT_4X4_50", 150)[0])


def test_bad_output_name_and_paper(tmp_path, capsys):
    assert main(["print", "marker", "--out", str(tmp_path / "m.jpg")]) == 2
    assert "use a .pdf or .png" in capsys.readouterr().err
    assert main(["print", "board", "--out", str(tmp_path / "no" / "b.pdf")]) == 2
    assert "does not exist" in capsys.readouterr().err
