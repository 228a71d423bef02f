"""Sheets to print at true scale: the back-of-hand marker and the ChArUco calibration board.

Each sheet is one page of A4 or US Letter drawn as an image at ``dpi`` pixels per inch
(every length is ``round(mm * dpi / 25.4)`` pixels) and written as

- **PDF** (``.pdf``): a one-page PDF whose page is the paper size and whose image is placed at
  exactly ``width_px * 72 / dpi`` points, so a print at 100 % ("actual size") has true lengths;
  written here by hand (a catalogue, a page, one Flate-compressed RGB image; no dependency);
- **PNG** (``.png``): the same image with its resolution in the file (``pHYs``), for viewers
  and printers that honour it.

The marker sheet holds the profile's ArUco marker (its dictionary, id and black-square side),
a spare copy, the fingertip marker colours at their size, and a 100 mm ruler to check the
print scale. The board sheet (landscape) holds the ChArUco board of
:class:`glovedrv.setup.calibration.BoardSpec` and the ruler.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import UsageError
from glovedrv.joints import FINGERS
from glovedrv.profile.models import HandProfile
from glovedrv.render.aruco import aruco_dictionary, marker_modules
from glovedrv.setup.calibration import BoardSpec, atomic_write_bytes, board_image, png_with_dpi

RgbImage = npt.NDArray[np.uint8]  # (h, w, 3) uint8, RGB
MM_PER_INCH = 25.4
PT_PER_INCH = 72.0
PAPERS_MM: dict[str, tuple[float, float]] = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}  # portrait w, h
MARGIN_MM = 15.0  # inside every printer's unprintable border
RULER_MM = 100
DPI_RANGE = (72.0, 1200.0)
INK = (0, 0, 0)
GREY = (110, 110, 110)


@dataclass
class Sheet:
    """A page being drawn: ``image`` (h, w, 3) RGB at ``dpi``; positions in mm from the top-left corner."""

    image: RgbImage
    dpi: float

    @classmethod
    def blank(cls, paper: str, dpi: float, landscape: bool = False) -> Sheet:
        if paper not in PAPERS_MM:
            raise UsageError(f"--paper {paper!r}: use one of {', '.join(PAPERS_MM)}")
        if not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
            raise UsageError(f"--dpi {dpi:g}: expected {DPI_RANGE[0]:g}..{DPI_RANGE[1]:g}")
        w, h = PAPERS_MM[paper]
        if landscape:
            w, h = h, w
        s = cls(np.empty((0, 0, 3), np.uint8), dpi)
        s.image = np.full((s.px(h), s.px(w), 3), 255, np.uint8)
        return s

    @property
    def size_mm(self) -> tuple[float, float]:
        h, w = self.image.shape[:2]
        return w * MM_PER_INCH / self.dpi, h * MM_PER_INCH / self.dpi

    def px(self, mm: float) -> int:
        return int(round(mm * self.dpi / MM_PER_INCH))

    def text(self, s: str, x_mm: float, y_mm: float, height_mm: float = 3.5, color: tuple[int, int, int] = INK,
             bold: bool = False) -> None:
        """``s`` with its baseline at ``y_mm``; ``height_mm`` is the capital height."""
        scale = self.px(height_mm) / 22.0  # Hershey simplex: capitals are ~22 px high at scale 1
        thick = max(1, int(round(scale * (2.6 if bold else 1.6))))
        cv2.putText(self.image, s, (self.px(x_mm), self.px(y_mm)), cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick,
                    cv2.LINE_AA)

    def paste_gray(self, gray: npt.NDArray[np.uint8], x_mm: float, y_mm: float) -> None:
        y, x = self.px(y_mm), self.px(x_mm)
        h, w = gray.shape
        if y + h > self.image.shape[0] or x + w > self.image.shape[1]:
            raise UsageError("the sheet is too small for what it has to hold (use a smaller size or another paper)")
        self.image[y:y + h, x:x + w] = gray[..., None]

    def ruler(self, x_mm: float, y_mm: float, length_mm: int = RULER_MM) -> None:
        """A ruler along +x from (x_mm, y_mm): a tick each mm, longer each 5 and 10 mm, labelled in cm."""
        x0, y0 = self.px(x_mm), self.px(y_mm)
        line = max(1, self.px(0.2))
        cv2.line(self.image, (x0, y0), (self.px(x_mm + length_mm), y0), INK, line)
        for mm in range(length_mm + 1):
            tick = 6.0 if mm % 10 == 0 else 4.0 if mm % 5 == 0 else 2.5
            x = self.px(x_mm + mm)
            cv2.line(self.image, (x, y0), (x, self.px(y_mm + tick)), INK, line)
            if mm % 10 == 0:
                self.text(str(mm // 10), x_mm + mm - (0.9 if mm < 100 else 1.8), y_mm + 10.0, 2.5)
        self.text(f"{length_mm} mm: measure it. Printed at true scale, 0 to 10 is exactly {length_mm} mm.",
                  x_mm, y_mm + 15.5, 2.8, GREY)

    def dashed_square(self, x_mm: float, y_mm: float, side_mm: float) -> None:
        """A thin dashed cutting guide."""
        pts = [(x_mm, y_mm), (x_mm + side_mm, y_mm), (x_mm + side_mm, y_mm + side_mm), (x_mm, y_mm + side_mm)]
        for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1], strict=True):
            n = max(2, int(side_mm // 2))
            for i in range(0, n, 2):
                t0, t1 = i / n, min((i + 1) / n, 1.0)
                cv2.line(self.image, (self.px(ax + (bx - ax) * t0), self.px(ay + (by - ay) * t0)),
                         (self.px(ax + (bx - ax) * t1), self.px(ay + (by - ay) * t1)), GREY, max(1, self.px(0.15)))


def marker_image(dictionary: str, marker_id: int, side_px: int) -> npt.NDArray[np.uint8]:
    """The black square (border cell included) of ``marker_id``, ``side_px`` pixels, module edges on whole pixels
    as far as ``side_px`` allows (nearest-neighbour scaling of the cell pattern)."""
    d = aruco_dictionary(dictionary)
    if not 0 <= marker_id < d.bytesList.shape[0]:
        raise UsageError(f"marker id {marker_id} is not in {dictionary} (it has {d.bytesList.shape[0]} markers)")
    cells = cv2.aruco.generateImageMarker(d, marker_id, marker_modules(d), borderBits=1)
    return cv2.resize(cells, (side_px, side_px), interpolation=cv2.INTER_NEAREST)


def marker_sheet(hand: HandProfile, paper: str = "a4", dpi: float = 300.0) -> Sheet:
    """The profile's back-of-hand marker (and a spare), the fingertip colours, the ruler."""
    a = hand.markers.aruco
    sheet = Sheet.blank(paper, dpi)
    x, y = MARGIN_MM, MARGIN_MM + 6.0
    sheet.text("glovedrv: back-of-hand marker", x, y, 5.0, bold=True)
    sheet.text(f"profile {hand.name} ({hand.hand} hand): {a.dictionary}, id {a.id}, black square {a.side_mm:g} mm",
               x, y + 8.0, 3.2)
    sheet.text("Print at 100 % / actual size (no 'fit to page'), on matte paper. Cut along the dashed line, "
               "keeping the white border.", x, y + 14.0, 2.6, GREY)
    quiet_mm = a.side_mm / marker_modules(aruco_dictionary(a.dictionary))  # one cell of white around it
    top = y + 24.0
    side_px = sheet.px(a.side_mm)
    for i in range(2):
        mx = x + quiet_mm + i * (a.side_mm + 2 * quiet_mm + 20.0)
        sheet.paste_gray(marker_image(a.dictionary, a.id, side_px), mx, top + quiet_mm)
        sheet.dashed_square(mx - quiet_mm, top, a.side_mm + 2 * quiet_mm)
        sheet.text("marker" if i == 0 else "spare", mx - quiet_mm, top + a.side_mm + 2 * quiet_mm + 5.0, 2.6, GREY)
    y = top + a.side_mm + 2 * quiet_mm + 18.0
    sheet.text("Fingertip markers: a matte ball or cap of these colours on each fingertip", x, y, 3.2, bold=True)
    t = hand.markers.tips
    d_mm = 2 * t.radius_mm
    y += 6.0 + d_mm / 2
    for i, f in enumerate(FINGERS):
        bgr = getattr(t, f).color_bgr
        cx = x + d_mm / 2 + i * 34.0
        cv2.circle(sheet.image, (sheet.px(cx), sheet.px(y)), sheet.px(t.radius_mm), (bgr[2], bgr[1], bgr[0]), -1,
                   cv2.LINE_AA)
        sheet.text(f, cx - d_mm / 2, y + d_mm / 2 + 5.0, 2.8)
        sheet.text(f"#{bgr[2]:02X}{bgr[1]:02X}{bgr[0]:02X}", cx - d_mm / 2, y + d_mm / 2 + 10.0, 2.4, GREY)
    sheet.text(f"diameter {d_mm:g} mm (markers.tips.radius_mm {t.radius_mm:g})", x, y + d_mm / 2 + 17.0, 2.6, GREY)
    sheet.ruler(x, y + d_mm / 2 + 26.0)
    return sheet


