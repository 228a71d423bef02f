"""OpenGloves sink: glovedrv angles as the OpenGloves driver's input (docs/opengloves.md).

Two wire formats, both learned from LucidVR/opengloves-driver and the
lucidgloves firmware (no code taken from them):

- **alpha encoding** (serial, Bluetooth serial, pty, file, FIFO): one ASCII line
  per frame, ``KEY VALUE`` pairs ended by ``\\n``. Keys: ``A``..``E`` whole-finger
  curl (thumb, index, middle, ring, pinky), ``(AB)``..``(EB)`` splay,
  ``(AAA)``..``(EAD)`` per-joint curl (finger letter, ``A``, joint letter
  ``A``..``D``), ``P`` analog trigger, and value-less buttons / gestures
  (``I`` trigger button, ``L`` grab, ``M`` pinch). Values are integers
  0..``max`` (the driver's "max analog value", default 4095); the driver reads
  curl = v / max (0..1) and splay = 2 (v / max - 0.5) (-1..1). Which keys a line
  carries depends on ``?driver=`` (:data:`DRIVER_KEYS`): the released driver
  ``v0.5.2`` (default) knows no ``(AAD)`` (the thumb has three joints) and logs an
  error for every unknown key; ``develop`` reads ``(AAD)`` too. The develop driver
  drops a line that decodes to all zeros ("Peripheral packet was empty"), so such a
  line carries one step on the thumb's unused last joint instead.
- **named pipe v2** (Windows, ``\\\\.\\pipe\\vrapplication\\input\\glove\\v2\\<left|right>``):
  a 120-byte struct per frame: ``float flexion[5][4]; float splay[5]; float joy_x,
  joy_y; bool joy_button, trigger_button, a_button, b_button, grab, pinch, menu,
  calibrate; float trigger_value`` (no padding: the last float is 4-aligned).

Mapping (all ranges from the hand profile's ``limits_deg``; values clipped):

- long finger: per-joint curl = (angle - min) / (max - min) for ``mp_flex``,
  ``pip``, ``dip`` -> OpenGloves joints 1, 2, 3 (proximal, middle, distal bone);
  joint 0 (metacarpal bone) and the letter curl get the whole-finger curl
  (mp_flex + pip + dip - mins) / (sum of ranges) -- the thesis's total flexion
  TF_i / 100 (docs/method.md §7);
- thumb: joints 0, 1, 2 = ``cm_palmar``, ``mp``, ``ip`` normalised; the letter
  curl (and the unused joint 3) = (cm_palmar + mp + ip - mins) / (sum of ranges),
  the thumb total angle T of §8 over its range;
- splay: long fingers ``mp_abd / max`` when >= 0, ``mp_abd / -min`` when < 0
  (0 deg is straight: splay 0; positive = toward the thumb); thumb
  ``2 (cm_radial - min) / (max - min) - 1``; ``?splay_sign=-1`` flips all;
- extras (``?gestures=0`` turns them off): trigger = clip(2 index_curl - 1, 0, 1)
  (as the lucidgloves firmware derives it), trigger button at trigger >= 0.5,
  grab when the mean curl of middle, ring, little >= 0.5, pinch when thumb and
  index curls are both >= 0.5.

Hand lost: neither wire format has a "tracking lost" field; the driver keeps
applying the last input it got. So while the estimate says the hand is lost, the
sink sends ``?lost=release`` (default) an open, relaxed hand with no buttons or
gestures -- a held grab is let go -- or ``?lost=hold`` the last pose. The hand's
return sends its pose again.

Back channel: the driver writes force feedback / haptics lines to the port; a
pty the sink created is drained on every write (lines counted in
``feedback_lines``, the last one kept) so the driver's writes never fill it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import struct
import sys
from dataclasses import dataclass
from types import TracebackType
from typing import Any
from urllib.parse import parse_qs

import numpy as np
import numpy.typing as npt

from glovedrv.errors import SinkError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, FINGERS, JOINTS, MP_ABD, MP_FLEX, PIP, T_IP, T_MP, AnglesDeg
from glovedrv.profile.models import Limits
from glovedrv.sinks import HandGate, check_folder, float_option
from glovedrv.sinks.hid.file_backend import NonBlockingWriter
from glovedrv.sinks.opengloves_io import PtyWriter, WindowsPipeWriter, configure_tty
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

MAX_ANALOG = 4095
LETTERS = "ABCDE"  # thumb, index, middle, ring, pinky
PIPE_V2 = struct.Struct("<20f5f2f8?f")
PIPE_V2_NAME = "\\\\.\\pipe\\vrapplication\\input\\glove\\v2\\{hand}"
FORMATS = ("alpha", "pipe_v2")
OPTIONS = ("format", "rate", "max", "baud", "joints", "splay", "gestures", "splay_sign", "driver", "lost", "hand")
DRIVERS = ("v0.5.2", "develop")  # the released driver, and its development branch
LOST_MODES = ("release", "hold")
# per-joint keys each driver version reads (the whole-finger, splay, trigger and button keys are common)
DRIVER_KEYS: dict[str, tuple[str, ...]] = {
    "v0.5.2": tuple(f"({c}A{j})" for c in LETTERS for j in ("ABC" if c == "A" else "ABCD")),
    "develop": tuple(f"({c}A{j})" for c in LETTERS for j in "ABCD"),
}
DEFAULT_RATE_HZ = 60.0
Arr = npt.NDArray[np.float64]


@dataclass(frozen=True)
class OpenGlovesFrame:
    """One frame in OpenGloves terms. Rows in FINGERS order (thumb first)."""

    curl: Arr  # (5,) 0..1 whole-finger curl
    joints: Arr  # (5, 4) 0..1 per OpenGloves joint (metacarpal/proximal/middle/distal bone; thumb 0..2 used)
    splay: Arr  # (5,) -1..1
    trigger: float = 0.0  # 0..1
    trigger_button: bool = False
    grab: bool = False
    pinch: bool = False


def limit_arrays(limits: Limits | None = None) -> tuple[Arr, Arr]:
    """(lo, hi), each (5, 4) degrees in the joint order of docs/conventions.md, from a profile's ``limits_deg``."""
    lim = limits if limits is not None else Limits()
    lo, hi = np.zeros((5, 4)), np.zeros((5, 4))
    for i, f in enumerate(FINGERS):
        fl = getattr(lim, f)
        for k, name in enumerate(JOINTS[f]):
            lo[i, k], hi[i, k] = getattr(fl, name)
    return lo, hi


