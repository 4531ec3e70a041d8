"""Host-side SocketCAN vcan helpers: is there a usable vcan0, and how to make one."""

from __future__ import annotations

import os
import socket

__all__ = ["host_has_vcan", "setup_host_vcan_commands"]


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


def setup_host_vcan_commands(channel: str = "vcan0") -> list[list[str]]:
    """The commands ``make vcan`` runs to create ``channel`` (with sudo when not root)."""
    sudo = [] if os.geteuid() == 0 else ["sudo"]
    return [
        [*sudo, "modprobe", "vcan"],
        [*sudo, "ip", "link", "add", "dev", channel, "type", "vcan"],
        [*sudo, "ip", "link", "set", "up", channel],
    ]