def board_sheet(spec: BoardSpec = BoardSpec(), paper: str = "a4", dpi: float = 300.0) -> Sheet:
    """The ChArUco calibration board (landscape) and the ruler."""
    sheet = Sheet.blank(paper, dpi, landscape=True)
    w_mm, h_mm = sheet.size_mm
    b = board_image(spec, px_per_mm=dpi / MM_PER_INCH, margin_mm=0.0)
    bw_mm, bh_mm = spec.size_mm
    x = (w_mm - bw_mm) / 2
    y = MARGIN_MM + 8.0
    sheet.text(f"glovedrv ChArUco calibration board: {spec.squares_x}x{spec.squares_y} squares of "
               f"{spec.square_mm:g} mm, markers {spec.marker_mm:g} mm, {spec.dictionary}", MARGIN_MM, MARGIN_MM + 3.0,
               3.2, bold=True)
    sheet.paste_gray(b.image, x, y)
    ry = y + bh_mm + 6.0
    if ry + 24.0 > h_mm - 5.0:
        raise UsageError(f"board {bw_mm:g} x {bh_mm:g} mm does not fit on {paper} with the ruler; "
                         "use a smaller --square-mm")
    sheet.ruler(x, ry)
    sheet.text("Print at 100 %, glue it flat on card; `glovedrv setup NAME --calibrate` shows it to the camera.",
               x, ry + 21.5, 2.6, GREY)
    return sheet