def _unit(x: Any) -> Any:
    return np.minimum(np.maximum(x, 0.0), 1.0)  # np.clip is slow on tiny arrays


def _norm(v: Arr, lo: Arr, hi: Arr) -> Arr:
    span = np.where(hi > lo, hi - lo, 1.0)
    return _unit((v - lo) / span)


def map_angles(angles: AnglesDeg, lo: Arr, hi: Arr, *, splay_sign: float = 1.0,
               gestures: bool = True, curl_deg: tuple[Arr, Arr] | None = None) -> OpenGlovesFrame:
    """glovedrv ``(5, 4)`` degrees -> :class:`OpenGlovesFrame` (mapping in the module docstring).

    ``curl_deg``: per finger (open, fist) flexion sums, (5,) each, for the whole-finger curl (the profile's
    ``curl_range``, :func:`glovedrv.profile.curl.curl_bounds_deg`); default the joint limits' sums."""
    a = np.nan_to_num(np.asarray(angles, dtype=float))
    if a.shape != (5, 4):
        raise ValueError(f"angles must have shape (5, 4), got {a.shape}")
    n = _norm(a, lo, hi)
    f = slice(1, 5)
    flex_cols = [MP_FLEX, PIP, DIP]
    thumb_cols = [CM_PALMAR, T_MP, T_IP]
    curl = np.empty(5)
    curl[f] = _norm(a[f][:, flex_cols].sum(1), lo[f][:, flex_cols].sum(1), hi[f][:, flex_cols].sum(1))
    curl[0] = _norm(a[0, thumb_cols].sum(), lo[0, thumb_cols].sum(), hi[0, thumb_cols].sum())
    if curl_deg is not None:
        curl = _norm(np.concatenate([[a[0, thumb_cols].sum()], a[f][:, flex_cols].sum(1)]), *curl_deg)
    joints = np.empty((5, 4))
    joints[f, 0] = curl[f]
    joints[f, 1:] = n[f][:, flex_cols]
    joints[0, :3] = n[0, thumb_cols]
    joints[0, 3] = curl[0]
    abd, ahi, alo = a[f, MP_ABD], hi[f, MP_ABD], lo[f, MP_ABD]
    splay = np.empty(5)
    splay[f] = np.where(abd >= 0, abd / np.where(ahi > 0, ahi, 1.0), abd / np.where(alo < 0, -alo, 1.0))
    splay[0] = 2.0 * n[0, CM_RADIAL] - 1.0
    splay = np.minimum(np.maximum(splay * splay_sign, -1.0), 1.0)
    if not gestures:
        return OpenGlovesFrame(curl, joints, splay)
    trigger = min(max(2.0 * float(curl[1]) - 1.0, 0.0), 1.0)
    return OpenGlovesFrame(curl, joints, splay, trigger, trigger >= 0.5, bool(curl[2:5].mean() >= 0.5),
                           bool(curl[0] >= 0.5 and curl[1] >= 0.5))


