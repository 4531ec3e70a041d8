"""The adaptive logic's cylinder-pressure estimate and its stepped re-application
(firmware/adaptive.py, "Cylinder pressure" and "Modulation").

Expected table entries are worked out by hand from the ISO 6358 law the module states
(dp_abs/dt = p_up phi / tau, tau = V / C): while the valve is choked the rate is
constant (fill) or proportional to the absolute pressure (release), which integrates in
closed form.  Expected modes come from the re-application rule, stepped by hand.
"""

from __future__ import annotations

import dataclasses
import math

from firmware.adaptive import anticipate, modulate, press_step, track_pressure
from firmware.calibration import DEFAULT_PATH, load_calibration
from firmware.core import init
from firmware.fixed import PRESS_SEGS, Q16_ONE
from firmware.slide_logic import BOGIE_FILL, BOGIE_HOLD, BOGIE_RELEASE
from firmware.state import PRESS_POINTS, CoreState

P_ATM = 1.01325  # bar absolute
BAR = float(Q16_ONE)


def core(**changes: object) -> CoreState:
    cal = dataclasses.replace(load_calibration(DEFAULT_PATH), **changes)  # type: ignore[arg-type]
    return init(cal)


def test_fill_step_from_empty_is_the_choked_rate_over_one_tick() -> None:
    """The fill table follows the NO (fill-path) valve's conductance, not the NC's."""
    st = core(no_valve_conductance_dm3_s_bar=5.0, nc_valve_conductance_dm3_s_bar=20.0)
    cal = load_calibration(DEFAULT_PATH)
    src = cal.cylinder_full_bar_g + P_ATM
    for b in range(3):
        tau = cal.cylinder_volume_l[b] / 5.0
        # Choked for the whole tick: the cylinder stays below b * src (checked here).
        rise = src / tau * cal.tick_period_s
        assert P_ATM + rise <= cal.valve_critical_ratio * src
        assert abs(st.fill_step[b * PRESS_POINTS] / BAR - rise) <= 1.0 / BAR


def test_vent_step_from_full_is_the_choked_exponential_over_one_tick() -> None:
    """The vent table follows the NC (vent-path) valve's conductance, not the NO's."""
    st = core(no_valve_conductance_dm3_s_bar=20.0, nc_valve_conductance_dm3_s_bar=5.0)
    cal = load_calibration(DEFAULT_PATH)
    p0 = cal.cylinder_full_bar_g + P_ATM
    for b in range(3):
        tau = cal.cylinder_volume_l[b] / 5.0
        p1 = p0 * math.exp(-cal.tick_period_s / tau)
        assert P_ATM / p1 <= cal.valve_critical_ratio  # choked all the tick
        got = st.vent_step[b * PRESS_POINTS + PRESS_SEGS] / BAR
        assert abs(got - (p0 - p1)) < 1e-3, (b, got, p0 - p1)


def test_the_table_ends_nothing_to_fill_at_full_and_nothing_to_vent_at_zero() -> None:
    st = core()
    # The last point, PRESS_SEGS * p_seg, lies a few LSB under the full application
    # (p_seg is truncated): almost nothing left to fill there.
    assert 0 <= st.p_full - PRESS_SEGS * st.p_seg < PRESS_SEGS
    for b in range(3):
        assert 0 <= st.fill_step[b * PRESS_POINTS + PRESS_SEGS] < round(1e-3 * BAR)
        assert st.vent_step[b * PRESS_POINTS] == 0
    assert st.p_full == round(3.6 * BAR)
    assert st.p_seg == st.p_full // PRESS_SEGS
    assert st.p_end == st.p_full - st.p_seg // 2


def test_press_step_interpolates_linearly_and_truncates() -> None:
    table = [0] * (3 * PRESS_POINTS)
    table[PRESS_POINTS + 2] = 1000
    table[PRESS_POINTS + 3] = 2001
    seg = 300
    assert press_step(table, 1, 2 * seg, seg) == 1000
    assert press_step(table, 1, 2 * seg + 150, seg) == 1000 + 1001 * 150 // 300  # 1500
    assert press_step(table, 1, 2 * seg + 299, seg) == 1000 + 1001 * 299 // 300  # 1997
    # Falling between entries: truncation toward zero, as C's division.
    table[PRESS_POINTS + 4] = 0
    assert press_step(table, 1, 3 * seg + 100, seg) == 2001 - (2001 * 100) // 300  # 1334
    # Beyond the table: its last entry; below zero: its first.
    table[2 * PRESS_POINTS - 1] = 7
    assert press_step(table, 1, 100 * seg, seg) == 7
    assert press_step(table, 1, -5, seg) == table[PRESS_POINTS]


