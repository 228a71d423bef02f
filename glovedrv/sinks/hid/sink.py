"""``hid:`` sink URLs -> a :class:`HidSink` over one of three backends (docs/hid.md).

- ``hid:uhid[?name=TEXT&vid=HEX&pid=HEX&bus=usb|bluetooth|virtual&uniq=TEXT]`` -- a
  virtual kernel HID device on Linux ``/dev/uhid``;
- ``hid:hidapi:VID:PID[:SERIAL]`` -- a physical HID bridge, VID/PID in hex;
- ``hid:file:PATH[?prefix=none|u16&append=0|1&rdesc=PATH]`` -- a file, FIFO or
  character device (e.g. a USB gadget's ``/dev/hidg0``).

Every backend gets the same 64-byte report (:func:`~glovedrv.sinks.hid.report.pack_report`).
"""

from __future__ import annotations

import logging
from types import TracebackType
from typing import Any, Protocol
from urllib.parse import parse_qs

from glovedrv.errors import SinkError, short_repr
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.sinks import check_folder, sink_arg
from glovedrv.sinks.hid.descriptor import GLOVE_DESCRIPTOR, DeviceIdentity
from glovedrv.sinks.hid.report import pack_report
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

BACKENDS = ("uhid", "hidapi", "file")
_OPTIONS = {  # and every backend: hand=right|left (this device carries only that hand)
    "uhid": ("name", "vid", "pid", "bus", "uniq", "path", "hand"),
    "hidapi": ("hand",),
    "file": ("prefix", "append", "rdesc", "hand"),
}
HANDS = ("right", "left")


class HidBackend(Protocol):
    dropped: int

    def open(self) -> None: ...

    def write(self, report: bytes) -> bool: ...

    def close(self) -> None: ...


def _query(url: str, raw: str, allowed: tuple[str, ...]) -> dict[str, str]:
    out: dict[str, str] = {}
    for k, vals in parse_qs(raw, keep_blank_values=True).items():
        if k not in allowed:
            hint = f"allowed: {', '.join(allowed)}" if allowed else "this backend takes no options"
            raise SinkError(f"{sink_arg(url)}: unknown option {short_repr(k)} ({hint})")
        if len(vals) != 1:
            raise SinkError(f"{sink_arg(url)}: option {short_repr(k)} given more than once")
        out[k] = vals[0]
    return out


def _hex16(url: str, what: str, text: str) -> int:
    try:
        v = int(text, 16)
    except ValueError:
        raise SinkError(f"{sink_arg(url)}: {what} {short_repr(text)} is not a hex number (e.g. 1209)") from None
    if not 0 <= v <= 0xFFFF:
        raise SinkError(f"{sink_arg(url)}: {what} {short_repr(text)} is outside 0000..ffff")
    return v


def _flag(url: str, key: str, text: str) -> bool:
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off", ""):
        return False
    raise SinkError(f"{sink_arg(url)}: option {key}={short_repr(text)} must be 0 or 1")


def parse_hid_url(url: str) -> tuple[str, str, dict[str, str]]:
    """``hid:KIND[:REST][?QUERY]`` -> (kind, rest, options); SinkError naming the URL when malformed."""
    if not url.startswith("hid:"):
        raise SinkError(f"{sink_arg(url)}: expected hid:uhid, hid:hidapi:VID:PID or hid:file:PATH")
    body, _, raw_query = url[4:].partition("?")
    kind, _, rest = body.partition(":")
    if kind not in BACKENDS:
        raise SinkError(f"{sink_arg(url)}: unknown HID backend {short_repr(kind)} "
                        f"(expected one of {', '.join(BACKENDS)})")
    return kind, rest, _query(url, raw_query, _OPTIONS[kind])


def make_backend(url: str) -> HidBackend:
    kind, rest, q = parse_hid_url(url)
    if kind == "uhid":
        from glovedrv.sinks.hid.uhid import UHID_PATH, UhidDevice

        if rest:
            raise SinkError(f"{sink_arg(url)}: hid:uhid takes options after '?', not ':{rest}'")
        d = DeviceIdentity()
        ident = DeviceIdentity(name=q.get("name", d.name),
                               vendor=_hex16(url, "vid", q["vid"]) if "vid" in q else d.vendor,
                               product=_hex16(url, "pid", q["pid"]) if "pid" in q else d.product)
        return UhidDevice(GLOVE_DESCRIPTOR, ident, path=q.get("path", UHID_PATH), bus=q.get("bus", "usb"),
                          uniq=q.get("uniq", ""), phys="glovedrv")
    if kind == "hidapi":
        from glovedrv.sinks.hid.hidapi_backend import HidapiDevice

        parts = rest.split(":", 2)
        if len(parts) < 2 or not parts[0] or not parts[1]:
            raise SinkError(f"{sink_arg(url)}: expected hid:hidapi:VID:PID[:SERIAL] with VID/PID in hex")
        serial = parts[2] if len(parts) == 3 and parts[2] else None
        return HidapiDevice(_hex16(url, "VID", parts[0]), _hex16(url, "PID", parts[1]), serial)
    from glovedrv.sinks.hid.file_backend import FileDevice

    if not rest:
        raise SinkError(f"{sink_arg(url)}: expected hid:file:PATH")
    check_folder(url, rest)
    return FileDevice(rest, prefix=q.get("prefix", "none"), append=_flag(url, "append", q.get("append", "0")),
                      rdesc_path=q.get("rdesc") or None, descriptor=GLOVE_DESCRIPTOR)


class HidSink:
    """Sends every estimate as one glove input report through ``backend``.

    With two hands, one device carries both (the report's left-hand bit tells them apart), or
    ``?hand=right`` / ``?hand=left`` makes a device that carries only that hand (``only_hand``).
    """

    def __init__(self, url: str, backend: HidBackend | None = None) -> None:
        self.name = url
        hand = parse_hid_url(url)[2].get("hand")
        if hand is not None and hand not in HANDS:
            raise SinkError(f"--sink {url!r}: hand={hand!r} must be right or left")
        self.only_hand: str | None = hand
        self.backend: HidBackend = backend if backend is not None else make_backend(url)
        self.sent = 0
        self._open = False

    @property
    def dropped(self) -> int:
        return int(getattr(self.backend, "dropped", 0))

    def open(self) -> None:
        if not self._open:
            self.backend.open()
            self._open = True

    def send(self, estimate: Estimate) -> None:
        if not self._open:
            raise SinkError(f"{self.name}: send() before open()")
        if self.backend.write(pack_report(estimate)):
            self.sent += 1

    def close(self) -> None:
        if self._open:
            self._open = False
            self.backend.close()

    def __enter__(self) -> HidSink:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def make_hid_sink(url: str, ctx: Any = None) -> HidSink:
    """SinkFactory for the ``hid`` scheme (``ctx`` is unused: the report does not depend on the profile)."""
    return HidSink(url)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    """Built-in plugin: ``--sink hid:uhid``, ``hid:hidapi:VID:PID[:SERIAL]``, ``hid:file:PATH`` (docs/hid.md)."""
    register("hid", make_hid_sink)
