"""One helper for every bus-facing command: the bus arguments and opening the bus.

`--interface` and `--channel` (and `--bitrate`) are passed to python-can's
`can.Bus`; anything not given falls back to python-can's own resolution
(environment CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE, then ~/can.conf), exactly
as python-can's own tools do. Nothing here assumes vcan: `socketcan` on can0 or
`slcan` on a USB-CAN adapter (pyserial) work the same way.
"""

from __future__ import annotations

import argparse
import errno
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


# Linux's SO_RCVBUFFORCE (asm-generic/socket.h), which Python's socket module does not
# export: as root it sets the buffer past net.core.rmem_max (4 MiB in the UML guest).
SO_RCVBUFFORCE = 33


def enlarge_receive_buffer(bus: can.BusABC, size: int = 64 << 20) -> int:
    """Give a SocketCAN bus a large kernel receive buffer, so a slow reader (a
    recorder, a process inside an emulated guest) queues frames instead of losing
    them. Returns the buffer size in effect (the kernel doubles what it is given), 0
    where the bus has no socket. A lockstep plant in the UML guest sends about 4 000
    frames/s with every latch on the bus, more than the guest's recorder writes: over
    a 45 s stop its queue outgrows 8 MiB and frames are dropped. Without root the buffer
    is net.core.rmem_max."""
    import socket as _socket

    sock = getattr(bus, "socket", None)
    if sock is None:
        return 0
    for opt in (getattr(_socket, "SO_RCVBUFFORCE", SO_RCVBUFFORCE), _socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(_socket.SOL_SOCKET, opt, size)
            break
        except OSError:
            continue
    return int(sock.getsockopt(_socket.SOL_SOCKET, _socket.SO_RCVBUF))


# Linux's SO_MEMINFO (asm-generic/socket.h): a socket's memory counters, u32 each, in
# the order of enum sk_meminfo (linux/sock_diag.h); SK_MEMINFO_DROPS is the ninth, the
# frames the kernel dropped because the receive queue was full.
SO_MEMINFO = 55
SK_MEMINFO_VARS = 9
SK_MEMINFO_DROPS = 8


def receive_drops(bus: can.BusABC) -> int | None:
    """Frames the kernel dropped on a SocketCAN bus's socket since it opened, because its
    receive queue was full (a reader that fell behind); None where the bus has no
    socket or the kernel does not count them. A recorder that lost frames wrote an
    incomplete trace: its caller must say so."""
    import socket as _socket
    import struct as _struct

    sock = getattr(bus, "socket", None)
    if sock is None:
        return None
    try:
        raw = sock.getsockopt(_socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_VARS)
    except OSError:
        return None
    if len(raw) < 4 * SK_MEMINFO_VARS:
        return None
    return int(_struct.unpack_from(f"={SK_MEMINFO_VARS}I", raw)[SK_MEMINFO_DROPS])


try:  # SocketCAN exists on Linux only
    from can.interfaces.socketcan.socketcan import SocketcanBus, build_can_frame, capture_message
except ImportError:  # pragma: no cover - not Linux
    SocketcanBus = None  # type: ignore[assignment,misc]

_TX_BUSY = (errno.EAGAIN, errno.ENOBUFS)


class BusIO:
    """Sending and receiving on a python-can bus, with fewer system calls per frame.

    python-can's `SocketcanBus.send` runs a `select()` and reads the clock for every
    frame, and `recv` does the same before each `recvmsg`. On a native host that costs
    microseconds; in an emulated guest (User-Mode Linux, where every system call and
    every clock read traps to the host, about 15 µs each) it is most of a lockstep
    tick. On a `SocketcanBus` this sends with one `send()` and drains with one
    non-blocking `recvmsg()` per frame, using python-can's own frame packing
    (`build_can_frame`, `capture_message`); a full transmit queue falls back to
    python-can's `send` with its timeout. On any other bus (virtual, slcan, ...) it
    simply calls the bus. Kernel-side filters are what filter a SocketCAN bus, so
    frames read here are the ones `bus.recv` would return.

    The socket is switched to non-blocking; python-can's own `recv` and `send` still
    work on it (they `select()` first).
    """

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._sock = None
        self._sock_channel = ""
        if SocketcanBus is not None and isinstance(bus, SocketcanBus) and bus.channel:
            self._sock = bus.socket
            self._sock_channel = bus.channel
            self._sock.setblocking(False)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame; raises `can.CanError` as `bus.send` does."""
        if self._sock is None:
            self.bus.send(msg, timeout)
            return
        try:
            self._sock.send(build_can_frame(msg))
        except OSError as exc:
            if exc.errno not in _TX_BUSY:
                raise can.CanOperationError(
                    f"Failed to transmit: {exc.strerror}", exc.errno
                ) from None
            self.bus.send(msg, timeout)

    def recv(self, timeout: float | None) -> can.Message | None:
        """Wait up to `timeout` s for a frame (python-can's `recv`); 0 or less: only a
        frame already queued (`recv_nowait`)."""
        if timeout is not None and timeout <= 0:
            return self.recv_nowait()
        return self.bus.recv(timeout)

    def recv_nowait(self) -> can.Message | None:
        """A frame already queued, or None at once."""
        if self._sock is None:
            return self.bus.recv(0.0)
        try:
            msg = capture_message(self._sock)
        except can.CanOperationError as exc:
            if exc.error_code in (errno.EAGAIN, errno.EWOULDBLOCK):
                return None
            raise
        if msg is not None and not msg.channel:
            msg.channel = self._sock_channel
        return msg