def release_frame() -> OpenGlovesFrame:
    """What a lost hand sends with ``lost=release``: open fingers, neutral splay, no trigger, buttons or gestures."""
    return OpenGlovesFrame(np.zeros(5), np.zeros((5, 4)), np.zeros(5))


def encode_alpha(fr: OpenGlovesFrame, *, max_value: int = MAX_ANALOG, joints: bool = True, splay: bool = True,
                 gestures: bool = True, driver: str = "v0.5.2") -> str:
    """One alpha-encoding line (ends with ``\\n``) with only the keys ``driver`` reads (:data:`DRIVER_KEYS`)."""
    def q(v: Arr | float) -> Any:
        return np.rint(_unit(v) * max_value).astype(int)

    keys = DRIVER_KEYS[driver]
    curl = q(fr.curl)
    sp = q(fr.splay / 2.0 + 0.5) if splay else None
    jv = q(fr.joints) if joints else None
    trig = q(fr.trigger) if gestures else 0
    buttons = [key for key, on in (("I", fr.trigger_button), ("L", fr.grab), ("M", fr.pinch)) if on] \
        if gestures else []
    neutral_splay = sp is None or bool(np.all(2 * sp == max_value))  # decodes to exactly 0
    if not curl.any() and (jv is None or not jv.any()) and neutral_splay and not trig and not buttons:
        # a line that decodes to all zeros is dropped as empty: one step on the thumb's unused last joint,
        # sent as (AAD) where the driver reads it, else through the thumb curl it falls back to
        if jv is not None and "(AAD)" in keys:
            jv[0, 3] = 1
        else:
            curl[0] = 1
    out = [f"{LETTERS[i]}{curl[i]}" for i in range(5)]
    if sp is not None:
        out += [f"({LETTERS[i]}B){sp[i]}" for i in range(5)]
    if jv is not None:
        out += [f"({LETTERS[i]}A{LETTERS[k]}){jv[i, k]}" for i in range(5) for k in range(4)
                if f"({LETTERS[i]}A{LETTERS[k]})" in keys]
    if gestures:
        out.append(f"P{trig}")
        out += buttons
    return "".join(out) + "\n"


_TOKEN = re.compile(r"\(([A-Z]+)\)(\d*)|([A-Z])(\d*)")


def decode_alpha(line: str, *, max_value: int = MAX_ANALOG) -> dict[str, Any]:
    """Parse an alpha line as the driver reads it: curl/joints 0..1, splay -1..1, buttons present or not.

    Joints not given fall back to the finger's curl, as in the driver. Unknown keys are ignored.
    """
    keys: dict[str, str] = {}
    for m in _TOKEN.finditer(line):
        key = f"({m.group(1)})" if m.group(1) else m.group(3)
        keys[key] = m.group(2) if m.group(1) else m.group(4)
    curl = [int(keys[c]) / max_value if keys.get(c) else None for c in LETTERS]
    joints = [[int(keys[k]) / max_value if keys.get(k := f"({c}A{j})") else curl[i] for j in "ABCD"]
              for i, c in enumerate(LETTERS)]
    splay = [(int(keys[k]) / max_value - 0.5) * 2.0 if keys.get(k := f"({c}B)") else None for c in LETTERS]
    return {"curl": curl, "joints": joints, "splay": splay,
            "trigger": int(keys["P"]) / max_value if keys.get("P") else None,
            "buttons": sorted(k for k in keys if len(k) == 1 and k not in LETTERS + "FGP")}


def pack_pipe_v2(fr: OpenGlovesFrame) -> bytes:
    """The 120-byte named-pipe v2 struct (joystick centred, no A/B/menu/calibrate)."""
    return PIPE_V2.pack(*np.asarray(fr.joints, dtype=np.float32).ravel().tolist(),
                        *np.asarray(fr.splay, dtype=np.float32).tolist(), 0.0, 0.0,
                        False, fr.trigger_button, False, False, fr.grab, fr.pinch, False, False, fr.trigger)


