"""One helper for every bus-facing command: the bus arguments and opening the bus.

`--interface` and `--channel` (and `--bitrate`) are passed to python-can's
`can.Bus`; anything not given falls back to python-can's own resolution
(environment CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE, then ~/can.conf), exactly
as python-can's own tools do. Nothing here assumes vcan: `socketcan` on can0 or
`slcan` on a USB-CAN adapter (pyserial) work the same way.
"""

from __future__ import annotations

import argparse
from typing import Any

import can


class BusOpenError(RuntimeError):
    """The bus could not be opened; the message says which and how to fix it."""


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("CAN bus (python-can settings)")
    g.add_argument("--interface", help="python-can interface, e.g. socketcan, slcan, virtual")
    g.add_argument("--channel", help="channel, e.g. vcan0, can0, /dev/ttyACM0@115200")
    g.add_argument("--bitrate", type=int, help="bit rate for real buses (e.g. 500000)")


def bus_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if getattr(args, "interface", None):
        kw["interface"] = args.interface
    if getattr(args, "channel", None):
        kw["channel"] = args.channel
    if getattr(args, "bitrate", None):
        kw["bitrate"] = args.bitrate
    return kw


def open_bus(args: argparse.Namespace | None = None, **kwargs: Any) -> can.BusABC:
    """Open a python-can bus from parsed arguments plus keyword arguments."""
    kw = bus_kwargs(args) if args is not None else {}
    kw.update(kwargs)
    try:
        return can.Bus(**kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        where = ", ".join(f"{k}={v}" for k, v in kw.items()) or "python-can defaults"
        hint = (
            " (no vcan0 here? run `make vcan` on a Linux host, or use `wsp hil --uml`)"
            if kw.get("interface") == "socketcan"
            else ""
        )
        raise BusOpenError(f"cannot open CAN bus ({where}): {exc}{hint}") from None


def enlarge_receive_buffer(bus: can.BusABC, size: int = 8 << 20) -> int:
    """Give a SocketCAN bus a large kernel receive buffer, so a slow reader (a
    recorder, a process inside an emulated guest) queues frames instead of losing
    them. Returns the buffer size in effect, 0 where the bus has no socket."""
    import socket as _socket

    sock = getattr(bus, "socket", None)
    if sock is None:
        return 0
    for opt in (getattr(_socket, "SO_RCVBUFFORCE", None), _socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(_socket.SOL_SOCKET, opt, size)
            break
        except OSError:
            continue
    return int(sock.getsockopt(_socket.SOL_SOCKET, _socket.SO_RCVBUF))
