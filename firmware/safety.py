"""Input plausibility per wheelset and the bogie safety timer, integers only.

A WSP lowers brake cylinder pressure on purpose, so a fault that keeps it doing so
turns it into a brake-release device (EN 15595's watchdog / safety timer, diagnostics
and degraded modes).  Called by ``firmware.core.step``; pure and allocation-free.

Per wheelset j, on every tick (``check_wheel``), a wheelset is judged faulty (latched in
``CoreState.faulty`` until standstill) when
- its reading was stale (firmware.wheel_speed: WHEEL_STALE), or
- its measured speed fell since the previous tick's measured speed by more than
  ``jump_max`` (wheel_accel_max_mps2 * tick): WHEEL_JUMP.  The brake cannot stop a
  wheelset faster than its torque allows; a dead encoder at speed reads a speed falling
  as 1/t (firmware.wheel_speed), e.g. 27.8 -> 0.29 m/s in one tick.  Rises are not
  tested: adhesion can spin a released wheel up faster than the brake can stop it, and
  the first edge-to-edge speed after a lock is an average over the lock (too low), so the
  next one legitimately jumps up;
- it read below ``zero_speed`` with v_est at or above the cut-off, while its bogie was
  actively controlled, for more than ``zero_ticks`` ticks: WHEEL_ZERO (a dead encoder
  at a speed too low for the jump test; a locked wheel that release does not free).
A reading that is merely missing or fails its checks on one tick (valid != 1) is not
latched: the wheelset is left out on that tick only.

Per bogie b (``bogie_guard``): the bogie is passive (OFF, valves de-energised) on a tick
when one of its wheelsets is unusable or faulty; its valve pair may be out of fill for
at most ``safety_ticks`` consecutive ticks, then the bogie is inhibited until standstill.

Standstill (``standstill_reset``): v_est below the cut-off on a tick where at least one
trusted wheelset was measured.  It clears the latches.  Brake release would be the other
natural reset, but it is not visible to the core from encoders alone.

Per bogie, while its valve pair is out of fill (``check_recovery``): a wheelset whose
creep stays above the threshold for more than ``norec_ticks`` while the other wheelset of
the bogie (same cylinder pressure) rolls is judged faulty: WHEEL_NO_RECOVERY. Venting
frees a real slide within tenths of a second; one that goes on beside a rolling partner
is an encoder reading slow (a radius read too large).

What it cannot do: a wheelset that reads plausibly but wrongly in a way its partner
shares (both encoders of a bogie reading slow), or a reading stuck at a constant speed
with fresh sample times, passes every test here; the safety timer bounds the damage
then. One encoder reading fast is not detected either, but with ``reference_rank`` 2
(firmware.core, eq 15) it cannot raise v_est, so it does no harm.
"""

from __future__ import annotations

from firmware.faults import (
    BOGIE_INHIBITED_0,
    SAFETY_TIMER,
    WHEEL_FAULTY_0,
    WHEEL_IMPLAUSIBLE,
    WHEEL_INVALID_0,
    WHEEL_JUMP,
    WHEEL_NO_RECOVERY,
    WHEEL_STALE,
    WHEEL_ZERO,
)
from firmware.state import CoreState

RUN_MAX = 0xFFFF  # uint16 saturation of zero_run / norec_run / out_run


def check_wheel(
    st: CoreState, j: int, bits: int, prev_speed: int, prev_fresh: int, moving: int
) -> int:
    """Plausibility of wheelset j after its reading was folded in; returns fault bits.

    ``bits``: what update_wheel returned for j this tick; ``prev_speed`` /
    ``prev_fresh``: its speed and freshness before this tick; ``moving``: previous v_est
    at or above the cut-off.  Sets st.faulty[j] (latched).
    """
    faults = 0
    if bits & WHEEL_STALE:
        st.faulty[j] = 1
    usable = 1
    if bits & (WHEEL_INVALID_0 << j):
        usable = 0
    if usable != 0 and st.fresh[j] != 0 and prev_fresh != 0:
        if prev_speed - st.speed[j] > st.jump_max:
            st.faulty[j] = 1
            faults |= WHEEL_JUMP
    b = j >> 1
    if usable != 0 and st.ready[j] != 0 and moving != 0 and st.passive[b] == 0:
        if st.speed[j] < st.zero_speed:
            if _count(st.zero_run, j) > st.zero_ticks:
                if st.faulty[j] == 0:
                    faults |= WHEEL_ZERO
                st.faulty[j] = 1
        else:
            st.zero_run[j] = 0
    elif usable != 0:
        st.zero_run[j] = 0
    if st.faulty[j] != 0:
        faults |= WHEEL_IMPLAUSIBLE | (WHEEL_FAULTY_0 << j) | (WHEEL_INVALID_0 << j)
    return faults


