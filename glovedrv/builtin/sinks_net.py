"""Built-in plugin: the network sinks ``udp://``, ``osc://`` (docs/protocol.md) and ``vmc://`` (docs/vmc.md)."""

from __future__ import annotations

from glovedrv.hookspecs import Register, hookimpl


def _udp(url, ctx):  # noqa: ANN001 - SinkFactory signature
    from glovedrv.sinks.udp import UdpSink

    return UdpSink(url)


def _osc(url, ctx):  # noqa: ANN001
    from glovedrv.sinks.osc import OscSink

    return OscSink(url, ctx)


def _vmc(url, ctx):  # noqa: ANN001
    from glovedrv.sinks.vmc import VmcSink

    return VmcSink(url, ctx)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    register("udp", _udp)
    register("osc", _osc)
    register("vmc", _vmc)
