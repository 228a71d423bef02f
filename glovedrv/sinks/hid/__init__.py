"""Virtual HID glove: report descriptor, report packing and the uhid / hidapi / file backends.

See docs/hid.md. :data:`GLOVE_DESCRIPTOR` is the descriptor, :func:`pack_report`
turns an estimate into its 64-byte input report, :func:`decode_report` reads one
back, and :func:`make_hid_sink` builds the sink for a ``hid:`` URL.
"""

from glovedrv.sinks.hid.descriptor import GLOVE_DESCRIPTOR, REPORT_ID, REPORT_SIZE, DeviceIdentity
from glovedrv.sinks.hid.report import DecodedReport, decode_report, pack_report
from glovedrv.sinks.hid.sink import HidSink, make_hid_sink

__all__ = [
    "GLOVE_DESCRIPTOR", "REPORT_ID", "REPORT_SIZE", "DeviceIdentity",
    "DecodedReport", "decode_report", "pack_report", "HidSink", "make_hid_sink",
]