def check_recovery(st: CoreState, b: int, creep_a: int, creep_b: int, thr: int, active: int) -> int:
    """Bogie b (wheelsets 2b, 2b+1; ``creep_a``, ``creep_b``, ``thr`` Q16): while it was
    out of fill on the previous tick and the WSP is ``active``, a wheelset whose creep
    stays above ``thr`` for more than ``norec_ticks`` ticks while the other one's is at
    most thr / 4 did not recover when its cylinder was vented, though its partner on the
    same pressure rolls. Its encoder is then judged faulty (latched). Otherwise, or with
    either wheelset not ready or already faulty, the runs restart. Returns the fault
    bits found on this tick (0 if none)."""
    a = 2 * b
    if (
        active == 0
        or st.out_run[b] == 0
        or st.ready[a] == 0
        or st.ready[a + 1] == 0
        or st.faulty[a] != 0
        or st.faulty[a + 1] != 0
    ):
        st.norec_run[a] = 0
        st.norec_run[a + 1] = 0
        return 0
    return _no_recovery(st, a, creep_a, creep_b, thr) | _no_recovery(
        st, a + 1, creep_b, creep_a, thr
    )


def _no_recovery(st: CoreState, j: int, mine: int, partner: int, thr: int) -> int:
    """One wheelset of check_recovery: count, and judge it faulty past norec_ticks."""
    if mine <= thr or partner > thr >> 2:
        st.norec_run[j] = 0
        return 0
    if _count(st.norec_run, j) <= st.norec_ticks:
        return 0
    st.faulty[j] = 1
    return WHEEL_NO_RECOVERY | WHEEL_IMPLAUSIBLE | (WHEEL_FAULTY_0 << j) | (WHEEL_INVALID_0 << j)


def _count(runs: list[int], i: int) -> int:
    """runs[i] + 1, saturating at RUN_MAX (uint16), stored back; returns the new value."""
    r = runs[i]
    if r < RUN_MAX:
        r += 1
        runs[i] = r
    return r


def bogie_guard(st: CoreState, b: int, mode: int, unusable: int, out_of_fill: int) -> int:
    """Apply passivity and the safety timer to bogie b's decided mode.

    ``mode``: the slide logic's decision; ``unusable``: 1 if a wheelset of the bogie is
    unusable or faulty this tick; ``out_of_fill``: 1 if ``mode`` energises a valve.
    Returns 1 if the bogie must be OFF (valves de-energised) this tick, else 0.
    Updates st.out_run[b], st.inhibited[b], st.passive[b].
    """
    off = 0
    if st.inhibited[b] != 0 or unusable != 0:
        off = 1
    elif out_of_fill != 0:
        if _count(st.out_run, b) > st.safety_ticks:
            st.inhibited[b] = 1
            off = 1
    if off != 0 or out_of_fill == 0:
        st.out_run[b] = 0
    st.passive[b] = off
    return off


def bogie_faults(st: CoreState, b: int) -> int:
    """Fault bits of bogie b's safety state this tick."""
    if st.inhibited[b] != 0:
        return SAFETY_TIMER | (BOGIE_INHIBITED_0 << b)
    return 0


def standstill_reset(st: CoreState) -> None:
    """Standstill seen on a trusted wheelset: clear the latches and the runs."""
    j = 0
    while j < 6:
        st.faulty[j] = 0
        st.zero_run[j] = 0
        st.norec_run[j] = 0
        j += 1
    b = 0
    while b < 3:
        st.inhibited[b] = 0
        st.out_run[b] = 0
        st.passive[b] = 0
        b += 1