def test_track_pressure_fills_vents_holds_and_clamps() -> None:
    st = core()
    b = 2
    track_pressure(st, b, BOGIE_FILL)
    assert st.p_est[b] == st.fill_step[b * PRESS_POINTS] and st.filled[b] == 1
    before = st.p_est[b]
    track_pressure(st, b, BOGIE_HOLD)
    assert st.p_est[b] == before and st.filled[b] == 1
    st.p_est[b] = st.p_full
    track_pressure(st, b, BOGIE_FILL)
    assert st.p_est[b] == st.p_full
    track_pressure(st, b, BOGIE_RELEASE)
    assert st.p_est[b] == st.p_full - st.vent_step[b * PRESS_POINTS + PRESS_SEGS]
    assert st.filled[b] == 0
    # Half a segment up: half the first segment's vent step (interpolated from 0).
    half = st.p_seg // 2
    st.p_est[b] = half
    track_pressure(st, b, BOGIE_RELEASE)
    v1 = st.vent_step[b * PRESS_POINTS + 1]
    assert st.p_est[b] == half - v1 * half // st.p_seg
    st.p_est[b] = 0
    track_pressure(st, b, BOGIE_RELEASE)
    assert st.p_est[b] == 0


def _reapply(st: CoreState, b: int, ticks: int) -> list[int]:
    """Modes of bogie b over `ticks` quiet ticks (no creep, no speed change)."""
    creep = [0] * 6
    for j in (2 * b, 2 * b + 1):
        st.ready[j] = 1
        st.fresh[j] = 0
    modes = []
    for _ in range(ticks):
        mode = modulate(st, b, creep, 0, st.target[b] + st.learned_margin, 1)
        st.prev_mode[b] = mode
        track_pressure(st, b, mode)
        modes.append(mode)
    return modes


def test_reapplication_is_quick_to_just_below_the_runaway_then_slow_and_speeding_up() -> None:
    st = core(reapply_hold_ticks=2, reapply_hold_near_ticks=8, reapply_gap_pct=10.0)
    b = 0
    slip = round(2.0 * BAR)
    st.mod_active[b] = 1
    st.p_slip[b] = slip
    st.p_est[b] = round(1.0 * BAR)
    st.hold_len[b] = 8
    st.step_count[b] = 0
    st.prev_mode[b] = BOGIE_RELEASE
    aim = slip - slip * st.reapply_gap // Q16_ONE  # 0.9 x 2.0 bar
    modes = _reapply(st, b, 60)
    fills = [k for k, m in enumerate(modes) if m == BOGIE_FILL]
    assert all(m in (BOGIE_FILL, BOGIE_HOLD) for m in modes)
    # Quick steps: two holds, one fill, while a step stays at or below the aim.
    p = round(1.0 * BAR)
    k = 2
    expect = []
    while p + press_step(st.fill_step, b, p, st.p_seg) <= aim:
        expect.append(k)
        p += press_step(st.fill_step, b, p, st.p_seg)
        k += 3
    assert len(expect) >= 2  # 1.0 -> 1.8 bar takes several 0.25 bar steps
    # Then the slow steps after 8 holds, then 4, then 2 (halving down to reapply_hold).
    k = expect[-1]
    for holds in (8, 4, 2, 2):
        k += holds + 1
        expect.append(k)
    assert fills[: len(expect)] == expect, (fills, expect)


def test_modulation_ends_when_the_estimate_is_back_at_the_full_application() -> None:
    st = core(reapply_hold_ticks=0, reapply_hold_near_ticks=0)
    b = 1
    st.mod_active[b] = 1
    st.p_slip[b] = st.p_full
    st.p_est[b] = st.p_end - 1
    modes = _reapply(st, b, 3)
    assert modes[0] == BOGIE_FILL and st.p_est[b] >= st.p_end
    assert st.mod_active[b] == 0 and modes[1:] == [BOGIE_FILL, BOGIE_FILL]