def pdf_bytes(image: RgbImage, dpi: float, page_mm: tuple[float, float]) -> bytes:
    """A one-page PDF of ``page_mm`` (w, h) with ``image`` placed at its top-left at ``dpi`` (true scale)."""
    h, w = image.shape[:2]
    page_w, page_h = (v / MM_PER_INCH * PT_PER_INCH for v in page_mm)
    img_w, img_h = w / dpi * PT_PER_INCH, h / dpi * PT_PER_INCH
    data = zlib.compress(np.ascontiguousarray(image, np.uint8).tobytes(), 6)
    content = f"q {img_w:.4f} 0 0 {img_h:.4f} 0 {page_h - img_h:.4f} cm /Im0 Do Q\n".encode()
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {page_w:.4f} {page_h:.4f}] "
        f"/Resources << /XObject << /Im0 4 0 R >> >> /Contents 5 0 R >>".encode(),
        f"<< /Type /XObject /Subtype /Image /Width {w} /Height {h} /ColorSpace /DeviceRGB /BitsPerComponent 8 "
        f"/Interpolate false /Filter /FlateDecode /Length {len(data)} >>\nstream\n".encode() + data + b"\nendstream",
        f"<< /Length {len(content)} >>\nstream\n".encode() + content + b"endstream",
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    out += b"".join(f"{o:010d} 00000 n \n".encode() for o in offsets)
    out += f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n".encode()
    return bytes(out)


def write_sheet(sheet: Sheet, path: str | os.PathLike[str], paper_mm: tuple[float, float] | None = None) -> Path:
    """Write ``sheet`` as PDF or PNG, by the extension of ``path``."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".pdf":
        data = pdf_bytes(sheet.image, sheet.dpi, paper_mm or sheet.size_mm)
    elif ext == ".png":
        ok, buf = cv2.imencode(".png", cv2.cvtColor(sheet.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 6])
        if not ok:
            raise UsageError(f"{p}: cannot encode PNG")
        data = png_with_dpi(buf.tobytes(), sheet.dpi)
    else:
        raise UsageError(f"--out {p}: use a .pdf or .png file name")
    if not p.parent.is_dir():
        raise UsageError(f"--out {p}: directory {p.parent} does not exist")
    atomic_write_bytes(p, data)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(p, 0o666 & ~umask)  # a sheet to print and share, not a private file
    return p


def paper_mm(paper: str, landscape: bool = False) -> tuple[float, float]:
    w, h = PAPERS_MM[paper]
    return (h, w) if landscape else (w, h)