def unpack_pipe_v2(data: bytes) -> dict[str, Any]:
    v = PIPE_V2.unpack(data)
    names = ("joy_button", "trigger_button", "a_button", "b_button", "grab", "pinch", "menu", "calibrate")
    return {"flexion": np.array(v[:20]).reshape(5, 4), "splay": np.array(v[20:25]), "joy": v[25:27],
            **dict(zip(names, v[27:35], strict=True)), "trigger_value": v[35]}


# ---------------------------------------------------------------- the sink

def _option(url: str, q: dict[str, str], key: str, default: float, lo: float, hi: float) -> float:
    return float_option(f"--sink {url!r}", key, q.get(key), default, lo=lo, hi=hi)


class OpenGlovesSink:
    """Writes one OpenGloves frame per estimate (at most ``rate`` per second) to a serial port, pty, file or pipe."""

    def __init__(self, url: str, limits: Limits | None = None, profile_hand: str = "right",
                 curl_deg: tuple[Arr, Arr] | None = None) -> None:
        if not url.startswith("opengloves:"):
            raise SinkError(f"--sink {url!r}: expected opengloves:PATH, opengloves:pty:LINK or opengloves:pipe:HAND")
        self.name = url
        body, _, raw_q = url[len("opengloves:"):].partition("?")
        q: dict[str, str] = {}
        for k, vals in parse_qs(raw_q, keep_blank_values=True).items():
            if k not in OPTIONS or len(vals) != 1:
                raise SinkError(f"--sink {url!r}: bad option {k!r} (allowed once each: {', '.join(OPTIONS)})")
            q[k] = vals[0]
        self.kind, self.path = "path", body
        if body.startswith("pty:"):
            self.kind, self.path = "pty", body[4:]
        elif body.startswith("pipe:"):
            hand = body[5:] or "auto"
            if hand not in ("left", "right", "auto"):
                raise SinkError(f"--sink {url!r}: opengloves:pipe:left|right|auto (got {hand!r})")
            self.kind, self.path = "pipe", PIPE_V2_NAME.format(hand=profile_hand if hand == "auto" else hand)
            q.setdefault("format", "pipe_v2")
            if hand != "auto" and q.setdefault("hand", hand) != hand:
                raise SinkError(f"--sink {url!r}: the pipe is the {hand} hand's, but hand={q['hand']!r}")
        # an OpenGloves device is one glove: it gets one hand's estimates (two hands: one sink per hand)
        self.only_hand = q.get("hand", profile_hand)
        if self.only_hand not in ("left", "right"):
            raise SinkError(f"--sink {url!r}: hand={self.only_hand!r} must be right or left")
        if not self.path:
            raise SinkError(f"--sink {url!r}: missing path (e.g. opengloves:/dev/ttyUSB0)")
        if self.kind != "pipe":
            check_folder(url, self.path)
        self.format = q.get("format", "alpha")
        if self.format not in FORMATS:
            raise SinkError(f"--sink {url!r}: format={self.format!r} is not one of {', '.join(FORMATS)}")
        self.rate_hz = _option(url, q, "rate", DEFAULT_RATE_HZ, 0.0, 1000.0)  # 0 = uncapped
        self.max_value = int(_option(url, q, "max", MAX_ANALOG, 1, 1 << 20))
        self.baud = int(_option(url, q, "baud", 115200, 50, 4_000_000))
        self._baud_given = "baud" in q
        self.joints, self.splay, self.gestures = (q.get(k, "1") not in ("0", "false", "no", "off")
                                                  for k in ("joints", "splay", "gestures"))
        self.splay_sign = _option(url, q, "splay_sign", 1.0, -1.0, 1.0)
        self.driver = q.get("driver", DRIVERS[0])
        if self.driver not in DRIVERS:
            raise SinkError(f"--sink {url!r}: driver={self.driver!r} is not one of {', '.join(DRIVERS)}")
        self.lost = q.get("lost", LOST_MODES[0])
        if self.lost not in LOST_MODES:
            raise SinkError(f"--sink {url!r}: lost={self.lost!r} is not one of {', '.join(LOST_MODES)}")
        self.lo, self.hi = limit_arrays(limits)
        self.curl_deg = curl_deg
        self._writer: Any = None
        self._serial = False  # a real tty: the baud rate caps the line rate too
        self._gate = HandGate(self.rate_hz)
        self._tty_fd: int | None = None  # a serial port / pty opened by path: its input is the driver's back channel
        self.sent = 0
        self.skipped = 0  # estimates not written because of the rate cap

    @property
    def dropped(self) -> int:
        w = self._writer
        return int(getattr(w, "dropped", 0)) if w is not None else 0

    def open(self) -> None:
        if self._writer is not None:
            return
        if self.kind == "pty":
            w: Any = PtyWriter(self.path, label=self.name)
        elif self.kind == "pipe":
            w = WindowsPipeWriter(self.path, label=self.name)
        else:
            w = NonBlockingWriter(self.path, label=self.name)
        w.open()
        if isinstance(w, NonBlockingWriter) and w.fd is not None and w.kind == "chardev":
            configure_tty(w.fd, self.baud, self.name)
            # a pty (/dev/pts/N) has no wire speed: cap by baud only for real ports or an explicit ?baud=
            pty = os.path.realpath(self.path).startswith("/dev/pts/")
            self._serial = sys.platform != "win32" and os.isatty(w.fd) and (not pty or self._baud_given)
            self._tty_fd = w.fd if sys.platform != "win32" and os.isatty(w.fd) else None
        self._writer = w

    def frame(self, estimate: Estimate) -> OpenGlovesFrame:
        """The OpenGloves frame for an estimate (:func:`release_frame` for a lost hand with ``lost=release``)."""
        if not estimate.hand_present and self.lost == "release":
            return release_frame()
        return map_angles(estimate.angles_deg, self.lo, self.hi, splay_sign=self.splay_sign, gestures=self.gestures,
                          curl_deg=self.curl_deg)

    def encode(self, estimate: Estimate) -> bytes:
        fr = self.frame(estimate)
        if self.format == "pipe_v2":
            return pack_pipe_v2(fr)
        return encode_alpha(fr, max_value=self.max_value, joints=self.joints, splay=self.splay,
                            gestures=self.gestures, driver=self.driver).encode("ascii")

    @property
    def feedback_lines(self) -> int:
        """Lines the driver wrote back (force feedback / haptics) on a pty this sink created."""
        return int(getattr(self._writer, "feedback_lines", 0))

    def send(self, estimate: Estimate) -> bool:
        """Write the estimate's line / struct; False when nothing was written (rate cap, or the writer dropped
        it: counted in ``dropped``). A change of hand present / lost is written whatever the rate."""
        if self._writer is None:
            raise SinkError(f"{self.name}: send() before open()")
        if not self._gate.admit(estimate):
            self.skipped += 1
            return False
        data = self.encode(estimate)
        if self._serial:  # 10 bits per byte on the wire; keep 20 % headroom
            self._gate.limiters[estimate.hand].stretch(int(len(data) * 10 / (0.8 * self.baud) * 1e9))
        if self._tty_fd is not None:
            import termios

            with contextlib.suppress(OSError):  # discard the driver's force feedback, so its writes never block
                termios.tcflush(self._tty_fd, termios.TCIFLUSH)
        if self._writer.write(data):
            self.sent += 1
            return True
        return False

    def close(self) -> None:
        w, self._writer = self._writer, None
        if w is not None:
            w.close()

    def __enter__(self) -> OpenGlovesSink:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def make_og_sink(url: str, ctx: Any = None) -> OpenGlovesSink:
    """SinkFactory for ``opengloves:``; the joint ranges (and ``pipe:auto``'s hand) come from ``ctx.hand``."""
    hand = getattr(ctx, "hand", None)
    curl = None
    if hand is not None:
        from glovedrv.profile.curl import curl_bounds_deg

        lo, hi = limit_arrays(hand.limits_deg)
        cols = [MP_FLEX, PIP, DIP]  # = the thumb's CM palmar, MP, IP columns
        curl = curl_bounds_deg(hand, lo[:, cols].sum(1), hi[:, cols].sum(1))
    return OpenGlovesSink(url, limits=getattr(hand, "limits_deg", None), profile_hand=getattr(hand, "hand", "right"),
                          curl_deg=curl)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    """Built-in plugin: ``--sink opengloves:PATH``, ``opengloves:pty:LINK``, ``opengloves:pipe:HAND``."""
    register("opengloves", make_og_sink)