def test_a_runaway_records_the_pressure_it_ran_away_at() -> None:
    st = core()
    b = 0
    st.p_est[b] = round(2.5 * BAR)
    st.filled[b] = 1
    creep = [0] * 6
    creep[0] = st.target[b] + st.learned_margin + 100  # over the limit
    st.ready[0] = st.ready[1] = 1
    mode = modulate(st, b, creep, 0, st.target[b] + st.learned_margin, 1)
    assert mode == BOGIE_RELEASE
    assert st.p_slip[b] == round(2.5 * BAR) and st.mod_active[b] == 1
    assert st.hold_len[b] == st.reapply_hold_near and st.step_count[b] == 0


def _over_limit(st: CoreState, b: int, excess: int) -> tuple[list[int], int]:
    """Creep with bogie b's first wheelset ``excess`` (Q16) over its limit and no speed
    change measured (neither sliding nor recovering): the creep list and the limit."""
    lim = st.target[b] + st.learned_margin
    creep = [0] * 6
    creep[2 * b] = lim + excess
    for j in range(6):
        st.ready[j] = 1
        st.fresh[j] = 0
    return creep, lim


def test_a_release_pulse_is_watched_for_reapply_hold_ticks_before_the_next() -> None:
    for watch in (1, 2, 3):
        st = core(reapply_hold_ticks=watch)
        b = 1
        st.p_est[b] = round(2.5 * BAR)
        st.filled[b] = 1
        creep, lim = _over_limit(st, b, 100)  # over the limit, below twice it
        modes = []
        for _ in range(3 * (watch + 1)):
            mode = modulate(st, b, creep, 0, lim, 1)
            st.prev_mode[b] = mode
            track_pressure(st, b, mode)
            modes.append(mode)
        # One release tick, then `watch` hold ticks, over and over.
        assert modes == ([BOGIE_RELEASE] + [BOGIE_HOLD] * watch) * 3, (watch, modes)


def test_far_over_the_limit_the_release_is_continuous() -> None:
    st = core(reapply_hold_ticks=2)
    b = 0
    st.p_est[b] = round(3.0 * BAR)
    st.filled[b] = 1
    creep, lim = _over_limit(st, b, 0)
    creep[0] = 2 * lim + 1  # more than twice the limit
    modes = []
    for _ in range(4):
        mode = modulate(st, b, creep, 0, lim, 1)
        st.prev_mode[b] = mode
        track_pressure(st, b, mode)
        modes.append(mode)
    assert modes == [BOGIE_RELEASE] * 4


def _slow_step_due(st: CoreState, b: int) -> None:
    """Bogie b modulating, its next step a slow one (above the aim) and due now."""
    st.mod_active[b] = 1
    st.p_slip[b] = round(2.0 * BAR)
    st.p_est[b] = round(1.95 * BAR)  # 1.95 + a step > 0.9 x 2.0: no quick step
    st.hold_len[b] = 4
    st.step_count[b] = 4
    st.prev_mode[b] = BOGIE_HOLD


def test_no_slow_step_while_a_wheelset_creeps_half_the_target_above_the_wagons_lowest() -> None:
    st = core()
    b = 0
    lim = st.target[b] + st.learned_margin
    half = st.target[b] // 2
    for j in range(6):
        st.ready[j] = 1
        st.fresh[j] = 0
    # Half the target above the others: that pressure is at the peak, hold it.
    _slow_step_due(st, b)
    creep = [0, half, 0, 0, 0, 0]
    assert modulate(st, b, creep, 0, lim, 1) == BOGIE_HOLD
    # One LSB less: room for the step.
    _slow_step_due(st, b)
    creep = [0, half - 1, 0, 0, 0, 0]
    assert modulate(st, b, creep, 0, lim, 1) == BOGIE_FILL
    # The same creep on every wheelset is v_est's error, not this bogie's: step.
    _slow_step_due(st, b)
    creep = [half] * 6
    assert modulate(st, b, creep, 0, lim, 1) == BOGIE_FILL


