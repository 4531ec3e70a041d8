"""Check python-can over the guest's vcan0 (``python -m hil.uml check`` runs it inside).

First two buses in this process: a frame sent on one must arrive on the other.  Then
a ping-pong with a second process (this module again, with ``--echo``): ROUND_TRIPS
frames out and back, and the round-trip times' median, p99 and maximum.  Ends with
"UML vcan0 check OK", or exits non-zero with the step that failed.

    python -m hil.uml.check_vcan [ROUND_TRIPS]    # default 500
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

import can

CHANNEL = "vcan0"
PING_ID = 0x100  # checker -> echo
PONG_ID = 0x101  # echo -> checker, the same data
READY_ID = 0x102  # echo -> checker, once, when its bus is open
STOP = b"stop"


def _bus(*ids: int) -> can.BusABC:
    """A socketcan bus on vcan0 that receives only standard frames with ``ids``."""
    filters: list[can.typechecking.CanFilter] | None = None
    if ids:
        filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]
    return can.Bus(interface="socketcan", channel=CHANNEL, can_filters=filters)


def _frame(arbitration_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def _expect(ok: bool, what: object) -> None:
    if not ok:
        raise SystemExit(f"vcan0 check failed: {what}")


def echo() -> int:
    """The second process: send every ping back as a pong until "stop" or 10 s silence."""
    bus = _bus(PING_ID)
    bus.send(_frame(READY_ID, b"ready"))
    while True:
        m = bus.recv(timeout=10.0)
        if m is None or bytes(m.data) == STOP:
            break
        bus.send(_frame(PONG_ID, bytes(m.data)))
    bus.shutdown()
    return 0


def one_frame_between_two_sockets() -> None:
    a, b = _bus(), _bus()
    a.send(_frame(0x123, bytes(range(8))))
    got = b.recv(timeout=2.0)
    _expect(got is not None, "no frame received on vcan0")
    assert got is not None
    _expect(got.arbitration_id == 0x123 and bytes(got.data) == bytes(range(8)), got)
    print(f"vcan0: frame sent on one socket arrived on the other: {got}")
    a.shutdown()
    b.shutdown()


def ping_pong(round_trips: int) -> list[float]:
    """Round-trip times (s) of ``round_trips`` frames through the echo process, sorted."""
    ping = _bus(PONG_ID, READY_ID)
    child = subprocess.Popen([sys.executable, "-m", "hil.uml.check_vcan", "--echo"])
    ready = ping.recv(timeout=30.0)
    _expect(ready is not None and ready.arbitration_id == READY_ID, ready)
    rtts = []
    for i in range(round_trips):
        data = i.to_bytes(4, "little")
        t = time.perf_counter()
        ping.send(_frame(PING_ID, data))
        r = ping.recv(timeout=2.0)
        rtts.append(time.perf_counter() - t)
        _expect(r is not None and r.arbitration_id == PONG_ID and bytes(r.data) == data, (i, r))
    ping.send(_frame(PING_ID, STOP))
    _expect(child.wait(timeout=10) == 0, "the echo process failed")
    ping.shutdown()
    return sorted(rtts)


def _quantile_us(sorted_s: list[float], q: float) -> float:
    return sorted_s[min(len(sorted_s) - 1, int(q * len(sorted_s)))] * 1e6


def main(argv: list[str]) -> int:
    if argv[:1] == ["--echo"]:
        return echo()
    n = int(argv[0]) if argv else 500
    one_frame_between_two_sockets()
    rtts = ping_pong(n)
    print(
        f"ping-pong over vcan0 between two processes, {n} round trips: "
        f"median {statistics.median(rtts) * 1e6:.0f} us, p99 {_quantile_us(rtts, 0.99):.0f} us, "
        f"max {rtts[-1] * 1e6:.0f} us"
    )
    print("UML vcan0 check OK")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
