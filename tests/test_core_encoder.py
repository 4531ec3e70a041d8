"""The synthetic encoder of tests/float_reference.py, checked against hand values.

The fixed-vs-float tests are only as good as the readings they are fed, so the
generator itself is pinned: counts, edge times and sample times worked out by hand.
"""

from __future__ import annotations

import math

from float_reference import EncoderSim

R = 0.46
PPR = 100
PITCH = 2 * math.pi * R / PPR  # 0.028902652 m
V_1KHZ = PITCH * 1000.0  # 28.902652 m/s: one edge per millisecond


def test_constant_speed_edges_every_millisecond() -> None:
    enc = EncoderSim(R, PPR, v0=V_1KHZ)
    enc.drive_to(1.0, V_1KHZ)
    assert abs(V_1KHZ - 28.902652) < 1e-6
    # At 100.5 ms, 100 edges have happened (t = 1, 2, ..., 100 ms); latest at 100 ms.
    assert enc.read(0.1005) == (100, 100_000, 100_500)
    assert enc.read(0.2003) == (200, 200_000, 200_300)


def test_count_and_clock_wrap_with_offsets() -> None:
    enc = EncoderSim(R, PPR, clock_offset_us=(1 << 20) - 50_000, count_offset=4090, v0=V_1KHZ)
    enc.drive_to(1.0, V_1KHZ)
    count, edge, sample = enc.read(0.1005)
    assert count == (4090 + 100) - 4096  # 94
    assert edge == 100_000 - 50_000  # 50 000 after the wrap
    assert sample == 100_500 - 50_000


def test_no_edge_yet_reports_power_up_time() -> None:
    enc = EncoderSim(R, PPR, clock_offset_us=777, count_offset=5, v0=0.0)
    enc.drive_to(2.0, 0.0)
    assert enc.read(1.5) == (5, 777, (1_500_000 + 777) % (1 << 20))


def test_phase_shifts_first_edge() -> None:
    # Half a pitch already rolled: first edge after half a millisecond.
    enc = EncoderSim(R, PPR, phase=0.5, v0=V_1KHZ)
    enc.drive_to(1.0, V_1KHZ)
    assert enc.read(0.0006) == (1, 500, 600)


def test_wheel_that_stops_keeps_its_last_edge() -> None:
    # Decelerate linearly from 1 kHz to 0 over 0.1 s: 50 pitches rolled; with a quarter
    # pitch rolled at power-up, edge n is at distance (n - 0.25) pitches: 50 edges.
    enc = EncoderSim(R, PPR, phase=0.25, v0=V_1KHZ)
    enc.drive_to(0.1, 0.0)
    enc.drive_to(5.0, 0.0)

    def t_edge(n: int) -> float:  # s(t) = V t - V t^2 / (2 * 0.1) = (n - 0.25) pitch
        return 0.1 * (1 - math.sqrt(1 - 2 * (n - 0.25) * PITCH / (V_1KHZ * 0.1)))

    c1, e1, _ = enc.read(0.2)
    c2, e2, _ = enc.read(3.0)
    assert c1 == c2 == 50
    assert e1 == e2 == math.floor(t_edge(50) * 1e6)  # 0.1 (1 - sqrt(0.005)) s
    assert e1 == 92_928
    c, e, _ = enc.read(t_edge(25) + 1e-5)
    assert c == 25 and e == math.floor(t_edge(25) * 1e6)
