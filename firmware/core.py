"""The WSP controller core: ``init`` / ``reset`` / ``step``, pure and allocation-free.

    st = init(load_calibration())          # once: fixed-point constants, zeroed state
    inp, out = CoreInputs(), CoreOutputs() # once: preallocated records
    every 100 ms:  (adapter fills inp) ; step(st, inp, out) ; (adapter sends out)

Two logics share this core, chosen by the calibration's ``[logic] mode``: "paper"
(``MODE_PAPER``, below; calibration/paper.toml) and "adaptive" (``MODE_ADAPTIVE``,
firmware.adaptive; the default calibration).  A board's power-up is ``init`` then
``load_factors`` with the diameter factors read from its non-volatile memory;
``reset`` keeps the factors (they describe the wheels, not the run).

In the paper's mode, ``step`` is one tick of the paper's controller (sec. 3): wheel
speeds from the encoder readings (firmware.wheel_speed), v_est by eq (15)-(17)
(firmware.estimator), creep by eq (14), all three in the start of a tick both logics
share (firmware.tick_start), then the Table 2 threshold and the bogie valve pairs
(firmware.slide_logic).  It uses
integers only (formats in firmware.fixed), builds no object, does no I/O, reads no
clock and never raises: abnormal inputs become bits in ``out.faults``
(firmware.faults).  Until the first speed estimate it reports NOT_READY and commands
FILL on every bogie: on the first tick after reset there is no speed at all, and with
rolling wheels the first measured speed comes on the third tick (firmware.wheel_speed
explains why the first interval after a seed is not trusted).

Safety (firmware.safety): readings are checked for plausibility per wheelset (stale,
speed jump, zero while moving); a wheelset that is unusable on a tick or judged faulty
is left out of v_est and its bogie is passive (OFF, valves de-energised) on that tick;
a bogie's valve pair out of fill for ``safety_timer_s`` without a break inhibits that
bogie until standstill.  When every input is lost every bogie is passive.  Every fault
has a bit (firmware.faults) and a counter (``CoreState.fault_count``).

What it cannot do: it knows time only from the encoder clocks and its own tick count
(dt of eq 16 is the nominal period, whatever the real spacing of the calls); it does
not watch its own timing (the process around it does; the valve drivers fall back to
fill when its commands stop).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from firmware.adaptive import PROBE_UNDECIDED, step_adaptive
from firmware.faults import (
    FACTORS_REJECTED,
    N_FAULT_BITS,
    NOT_READY,
    WHEEL_FAULTY_MASK,
    WHEEL_FAULTY_SHIFT,
    WHEEL_INVALID_MASK,
    WHEEL_INVALID_SHIFT,
)
from firmware.fixed import (
    ACCEL_FILTER_GAIN,
    CLOCK_MOD,
    PRESS_ONE_BAR,
    PRESS_SEGS,
    Q16_ONE,
    US_PER_S,
    WHEEL_FACTOR_ONE,
    to_fixed,
)
from firmware.safety import (
    bogie_faults,
    bogie_guard,
    check_recovery,
    standstill_reset,
)
from firmware.slide_logic import (
    BOGIE_FILL,
    BOGIE_HOLD,
    BOGIE_OFF,
    BOGIE_RELEASE,
    bogie_decision,
    threshold_q16,
)
from firmware.state import (
    N_BOGIES,
    N_WHEELSETS,
    PRESS_POINTS,
    CoreInputs,
    CoreOutputs,
    CoreState,
    CoreVars,
)
from firmware.tick_end import finish
from firmware.tick_start import start_tick

if TYPE_CHECKING:
    from firmware.calibration import Calibration

__all__ = [
    "CoreInputs",
    "CoreOutputs",
    "CoreState",
    "CoreVars",
    "MODE_ADAPTIVE",
    "MODE_PAPER",
    "init",
    "load_factors",
    "reset",
    "step",
]

KMH_PER_MPS = 3.6
MODE_PAPER = 0  # calibration [logic] mode = "paper": sec. 3 as published (below)
MODE_ADAPTIVE = 1  # mode = "adaptive": firmware.adaptive
P_ATM_BAR_A = 1.01325  # bar absolute, ISO 2533 standard atmosphere: where the NC valve vents
PRESS_SUBSTEPS = 100  # Euler steps per tick of the pressure model's tables (init only)


def init(calibration: Calibration, debug: bool = False) -> CoreState:
    """Derive the fixed-point constants from a Calibration (the only float code) and
    return a reset CoreState.  ``debug=True`` checks intermediates against their widths.

    The calibration must have been validated (``firmware.calibration``); its ranges are
    what keep every constant inside its C type.
    """
    cal = calibration
    st = CoreState()
    q = float(Q16_ONE)
    for j in range(N_WHEELSETS):
        pitch_m = 2.0 * math.pi * cal.wheel_radius_m[j] / cal.pulses_per_rev
        st.k_pulse[j] = to_fixed(pitch_m * US_PER_S, q)  # int64
    st.tick_us = to_fixed(cal.tick_period_s, US_PER_S)
    # Longest gap (ticks) after which a sample can still be differenced in the 20-bit
    # clock, keeping one tick of margin for sampling jitter: (gap + 1) ticks <= 2**20 - 1 tick.
    st.max_gap_ticks = (CLOCK_MOD - 2 * st.tick_us) // st.tick_us
    st.amin_dt = to_fixed(cal.a_min_mps2 * cal.tick_period_s, q)
    st.reference_rank = 2 if cal.reference_rank == 2 else 1
    st.cutoff = to_fixed(cal.cutoff_speed_kmh / KMH_PER_MPS, q)
    st.band_lower = [to_fixed(b / KMH_PER_MPS, q) for b in cal.band_lower_kmh]
    st.threshold = [to_fixed(p / 100.0, q) for p in cal.creep_threshold_pct]
    st.n_bands = len(st.band_lower)
    st.safety_ticks = max(1, round(cal.safety_timer_s / cal.tick_period_s))
    st.jump_max = to_fixed(cal.wheel_accel_max_mps2 * cal.tick_period_s, q)
    st.zero_speed = to_fixed(cal.zero_speed_kmh / KMH_PER_MPS, q)
    st.zero_ticks = max(1, round(cal.zero_time_s / cal.tick_period_s))
    st.norec_ticks = max(1, round(cal.no_recovery_time_s / cal.tick_period_s))
    # A fresh latch is at least a tenth of a tick newer than the previous one.
    st.min_advance_us = max(1, st.tick_us // 10)
    st.debug = bool(debug)
    _init_adaptive(st, cal)
    reset(st)
    return st


def _init_adaptive(st: CoreState, cal: Calibration) -> None:
    """The adaptive logic's constants (computed whatever the mode) and its factors of 1."""
    q = float(Q16_ONE)
    dt = cal.tick_period_s
    st.mode = MODE_ADAPTIVE if cal.mode == "adaptive" else MODE_PAPER
    st.factor_band = to_fixed(cal.factor_band_pct / 100.0, float(WHEEL_FACTOR_ONE))
    st.band_margin = to_fixed(cal.factor_band_pct / 100.0, q)
    st.learned_margin = to_fixed(cal.learned_margin_pct / 100.0, q)
    st.learn_speed = to_fixed(cal.learn_speed_min_kmh / KMH_PER_MPS, q)
    st.learn_accel = to_fixed(cal.learn_accel_max_mps2 * dt * ACCEL_FILTER_GAIN, q)
    st.learn_settle = max(1, round(cal.learn_settle_s / dt))
    # First-order learning with a power-of-two gain: the nearest one to tc / dt.
    st.learn_shift = min(12, max(0, round(math.log2(max(1.0, cal.learn_time_constant_s / dt)))))
    st.learned_ticks = min(0xFFFF, max(1, round(cal.learned_after_s / dt)))
    st.amin_dt_ad = to_fixed(cal.a_min_mps2_adaptive * dt, q)
    st.amin_dt_mod = to_fixed(cal.a_min_modulating_mps2 * dt, q)
    st.full_dec_dt = to_fixed(cal.a_full_application_mps2 * dt, q)
    st.rest_dec_dt = to_fixed(cal.a_unbraked_max_mps2 * dt, q)
    st.target_init = to_fixed(cal.creep_target_init_pct / 100.0, q)
    st.target_min = to_fixed(cal.creep_target_min_pct / 100.0, q)
    st.target_max = to_fixed(cal.creep_target_max_pct / 100.0, q)
    st.target_rise = to_fixed(cal.target_rise_pct_per_s / 100.0 * dt, q)
    st.slide_dv = to_fixed(cal.slide_decel_mps2 * dt, q)
    st.reacc_dv = to_fixed(cal.reaccel_mps2 * dt, q)
    st.back_dv = to_fixed(cal.rail_back_accel_mps2 * dt, q)
    st.reapply_hold = cal.reapply_hold_ticks
    st.reapply_hold_near = cal.reapply_hold_near_ticks
    st.step_runaway = cal.step_runaway_ticks
    # A slow step the bus loses leaves the valves holding: the bogie is then out of fill
    # for the runaway's release pulse and the two ticks watching it, near_max, the lost
    # tick and the next spacing (near_max / 2): 1.5 near_max + 4 <= safety_ticks - 1.
    st.near_max = min(0xFF, max(st.reapply_hold_near, 2 * (st.safety_ticks - 5) // 3))
    st.reapply_gap = to_fixed(cal.reapply_gap_pct / 100.0, q)
    st.anticipate = cal.anticipate_release_ticks
    st.bogie_pitch = to_fixed(cal.bogie_pitch_m, q)
    st.follow_margin = to_fixed(cal.anticipate_follow_margin_m, q)
    st.tick_ms = max(1, round(cal.tick_period_s * 1000.0))
    st.step_pulse = cal.step_pulse_ms
    st.quick_pulse = cal.quick_pulse_ms
    st.break_pulse = cal.break_pulse_ms
    st.pulse_above = to_fixed(cal.pulse_above_pct / 100.0, q)
    _init_pressure_model(st, cal)
    j = 0
    while j < N_WHEELSETS:
        st.wheel_factor[j] = WHEEL_FACTOR_ONE
        j += 1
    st.factors_learned = 0
    st.factor_status = 0
    st.learn_ticks = 0


def _init_pressure_model(st: CoreState, cal: Calibration) -> None:
    """The cylinder-pressure model's tables (firmware.adaptive, "Cylinder pressure").

    For each bogie and each tabulated gauge pressure k * p_seg, the pressure change of
    one tick of fill (from a source at the full application through the NO valve) and
    of one tick of release (to the atmosphere through the NC valve), both by the ISO
    6358 law: a cylinder of volume V (L) behind a valve of sonic conductance C
    (dm^3/(s bar); the NO valve's for fill, the NC valve's for release) changes its
    absolute pressure at p_up * phi(p_down / p_up) / tau with tau = V / C (isothermal,
    at the standard reference temperature), phi = 1 while choked (ratio <= b),
    sqrt(1 - ((ratio - b) / (1 - b))^2) above.  Integrated over the tick in
    PRESS_SUBSTEPS Euler steps.
    """
    dt = cal.tick_period_s
    q = float(PRESS_ONE_BAR)
    b_crit = cal.valve_critical_ratio
    full = cal.cylinder_full_bar_g
    st.p_full = to_fixed(full, q)
    st.p_seg = max(1, st.p_full // PRESS_SEGS)
    st.p_end = st.p_full - st.p_seg // 2
    for b in range(N_BOGIES):
        tau_fill = cal.cylinder_volume_l[b] / cal.no_valve_conductance_dm3_s_bar
        tau_vent = cal.cylinder_volume_l[b] / cal.nc_valve_conductance_dm3_s_bar
        for k in range(PRESS_POINTS):
            p0 = k * st.p_seg / q
            i = b * PRESS_POINTS + k
            st.fill_step[i] = to_fixed(_tick_change(p0, full, tau_fill, dt, b_crit, True), q)
            st.vent_step[i] = to_fixed(_tick_change(p0, full, tau_vent, dt, b_crit, False), q)


def _iso_phi(ratio: float, b_crit: float) -> float:
    """ISO 6358 flow factor of a valve at downstream / upstream pressure ``ratio``."""
    if ratio <= b_crit:
        return 1.0
    x = (ratio - b_crit) / (1.0 - b_crit)
    return math.sqrt(max(0.0, 1.0 - x * x))


def _tick_change(
    p0_bar_g: float, full_bar_g: float, tau_s: float, dt_s: float, b_crit: float, fill: bool
) -> float:
    """|pressure change| (bar) of one tick of fill or release from p0_bar_g (gauge)."""
    p = p0_bar_g + P_ATM_BAR_A
    src = full_bar_g + P_ATM_BAR_A
    h = dt_s / PRESS_SUBSTEPS
    for _ in range(PRESS_SUBSTEPS):
        if fill:
            if p < src:
                p = min(src, p + src * _iso_phi(p / src, b_crit) * h / tau_s)
        elif p > P_ATM_BAR_A:
            p = max(P_ATM_BAR_A, p - p * _iso_phi(P_ATM_BAR_A / p, b_crit) * h / tau_s)
    return abs(p - (p0_bar_g + P_ATM_BAR_A))


def load_factors(state: CoreState, factors: object) -> int:
    """Load diameter factors (Q8.24 ints, as saved from ``CoreState.wheel_factor``) read
    from non-volatile memory; call after ``init``.  Returns 0, or FACTORS_REJECTED.

    Six ints each within 1 +- the calibrated band: they are taken and count as learned
    (learning goes on from them).  Anything else (wrong length, not a sequence, a
    non-int or out-of-band value): every factor is 1, not learned, and
    FACTORS_REJECTED is returned (and ``factor_status`` set).  Never raises.  In C:
    ``uint32_t load_factors(core_state_t *st, const int32_t *f, size_t n)``.
    """
    st = state
    ok = 1
    n = -1
    if factors.__class__ is list or factors.__class__ is tuple:
        n = len(factors)  # type: ignore[arg-type]
    if n != N_WHEELSETS:
        ok = 0
    else:
        lo = WHEEL_FACTOR_ONE - st.factor_band
        hi = WHEEL_FACTOR_ONE + st.factor_band
        j = 0
        while j < N_WHEELSETS:
            f = factors[j]  # type: ignore[index]
            if f.__class__ is not int or f < lo or f > hi:
                ok = 0
            j += 1
    j = 0
    while j < N_WHEELSETS:
        st.wheel_factor[j] = factors[j] if ok != 0 else WHEEL_FACTOR_ONE  # type: ignore[index]
        j += 1
    st.factors_learned = ok
    st.factor_status = 1 - ok
    st.learn_ticks = 0
    if ok != 0:
        return 0
    return FACTORS_REJECTED


def reset(state: CoreState) -> None:
    """Zero the changing state (``CoreVars``) in place, constants kept: the next step is
    a first tick."""
    st = state
    for j in range(N_WHEELSETS):
        st.seeded[j] = 0
        st.ready[j] = 0
        st.fresh[j] = 0
        st.age[j] = 0
        st.prev_count[j] = 0
        st.prev_sample[j] = 0
        st.since_edge[j] = 0
        st.since_known[j] = 0
        st.speed[j] = 0
    st.v_est = 0
    st.v_est_ready = 0
    st.tick = 0
    st.width_violations = 0
    standstill_reset(st)
    st.prev_faults = 0
    k = 0
    while k < N_FAULT_BITS:
        st.fault_count[k] = 0
        k += 1
    # Adaptive logic: the factors, factors_learned, factor_status and learn_ticks are
    # kept (they describe the wheels, not the run); the rest restarts.
    st.learn_run = 0
    st.accel_f = 0
    st.clean_run = 0
    st.probe_bogie = PROBE_UNDECIDED
    st.probe_run = 0
    j = 0
    while j < N_WHEELSETS:
        st.corr_speed[j] = 0
        st.wheel_dv[j] = 0
        j += 1
    b = 0
    while b < 3:
        st.mod_active[b] = 0
        st.step_count[b] = 0
        st.target[b] = st.target_init
        st.prev_mode[b] = 0
        st.p_est[b] = 0
        st.p_slip[b] = 0
        st.hold_len[b] = 0
        st.near_hold[b] = 0
        st.filled[b] = 0
        st.prevent[b] = 0
        st.since_release[b] = 0
        st.rising[b] = 0
        st.rail_back[b] = 0
        st.follow[b] = 0
        b += 1


def step(state: CoreState, inputs: CoreInputs, outputs: CoreOutputs) -> None:
    """One 100 ms tick: read ``inputs``, update ``state``, write ``outputs`` in place.

    The calibration's mode picks the logic: the paper's (here) or firmware.adaptive."""
    if state.mode == MODE_ADAPTIVE:
        step_adaptive(state, inputs, outputs)
        return
    st = state
    out = outputs
    viol_before = st.width_violations
    faults = start_tick(st, inputs, out, 0, 1 if st.reference_rank == 2 else 0, st.amin_dt)
    v_est = st.v_est
    unusable = (faults & WHEEL_INVALID_MASK) >> WHEEL_INVALID_SHIFT  # bit j: unusable or faulty
    ready = st.ready
    creep = out.creep

    bogie_state = out.bogie_state
    no_cmd = out.no_cmd
    nc_cmd = out.nc_cmd
    pulse_ms = out.pulse_ms
    if st.v_est_ready == 0:
        faults |= NOT_READY
        b = 0
        while b < 3:
            bogie_state[b] = BOGIE_FILL
            no_cmd[b] = 0
            nc_cmd[b] = 0
            pulse_ms[b] = 0
            b += 1
    else:
        thr = threshold_q16(st.band_lower, st.threshold, st.n_bands, v_est)
        active = 1
        if v_est < st.cutoff:
            active = 0
        b = 0
        while b < 3:
            a = 2 * b
            found = check_recovery(st, b, creep[a], creep[a + 1], thr, active)
            faults |= found
            unusable |= (found & WHEEL_FAULTY_MASK) >> WHEEL_FAULTY_SHIFT
            mode = bogie_decision(creep[a], ready[a], creep[a + 1], ready[a + 1], thr, active)
            bad = 1 if unusable & (3 << a) else 0
            if active != 0 and bogie_guard(st, b, mode, bad, 1 if mode >= BOGIE_HOLD else 0):
                mode = BOGIE_OFF
            faults |= bogie_faults(st, b)
            bogie_state[b] = mode
            no_cmd[b] = 1 if mode >= BOGIE_HOLD else 0
            nc_cmd[b] = 1 if mode == BOGIE_RELEASE else 0
            pulse_ms[b] = 0
            b += 1

    finish(st, out, faults, v_est, viol_before, st.amin_dt)
