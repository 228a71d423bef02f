"""hidapi backend: write each report to a physical HID "bridge" device by VID:PID.

For hosts where ``/dev/uhid`` is not available (Windows, macOS, locked-down
Linux) a small microcontroller (RP2040, ATmega32U4, ESP32-S2/S3 with TinyUSB)
can enumerate with :data:`~glovedrv.sinks.hid.descriptor.GLOVE_DESCRIPTOR` as
its *input* descriptor plus a 64-byte output report with the same report ID;
glovedrv writes every report as that output report (``hid_write``: first byte
the report ID) and the firmware replays it as its input report. docs/hid.md
describes the bridge contract.

Uses the ``hid`` module of the ``hidapi`` package (cython-hidapi):
``hid.device().open(vid, pid[, serial])``, ``set_nonblocking(1)``, ``write(bytes)``.
"""

from __future__ import annotations

import logging
from types import TracebackType
from typing import Any

from glovedrv.errors import SinkError

log = logging.getLogger(__name__)


def _import_hid() -> Any:
    try:
        import hid  # type: ignore[import-not-found]
    except ImportError as e:
        raise SinkError(f"hid:hidapi: the hidapi package is not usable ({e}); install it with "
                        "`pip install hidapi` (and libusb / libhidapi on Linux)") from None
    return hid


class HidapiDevice:
    """A physical HID device opened through hidapi; a context manager."""

    def __init__(self, vendor: int, product: int, serial: str | None = None) -> None:
        self.vendor = vendor
        self.product = product
        self.serial = serial
        self.label = f"hid:hidapi:{vendor:04x}:{product:04x}" + (f":{serial}" if serial else "")
        self._dev: Any = None
        self.dropped = 0

    def open(self) -> None:
        if self._dev is not None:
            return
        hid = _import_hid()
        dev = hid.device()
        try:
            if self.serial:
                dev.open(self.vendor, self.product, self.serial)
            else:
                dev.open(self.vendor, self.product)
        except (OSError, ValueError) as e:
            raise SinkError(f"{self.label}: HID device not found or not accessible ({e}): plug in the bridge, "
                            "check `lsusb` / the VID:PID, and on Linux give your user access to its hidraw node "
                            "(udev rule in docs/hid.md)") from None
        try:
            dev.set_nonblocking(1)
        except (OSError, ValueError) as e:
            log.debug("%s: set_nonblocking failed (%s)", self.label, e)
        self._dev = dev
        log.info("%s: opened", self.label)

    def write(self, report: bytes) -> bool:
        if self._dev is None:
            raise SinkError(f"{self.label}: device is not open")
        try:
            n = self._dev.write(bytes(report))
        except (OSError, ValueError) as e:
            self._drop_device()
            raise SinkError(f"{self.label}: write failed ({e}); the device was unplugged? it will be reopened") \
                from None
        if n is None or n < 0:
            try:
                msg = self._dev.error()
            except (OSError, ValueError):
                msg = "unknown error"
            self._drop_device()
            raise SinkError(f"{self.label}: write failed ({msg}); the device was unplugged? it will be reopened")
        return True

    def _drop_device(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None:
            try:
                dev.close()
            except (OSError, ValueError):
                pass

    def close(self) -> None:
        self._drop_device()

    def __enter__(self) -> HidapiDevice:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
