"""The start of a tick (firmware.tick_start.start_tick) and its three parameters.

Readings: wheelset j rolls PULSES[j] pulses in every 0.1 s tick, its latest edge at the
sample time, so its speed is PULSES[j] pitches per 0.1 s (hand value in the helper);
the first tick seeds, the second's interval starts at an edge of unknown age (no speed),
the third measures: the first v_est is then v_max itself (eq 16 with no previous one).
"""

from __future__ import annotations

import math

import pytest

from firmware import faults as F
from firmware.calibration import PAPER_PATH, load_calibration
from firmware.core import CoreInputs, CoreOutputs, CoreState, init
from firmware.fixed import WHEEL_FACTOR_ONE
from firmware.tick_start import start_tick

PULSES = (100, 103, 97, 110, 101, 99)  # per tick, all distinct: a strict ranking
TICK_US = 100_000
Q16 = 65536


def hand_speed_q16(j: int, pulses: int) -> float:
    """pulses pitches in one tick, in Q16.16 m/s, from the calibration's radius."""
    cal = load_calibration(PAPER_PATH)
    pitch_m = 2 * math.pi * cal.wheel_radius_m[j] / cal.pulses_per_rev
    return pulses * pitch_m / (TICK_US / 1e6) * Q16


def feed(inp: CoreInputs, k: int, valid: int = 1) -> None:
    for j in range(6):
        inp.pulse_count[j] = (k * PULSES[j]) & 0xFFF
        inp.edge_time_us[j] = (k * TICK_US) % (1 << 20)
        inp.sample_time_us[j] = (k * TICK_US) % (1 << 20)
        inp.valid[j] = valid


def run(correct: int, rank2: int, ticks: int = 3) -> tuple[CoreState, CoreOutputs, int]:
    st = init(load_calibration(PAPER_PATH), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    faults = 0
    for k in range(ticks):
        feed(inp, k)
        faults = start_tick(st, inp, out, correct, rank2, st.amin_dt)
        assert out.tick == k
    return st, out, faults


def test_speeds_are_the_hand_values() -> None:
    st, out, faults = run(0, 0)
    for j in range(6):
        assert abs(out.wheel_speed[j] - hand_speed_q16(j, PULSES[j])) <= 1.0
    assert faults & F.WHEEL_INVALID_MASK == 0


@pytest.mark.parametrize("rank2", [0, 1])
def test_rank_picks_the_fastest_or_the_second(rank2: int) -> None:
    st, out, _ = run(0, rank2)
    ranked = sorted(out.wheel_speed, reverse=True)
    assert st.v_est_ready == 1
    assert st.v_est == ranked[rank2]
    assert out.v_est == 0  # the end of the tick writes out.v_est, not the start
    fastest = max(range(6), key=lambda j: PULSES[j])
    assert out.wheel_speed[fastest] == ranked[0]


def test_uncorrected_leaves_the_factor_state_alone() -> None:
    st = init(load_calibration(PAPER_PATH), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    for j in range(6):
        st.corr_speed[j] = 12345 + j
        st.wheel_dv[j] = -7 - j
    for k in range(4):
        feed(inp, k)
        start_tick(st, inp, out, 0, 0, st.amin_dt)
    assert st.corr_speed == [12345 + j for j in range(6)]
    assert st.wheel_dv == [-7 - j for j in range(6)]
    assert out.wheel_speed == st.speed


def test_corrected_speeds_are_speed_times_factor() -> None:
    st = init(load_calibration(PAPER_PATH), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    pct = (1.0, 1.02, 0.98, 1.01, 0.99, 1.005)
    for j in range(6):
        st.wheel_factor[j] = round(pct[j] * WHEEL_FACTOR_ONE)
    seen = []
    for k in range(4):
        feed(inp, k)
        start_tick(st, inp, out, 1, 0, st.amin_dt)
        seen.append(list(out.wheel_speed))
    for j in range(6):
        want = hand_speed_q16(j, PULSES[j]) * pct[j]
        assert abs(out.wheel_speed[j] - want) <= 2.0, j
        assert st.corr_speed[j] == out.wheel_speed[j]
        # measured on ticks 2 and 3: the change between them; 0 on tick 2 (no previous)
        assert st.wheel_dv[j] == seen[3][j] - seen[2][j]
    assert st.v_est == max(seen[3])


def test_no_reading_extrapolates_along_the_given_bound() -> None:
    st, out, _ = run(0, 0)
    before = st.v_est
    amin_dt = -5000  # Q16.16 per tick, not the calibration's: the parameter is used
    inp = CoreInputs()
    feed(inp, 3, valid=0)
    faults = start_tick(st, inp, out, 0, 0, amin_dt)
    assert st.v_est == before + amin_dt
    assert faults & F.NO_VALID_WHEEL
    assert faults & F.WHEEL_INVALID_MASK == F.WHEEL_INVALID_MASK  # all six unusable


def test_before_any_speed_v_est_is_zero_and_not_ready() -> None:
    st = init(load_calibration(PAPER_PATH), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    feed(inp, 0)
    faults = start_tick(st, inp, out, 1, 1, st.amin_dt)
    assert (st.v_est, st.v_est_ready, faults & F.NO_VALID_WHEEL) == (0, 0, 0)
    assert out.creep == [0] * 6
