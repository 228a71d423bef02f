"""Backgrounds and sensor effects (brightness, blur, gaussian noise), all seeded.

Noise for frame ``seq`` comes from ``numpy.random.default_rng([seed, seq])``, so
any frame of a sequence can be re-rendered alone and come out identical.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]

PLAIN_TOP_BGR = (112, 108, 100)  # a matt grey-blue wall, darker than skin
PLAIN_BOTTOM_BGR = (78, 74, 68)


def plain_background(width: int, height: int) -> U8:
    """A smooth vertical gradient with a soft vignette."""
    t = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None, None]
    top = np.array(PLAIN_TOP_BGR, np.float32)
    bot = np.array(PLAIN_BOTTOM_BGR, np.float32)
    img = top * (1 - t) + bot * t
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((xx - width / 2) / (0.75 * width)) ** 2 + ((yy - height / 2) / (0.75 * height)) ** 2
    img = img * (1.0 - 0.25 * np.clip(r2, 0, 1))[..., None]
    return np.ascontiguousarray(np.broadcast_to(img, (height, width, 3)).astype(np.uint8))


def texture_background(width: int, height: int, seed: int) -> U8:
    """A cluttered, seeded scene: muted shapes and lines over a textured wall (desk clutter stand-in).

    Colours are kept muted (low saturation) so the fingertip markers stay the only
    vivid colours, but skin-like tones do occur: skin segmentation has to cope.
    """
    rng = np.random.default_rng([seed, 0x7E47])
    img = plain_background(width, height).astype(np.float32)
    grain = rng.normal(0.0, 1.0, (max(1, height // 8), max(1, width // 8))).astype(np.float32)
    grain = cv2.resize(grain, (width, height), interpolation=cv2.INTER_CUBIC)
    img += 10.0 * grain[..., None]
    canvas = np.clip(img, 0, 255).astype(np.uint8)
    scale = max(width, height)
    for _ in range(int(rng.integers(14, 22))):
        grey = rng.uniform(40, 200)
        tint = rng.uniform(-1, 1, 3) * rng.uniform(5, 35)
        color = tuple(float(v) for v in np.clip(grey + tint, 0, 255))
        kind = rng.integers(0, 3)
        if kind == 0:
            c = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
            axes = (int(rng.uniform(0.03, 0.18) * scale), int(rng.uniform(0.03, 0.18) * scale))
            cv2.ellipse(canvas, c, axes, float(rng.uniform(0, 180)), 0, 360, color, -1, cv2.LINE_AA)
        elif kind == 1:
            x, y = rng.uniform(-0.1, 1.0) * width, rng.uniform(-0.1, 1.0) * height
            ww, hh = rng.uniform(0.05, 0.35) * scale, rng.uniform(0.05, 0.35) * scale
            box = cv2.boxPoints(((x, y), (ww, hh), float(rng.uniform(0, 90))))
            cv2.fillConvexPoly(canvas, np.rint(box).astype(np.int32), color, cv2.LINE_AA)
        else:
            p0 = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
            p1 = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
            cv2.line(canvas, p0, p1, color, int(rng.integers(1, max(2, scale // 80))), cv2.LINE_AA)
    return cv2.GaussianBlur(canvas, (0, 0), 0.8)


NOISE_PAD = 61  # the noise bank is this much larger than the frame; a frame uses a seeded offset into it


class SensorNoise:
    """Additive gaussian noise, fast and reproducible: frame ``seq`` takes a window of a seeded bank.

    The bank is one (h + pad, w + pad, 3) field of N(0, sigma^2) values drawn once from
    ``default_rng([seed, ...])``; frame ``seq`` uses the window at an offset (and sign)
    drawn from ``default_rng([seed, seq])``. Within a frame the noise is i.i.d. gaussian;
    two frames see the same field shifted, so a pixel's noise differs between frames
    (about 1 in 7,500 frame pairs share an offset). Drawing fresh noise per frame costs
    ~4 ms at 640x480 in numpy, the window ~0.3 ms.
    """

    def __init__(self, width: int, height: int, sigma: float, seed: int) -> None:
        self.sigma = float(sigma)
        self.seed = int(seed) & 0xFFFFFFFF
        rng = np.random.default_rng([self.seed, 0x5E, 0xB4])
        bank = rng.standard_normal((height + NOISE_PAD, width + NOISE_PAD, 3), dtype=np.float32) * self.sigma
        self._bank = np.clip(np.rint(bank), -32000, 32000).astype(np.int16)
        self._shape = (height, width)

    def apply(self, img: U8, seq: int) -> U8:
        h, w = self._shape
        if img.shape[:2] != (h, w):
            raise ValueError(f"noise bank is for {w}x{h} frames, got {img.shape[1]}x{img.shape[0]}")
        rng = np.random.default_rng([self.seed, int(seq) & 0xFFFFFFFF, 0x5E])
        oy, ox, sign = int(rng.integers(0, NOISE_PAD + 1)), int(rng.integers(0, NOISE_PAD + 1)), rng.integers(0, 2)
        win = self._bank[oy:oy + h, ox:ox + w]
        if sign:
            return cv2.subtract(img, win, dtype=cv2.CV_8U)
        return cv2.add(img, win, dtype=cv2.CV_8U)


def motion_blur(img: U8, length_px: float, angle_deg: float) -> U8:
    """A linear motion streak ``length_px`` long in the image direction ``angle_deg`` (counter-clockwise
    from +x as seen), the kernel's line anti-aliased and normalised to sum 1."""
    size = int(np.ceil(length_px)) | 1
    if size < 3:
        size = 3
    k = np.zeros((size * 4, size * 4), np.float32)  # drawn at 4x, then averaged down: sub-pixel lengths
    c = (size * 4 - 1) / 2.0
    a = np.radians(float(angle_deg))
    d = np.array([np.cos(a), -np.sin(a)]) * (2.0 * length_px)
    p0 = (int(round((c - d[0]) * 16)), int(round((c - d[1]) * 16)))
    p1 = (int(round((c + d[0]) * 16)), int(round((c + d[1]) * 16)))
    cv2.line(k, p0, p1, 1.0, 2, cv2.LINE_AA, 4)
    k = cv2.resize(k, (size, size), interpolation=cv2.INTER_AREA)
    total = float(k.sum())
    if total <= 0:
        return img
    return cv2.filter2D(img, -1, k / total, borderType=cv2.BORDER_REPLICATE)


def jpeg_roundtrip(img: U8, quality: int) -> U8:
    """``img`` encoded as JPEG at ``quality`` (1..100) and decoded again (compression artefacts)."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def apply_sensor(img: U8, *, brightness: float, blur_px: float, noise: SensorNoise | None, seq: int,
                 motion_blur_px: float = 0.0, motion_blur_deg: float = 0.0, jpeg_quality: int = 0) -> U8:
    """Brightness gain, gaussian blur, motion blur, additive gaussian noise, then a JPEG round trip (in
    that order; each only when set); returns a new or the same array."""
    if brightness != 1.0:
        img = cv2.convertScaleAbs(img, alpha=float(brightness))
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(blur_px))
    if motion_blur_px > 0:
        img = motion_blur(img, motion_blur_px, motion_blur_deg)
    if noise is not None and noise.sigma > 0:
        img = noise.apply(img, seq)
    if jpeg_quality > 0:
        img = jpeg_roundtrip(img, jpeg_quality)
    return img