def test_a_runaway_from_the_full_application_arms_the_other_bogies_at_it() -> None:
    st = core(anticipate_release_ticks=2)
    cal = load_calibration(DEFAULT_PATH)
    for b in range(3):
        st.p_est[b] = st.p_full
    st.mod_active[2] = 1  # bogie 2 modulates already: not armed
    assert anticipate(st, 0, BOGIE_RELEASE, 1) == BOGIE_RELEASE
    assert list(st.prevent) == [0, 2, 0]
    # Bogie 1 releases twice although its own wheels would fill, then fills.
    p0 = cal.cylinder_full_bar_g + P_ATM
    tau = cal.cylinder_volume_l[1] / cal.nc_valve_conductance_dm3_s_bar
    first_vent = p0 - p0 * math.exp(-cal.tick_period_s / tau)  # choked, as above
    modes = []
    for _ in range(3):
        mode = anticipate(st, 1, BOGIE_FILL, 0)
        if len(modes) == 0:
            # It re-applies as after a runaway from the pressure the release leaves.
            assert abs(st.p_slip[1] / BAR - (3.6 - first_vent)) < 2e-3
            assert st.mod_active[1] == 1 and st.hold_len[1] == st.reapply_hold_near
        track_pressure(st, 1, mode)
        modes.append(mode)
    assert modes == [BOGIE_RELEASE, BOGIE_RELEASE, BOGIE_FILL]
    # A runaway from below the full application arms nobody; its own release disarms.
    st.prevent[2] = 1
    assert anticipate(st, 2, BOGIE_RELEASE, 0) == BOGIE_RELEASE
    assert list(st.prevent) == [0, 0, 0]
    # No anticipation with 0 ticks.
    st = core(anticipate_release_ticks=0)
    for b in range(3):
        st.p_est[b] = st.p_full
    anticipate(st, 0, BOGIE_RELEASE, 1)
    assert anticipate(st, 1, BOGIE_FILL, 0) == BOGIE_FILL


def test_a_bogie_released_in_anticipation_steps_up_only_after_passing_the_spot() -> None:
    """Bogie 0's runaway from the full application sets bogie 1 one pitch and bogie 2
    two pitches to travel, each plus the margin; at v_est 10 m/s a tick is 1 m of it, and a
    slow step that is due waits until the distance is gone."""
    st = core(anticipate_release_ticks=2, bogie_pitch_m=15.3, anticipate_follow_margin_m=2.0)
    for b in range(3):
        st.p_est[b] = st.p_full
    assert anticipate(st, 0, BOGIE_RELEASE, 1) == BOGIE_RELEASE
    m = 65536  # Q16.16: 1 m
    pitch = round(15.3 * m)  # the calibration's pitch, rounded to Q16.16 once
    assert list(st.follow) == [0, pitch + 2 * m, 2 * pitch + 2 * m]
    for j in range(6):
        st.ready[j] = 1
        st.fresh[j] = 0
    st.v_est = 10 * m  # 1 m per 100 ms tick
    lim = st.target[2] + st.learned_margin
    creep = [0] * 6
    modes = []
    for _ in range(34):
        _slow_step_due(st, 2)
        modes.append(modulate(st, 2, creep, 0, lim, 1))
    # 32.6 m: 32 ticks leave 0.6 m, the 33rd ends it and steps.
    assert modes == [BOGIE_HOLD] * 32 + [BOGIE_FILL, BOGIE_FILL]
    assert st.follow[2] == 0
    # The bogie's own release (its wheels on that rail) ends the wait at once.
    st.follow[1] = 5 * m
    _slow_step_due(st, 1)
    assert modulate(st, 1, [0, 0, 2 * lim, 0, 0, 0], 0, lim, 1) == BOGIE_RELEASE
    assert st.follow[1] == 0
    # No anticipated release, no wait.
    st = core(anticipate_release_ticks=0)
    for b in range(3):
        st.p_est[b] = st.p_full
    anticipate(st, 0, BOGIE_RELEASE, 1)
    assert list(st.follow) == [0, 0, 0]
