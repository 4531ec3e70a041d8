"""Wheelset peripheral speed from encoder readings (edge-to-edge timing), integers only.

Per wheelset j and tick, with dc = new pulses since the last usable reading:

- dc > 0: speed = dc * (2 pi R / ppr) / T, where T is the time from the latest edge
  before the previous usable sample to the latest edge of this sample.  T is built from
  the core's own count ``since_edge`` (previous latest edge -> previous sample, kept
  across ticks, saturating) plus ``edge - prev_sample`` (20-bit difference, < 1.05 s).
  So T stays right however long the wheel stood still, although the 20-bit clock wraps
  every 1.048576 s.
- dc == 0 (a locked or very slow wheel): no new edge, so the wheel has turned less than
  one pulse pitch since its latest edge: speed <= pitch / since_edge.  The speed is
  min(previous speed, that bound): it falls toward zero as 1/t, it is never held.

Stale readings.  A reading delivered as valid whose sample time has advanced by less
than ``min_advance_us`` (a tenth of a tick) since the previous usable one is the same
latch again (a stuck input stage, a replayed frame): WHEEL_STALE, dropped like an
invalid one, and the core judges the wheelset faulty (firmware.safety).  An upper bound
is not tested: a late tick legitimately sees an older interval, and the 20-bit clock
cannot tell a sample from the past from a long interval anyway.  The caller must call
``step`` at least once a second, or a gap is ambiguous (the board's timer does; in
lockstep the plant's Sync does).

Seeding.  The first usable reading after reset (or after a gap of more than
``max_gap_ticks`` unusable ticks) only stores the counters.  Its ``sample - edge``
(modulo 2**20) is the true time since the latest edge only if that edge is less than
1.05 s old, which one reading cannot tell; so it is kept as a lower bound
(``since_known = 0``):
- while no new edge arrives, pitch / since_edge is still a true upper bound of the
  speed: the wheelset is ``ready`` (its creep, a lower bound, may ask for release) but
  not ``fresh`` (a bound that may be too high must not raise v_est);
- the first reading with new edges makes ``since_edge`` exact but its interval is not
  known either: no speed that tick.  From the next usable reading on, speeds are
  measured.  A rolling wheelset therefore has its first speed on the third tick after
  reset (ticks 0 and 1 are NOT_READY), one tick later than a naive edge-to-edge count
  that would trust the seed and could read a phantom speed after a standstill.

What it cannot do: it cannot tell direction (the encoder has none), cannot see more
than 4095 pulses between two usable readings, and does not correct tooth-spacing errors
or clock drift between encoders (ppm-level speed error).
"""

from __future__ import annotations

from firmware.faults import (
    INPUT_INVALID,
    INPUT_RANGE,
    SATURATED,
    WHEEL_INVALID_0,
    WHEEL_RESEEDED,
    WHEEL_STALE,
)
from firmware.fixed import (
    CLOCK_MASK,
    COUNT_MASK,
    I32_MAX,
    delta_clock,
    sat32,
    violations_i32,
    violations_i64,
)
from firmware.state import CoreState

AGE_MAX = 255  # uint8 saturation of CoreState.age


def drop_reading(st: CoreState, j: int) -> int:
    """Wheelset j had no usable reading: age it, forget it after max_gap_ticks.

    The held speed stays ``ready`` (used for creep, not for v_est) while the next reading
    can still be differenced; after that the wheelset is un-seeded (speed 0, not ready).
    Returns the fault bits for this wheelset.
    """
    a = st.age[j]
    if a < AGE_MAX:
        a += 1
        st.age[j] = a
    st.fresh[j] = 0
    if a > st.max_gap_ticks:
        st.seeded[j] = 0
        st.ready[j] = 0
        st.speed[j] = 0
    return INPUT_INVALID | (WHEEL_INVALID_0 << j)


def update_wheel(st: CoreState, j: int, count: int, edge: int, sample: int, valid: int) -> int:
    """Fold one reading of wheelset j into ``st``; return this wheelset's fault bits.

    Writes st.speed[j] (Q16.16 m/s), st.ready[j], st.fresh[j] and the stored reading.
    Never raises for int (or other) field values: out-of-width values are faults.
    """
    if valid != 1:
        return drop_reading(st, j)
    if (
        count.__class__ is not int
        or edge.__class__ is not int
        or sample.__class__ is not int
        or count < 0
        or count > COUNT_MASK
        or edge < 0
        or edge > CLOCK_MASK
        or sample < 0
        or sample > CLOCK_MASK
    ):
        return drop_reading(st, j) | INPUT_RANGE

    if st.seeded[j] == 0:
        # First usable reading (after reset or a long gap): store it, no speed yet.
        faults = 0
        if st.age[j] > st.max_gap_ticks:
            faults = WHEEL_RESEEDED
        st.seeded[j] = 1
        st.ready[j] = 0
        st.fresh[j] = 0
        st.age[j] = 0
        st.speed[j] = 0
        st.prev_count[j] = count
        st.prev_sample[j] = sample
        st.since_edge[j] = delta_clock(sample, edge)  # a lower bound, see module doc
        st.since_known[j] = 0
        return faults

    # fixed.delta_count / fixed.delta_clock, written out: this is the hot path.
    prev_sample = st.prev_sample[j]
    dc = (count - st.prev_count[j]) & COUNT_MASK  # pulses, 0..4095
    ds = (sample - prev_sample) & CLOCK_MASK  # us, previous sample -> this sample
    if ds < st.min_advance_us:
        # Stale: the same latch again (a stuck input stage, a replayed frame).
        return drop_reading(st, j) | WHEEL_STALE
    since_prev = st.since_edge[j]  # int32 us, previous latest edge -> previous sample
    k = st.k_pulse[j]  # int64
    faults = 0
    ready = 1
    fresh = 1
    if dc == 0:
        since = sat32(since_prev + ds)  # int64 sum -> int32 saturating
        if since < 1:
            since = 1
        bound = k // since  # int64 / int32, both > 0: C truncation
        if bound > I32_MAX:
            bound = I32_MAX
        v = bound
        if st.since_known[j] == 0:
            fresh = 0  # an upper bound that may be too high: creep only, not v_est
        elif st.ready[j] != 0 and st.speed[j] < bound:
            v = st.speed[j]
        prod = k
        dt = since
    else:
        de = (edge - prev_sample) & CLOCK_MASK  # us, previous sample -> latest edge
        if de > ds:
            # New pulses whose latest edge is after this sample: contradictory reading.
            return drop_reading(st, j) | INPUT_RANGE
        dt = sat32(since_prev + de)  # us, edge to edge
        if dt < 1:
            dt = 1
        prod = dc * k  # int64: < 4096 * 4.2e11
        if st.since_known[j] == 0:
            v = 0  # the interval started at an edge of unknown age: no speed yet
            ready = 0
            fresh = 0
            st.since_known[j] = 1
        else:
            v = prod // dt  # both >= 0: C truncation
            if v > I32_MAX:
                v = I32_MAX
                faults = SATURATED
        since = ds - de  # us, latest edge -> this sample, 0..2**20-1

    if st.debug:
        st.width_violations += (
            violations_i64(prod) + violations_i32(dt) + violations_i32(since) + violations_i32(v)
        )
    st.speed[j] = v
    st.since_edge[j] = since
    st.prev_count[j] = count
    st.prev_sample[j] = sample
    st.age[j] = 0
    st.ready[j] = ready
    st.fresh[j] = fresh
    return faults
