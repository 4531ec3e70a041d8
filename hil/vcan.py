"""Host-side SocketCAN: is there a usable vcan0 (``make vcan`` creates one)."""

from __future__ import annotations

import socket

__all__ = ["host_has_vcan"]


def host_has_vcan(channel: str = "vcan0") -> bool:
    """True if a raw CAN socket can be opened and bound to ``channel`` on this host."""
    af_can = getattr(socket, "AF_CAN", None)
    can_raw = getattr(socket, "CAN_RAW", None)
    if af_can is None or can_raw is None:  # not Linux
        return False
    try:
        with socket.socket(af_can, socket.SOCK_RAW, can_raw) as sock:
            sock.bind((channel,))
    except OSError:
        return False
    return True
