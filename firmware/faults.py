"""Fault and status codes of the controller core: bit values of ``CoreOutputs.faults``.

``faults`` is a uint32 bit field describing *this tick* (it is rebuilt on every step,
not latched: latching, counting and safety reactions belong to the safety issue, which
owns bits 16..31).  The core never raises; every abnormal input ends up here.

Bits 0..7: summary conditions.  Bits 8..13: which wheelset's reading was unusable.
"""

from __future__ import annotations

NOT_READY = 1 << 0
"""No vehicle speed estimate yet (first tick after reset, or no wheelset has produced
a speed since reset).  All bogies are commanded FILL (brakes applied)."""

INPUT_INVALID = 1 << 1
"""At least one wheelset's reading was unusable this tick (valid != 1, or see
INPUT_RANGE).  That wheelset is left out of v_est and its speed is not updated (its
last speed is held for at most ``CoreState.max_gap_ticks`` ticks, then dropped)."""

INPUT_RANGE = 1 << 2
"""A reading had valid == 1 but a field outside its declared width (count not in
0..4095, a time not in 0..2**20-1, not an int) or was self-contradictory (new pulses
with a latest edge before the previous sample).  Treated as INPUT_INVALID."""

WHEEL_RESEEDED = 1 << 3
"""A wheelset's readings came back after a gap longer than the 20-bit clock can span
(more than ``max_gap_ticks`` ticks): its counters were re-seeded, no speed this tick."""

NO_VALID_WHEEL = 1 << 4
"""v_est exists but no wheelset gave a usable speed this tick: v_est was extrapolated
along the a_min slope (eq 16, second branch)."""

SATURATED = 1 << 5
"""A computed value hit its int32 limit and was saturated (impossible for physical
inputs: e.g. many pulses within a microsecond)."""

WIDTH_VIOLATION = 1 << 6
"""Debug mode only: an intermediate did not fit its declared C width this tick (see
``CoreState.width_violations`` for the running count).  Always 0 with debug off."""

WHEEL_INVALID_SHIFT = 8
WHEEL_INVALID_0 = 1 << WHEEL_INVALID_SHIFT
"""Bits 8..13: ``WHEEL_INVALID_0 << j`` set when wheelset j's reading was unusable."""

WHEEL_INVALID_MASK = 0x3F << WHEEL_INVALID_SHIFT

NAMES = {
    NOT_READY: "NOT_READY",
    INPUT_INVALID: "INPUT_INVALID",
    INPUT_RANGE: "INPUT_RANGE",
    WHEEL_RESEEDED: "WHEEL_RESEEDED",
    NO_VALID_WHEEL: "NO_VALID_WHEEL",
    SATURATED: "SATURATED",
    WIDTH_VIOLATION: "WIDTH_VIOLATION",
}
"""Summary bit -> name (for logs; not used by step)."""


def describe(faults: int) -> list[str]:
    """Names of the set bits, wheelsets as WHEEL_INVALID_1..6 (1-based, as people count).

    Unknown bits are listed as BIT_n.  For logs and tests, never called by step.
    """
    out: list[str] = []
    for bit in range(32):
        v = 1 << bit
        if not faults & v:
            continue
        if v in NAMES:
            out.append(NAMES[v])
        elif WHEEL_INVALID_SHIFT <= bit < WHEEL_INVALID_SHIFT + 6:
            out.append(f"WHEEL_INVALID_{bit - WHEEL_INVALID_SHIFT + 1}")
        else:
            out.append(f"BIT_{bit}")
    return out
