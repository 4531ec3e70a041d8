"""Runs on a real vcan0 (host or UML guest, called by tests/hil_driver.py): sends
frames with can_dbc.bus.BusIO and with python-can, receives them both ways, and
writes what each side saw to a JSON file for tests/test_hil.py to judge. Not a test
module itself (no test_ prefix)."""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import can

from can_dbc.bus import BusIO, enlarge_receive_buffer, receive_drops

FRAMES = [
    {"arbitration_id": 0x101, "data": bytes(range(8)), "is_extended_id": False},
    {"arbitration_id": 0x020, "data": b"\x01\x02", "is_extended_id": False},
    {"arbitration_id": 0x1ABCDE, "data": b"\xff" * 8, "is_extended_id": True},
    {"arbitration_id": 0x101, "data": b"", "is_extended_id": False},
    {"arbitration_id": 0x102, "data": b"", "is_extended_id": False, "is_remote_frame": True,
     "dlc": 4},
]  # fmt: skip
FILTERED_OUT = {"arbitration_id": 0x555, "data": b"\x55", "is_extended_id": False}


def _seen(msg: can.Message | None) -> dict | None:
    if msg is None:
        return None
    return {
        "id": msg.arbitration_id,
        "data": bytes(msg.data).hex(),
        "ext": msg.is_extended_id,
        "rtr": msg.is_remote_frame,
        "dlc": msg.dlc,
        "channel": msg.channel,
        "timestamp_age_s": time.time() - msg.timestamp,
    }


def main(out: Path) -> int:
    keep = [{"can_id": 0x101, "can_mask": 0x7FF, "extended": False},
            {"can_id": 0x102, "can_mask": 0x7FF, "extended": False},
            {"can_id": 0x020, "can_mask": 0x7FF, "extended": False},
            {"can_id": 0x1ABCDE, "can_mask": 0x1FFFFFFF, "extended": True}]  # fmt: skip
    tx = can.Bus(interface="socketcan", channel="vcan0")
    rx_fast = can.Bus(interface="socketcan", channel="vcan0", can_filters=keep)
    rx_plain = can.Bus(interface="socketcan", channel="vcan0", can_filters=keep)
    io_tx, io_rx = BusIO(tx), BusIO(rx_fast)
    result: dict = {"fast_path": io_tx._sock is not None and io_rx._sock is not None}
    t = time.perf_counter()
    result["empty_nowait"] = _seen(io_rx.recv_nowait())
    result["empty_nowait_s"] = time.perf_counter() - t
    for i, f in enumerate(FRAMES + [FILTERED_OUT]):
        msg = can.Message(**f)
        if i % 2:
            io_tx.send(msg)  # BusIO's one-send path
        else:
            tx.send(msg)  # python-can's own
    time.sleep(0.1)
    result["fast"] = []
    while (m := io_rx.recv_nowait()) is not None:
        result["fast"].append(_seen(m))
    result["plain"] = []
    while (m := rx_plain.recv(0.0)) is not None:
        result["plain"].append(_seen(m))
    result["sent"] = [
        {"id": f["arbitration_id"], "data": f["data"].hex(), "ext": f["is_extended_id"],
         "rtr": bool(f.get("is_remote_frame")), "dlc": f.get("dlc", len(f["data"]))}
        for f in FRAMES
    ]  # fmt: skip
    result["rcvbuf"] = enlarge_receive_buffer(rx_plain)
    result["rmem_max"] = int(Path("/proc/sys/net/core/rmem_max").read_text())
    # A reader with the smallest queue the kernel allows, never read while 200 frames
    # pass: the kernel drops most of them, and says so; the large queue drops none.
    rx_small = can.Bus(interface="socketcan", channel="vcan0")
    rx_small.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1)
    rx_large = can.Bus(interface="socketcan", channel="vcan0")
    enlarge_receive_buffer(rx_large)
    for k in range(200):
        io_tx.send(can.Message(arbitration_id=0x300, data=k.to_bytes(2, "big")))
    time.sleep(0.1)
    result["drops_small"] = receive_drops(rx_small)
    result["drops_large"] = receive_drops(rx_large)
    for b in (tx, rx_fast, rx_plain, rx_small, rx_large):
        b.shutdown()
    out.write_text(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
