"""The start of a tick, shared by both logics: the tick counter, the wheel speeds and
their plausibility, the reference speed v_max of eq (15), v_est by eq (16)-(17), the
standstill reset of the safety latches, and the speeds and creeps out.  Pure,
integer-only, allocation-free; never raises.

The logics differ here only in three parameters (firmware.core for the paper's,
firmware.adaptive for the adaptive one):

- ``correct``: 0 ranks and reports the measured speeds (``speed``); 1 first multiplies
  each by its diameter factor into ``corr_speed`` (Q16.16, saturated at int32) and
  writes ``wheel_dv`` (its change since the last tick, 0 unless the wheelset was
  measured and trusted on both), then ranks and reports those;
- ``rank2``: 1 takes the second fastest trusted wheelset measured this tick as v_max
  (the fastest when only one was measured), 0 the fastest;
- ``amin_dt``: the deceleration bound of eq (16) for this tick (Q16.16 m/s per tick).

What it writes: ``tick``, the wheel state of firmware.wheel_speed and firmware.safety's
plausibility latches, ``v_est`` / ``v_est_ready`` (``v_est`` 0 until the first
estimate), with ``correct`` also ``corr_speed`` / ``wheel_dv``, and ``out.tick``,
``out.wheel_speed``, ``out.creep``.  It returns the fault bits found so far (the
wheelsets' bits and NO_VALID_WHEEL); bit ``WHEEL_INVALID_0 << j`` of them is set exactly
when wheelset j was unusable or judged faulty, and was then left out of v_max.
"""

from __future__ import annotations

from firmware.estimator import estimate, extrapolate
from firmware.faults import NO_VALID_WHEEL, WHEEL_INVALID_0
from firmware.fixed import I32_MAX, U16_MASK, WHEEL_FACTOR_SHIFT, violations_i32, violations_i64
from firmware.safety import check_wheel, standstill_reset
from firmware.slide_logic import creep_q16
from firmware.state import N_WHEELSETS, CoreInputs, CoreOutputs, CoreState
from firmware.wheel_speed import update_wheel


def start_tick(
    st: CoreState, inputs: CoreInputs, out: CoreOutputs, correct: int, rank2: int, amin_dt: int
) -> int:
    """The start of a tick, either logic (module doc); returns its fault bits so far."""
    counts = inputs.pulse_count
    edges = inputs.edge_time_us
    samples = inputs.sample_time_us
    valids = inputs.valid
    speed = st.speed
    fresh = st.fresh
    corr = st.corr_speed
    factor = st.wheel_factor
    dvs = st.wheel_dv
    debug = st.debug
    src = corr if correct != 0 else speed  # the speeds ranked and reported

    tick = st.tick
    out.tick = tick
    st.tick = (tick + 1) & U16_MASK

    faults = 0  # uint32
    v_max = -1  # int32 Q16.16, fastest trusted speed measured this tick
    v_2nd = -1  # int32 Q16.16, second fastest
    prev_v = st.v_est
    prev_ready = st.v_est_ready
    cutoff = st.cutoff
    moving = 1 if prev_ready != 0 and prev_v >= cutoff else 0
    invalid = WHEEL_INVALID_0  # WHEEL_INVALID_0 << j
    j = 0
    while j < N_WHEELSETS:
        prev_speed = speed[j]
        prev_fresh = fresh[j]
        bits = update_wheel(st, j, counts[j], edges[j], samples[j], valids[j])
        bits |= check_wheel(st, j, bits, prev_speed, prev_fresh, moving)
        faults |= bits
        trusted = 0 if bits & invalid else fresh[j]  # measured and trusted this tick
        c = speed[j]  # int32 Q16.16
        if correct != 0:
            f = factor[j]
            prod = c * f  # int64 < 2**31 * 2**25
            c = prod >> WHEEL_FACTOR_SHIFT  # prod >= 0: the C division's truncation
            if c > I32_MAX:
                c = I32_MAX
            dvs[j] = c - corr[j] if trusted != 0 and prev_fresh != 0 else 0
            corr[j] = c
            if debug:
                st.width_violations += violations_i64(prod) + violations_i32(f)
        if trusted != 0:
            if c > v_max:
                v_2nd = v_max
                v_max = c
            elif c > v_2nd:
                v_2nd = c
        invalid <<= 1
        j += 1
    if rank2 != 0 and v_2nd >= 0:
        v_max = v_2nd

    # Eq (16)-(17).
    if v_max >= 0:
        v_est = estimate(v_max, prev_v, prev_ready, amin_dt)
        st.v_est = v_est
        st.v_est_ready = 1
        if v_est < cutoff:
            # Standstill seen on a trusted wheelset: the safety latches clear (the WSP
            # is off below the cut-off, so this tick's decisions do not depend on them).
            standstill_reset(st)
    elif prev_ready != 0:
        v_est = extrapolate(prev_v, amin_dt)
        st.v_est = v_est
        faults |= NO_VALID_WHEEL
    else:
        v_est = 0
        st.v_est = 0

    ready = st.ready
    creep = out.creep
    wheel_speed = out.wheel_speed
    j = 0
    while j < N_WHEELSETS:
        s = src[j]
        wheel_speed[j] = s
        creep[j] = creep_q16(v_est, s) if ready[j] != 0 else 0
        j += 1
    return faults
