"""Fault and status codes of the controller core: bit values of ``CoreOutputs.faults``.

``faults`` is a uint32 bit field describing *this tick* (it is rebuilt on every step).
The core never raises; every abnormal input ends up here.  Bits 0..15 are what the
WspStatus frame carries (its ``Faults`` signal is 16 bits); bits 16..31 say which
wheelset or bogie a latched safety fault concerns (CoreOutputs and the firmware's
statistics only).  ``CoreState.fault_count[bit]`` counts, per bit, the ticks on which
the bit went from clear to set (uint16, saturating): a counter per fault code.

Bits 0..7 and 14..15: summary conditions.  Bits 8..13: which wheelset's reading was
unusable this tick (invalid, stale or judged faulty).

Safety reactions (firmware.safety):
- a wheelset whose reading is unusable on a tick is left out of v_est, and its bogie's
  WSP is passive on that tick (state OFF, valves de-energised: brakes applied); in the
  adaptive logic a modulating bogie whose reading is only missing (not judged faulty,
  its last speed still held, at most ``max_gap_ticks``) holds instead, and fills one
  tick once it has been out of fill for a third of the safety time (firmware.adaptive);
- a wheelset judged faulty (WHEEL_STALE, WHEEL_JUMP, WHEEL_ZERO, WHEEL_NO_RECOVERY)
  stays so (latched) until standstill, i.e. until v_est, measured on a wheelset still
  trusted, is below the cut-off.  The brake release is not visible to the core from
  encoders alone, so standstill is its only reset;
- a bogie whose valve pair has been out of fill for the safety time is inhibited
  (SAFETY_TIMER, BOGIE_INHIBITED_b): valves de-energised until standstill.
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

WHEEL_STALE = 1 << 7
"""A wheelset's reading was delivered as valid but its sample time had not advanced
by at least a tenth of a tick (``CoreState.min_advance_us``) since the previous usable
one (a stuck input stage or a replayed frame).  The wheelset is judged faulty (latched,
see WHEEL_FAULTY_0)."""

WHEEL_INVALID_SHIFT = 8
WHEEL_INVALID_0 = 1 << WHEEL_INVALID_SHIFT
"""Bits 8..13: ``WHEEL_INVALID_0 << j`` set when wheelset j's reading was unusable."""

WHEEL_INVALID_MASK = 0x3F << WHEEL_INVALID_SHIFT

WHEEL_IMPLAUSIBLE = 1 << 14
"""At least one wheelset is judged faulty (latched until standstill): stale, a speed
jump beyond ``wheel_accel_max_mps2``, reading zero while the wagon moves for longer
than ``zero_time_s``, or a slide that venting its bogie did not end while its partner
rolled (``no_recovery_time_s``).  It is left out of v_est and its bogie is passive."""

SAFETY_TIMER = 1 << 15
"""At least one bogie is inhibited by the safety timer: its valve pair was out of fill
for ``safety_timer_s`` without a break.  Valves de-energised until standstill."""

WHEEL_FAULTY_SHIFT = 16
WHEEL_FAULTY_0 = 1 << WHEEL_FAULTY_SHIFT
"""Bits 16..21: ``WHEEL_FAULTY_0 << j`` while wheelset j is judged faulty (latched)."""
WHEEL_FAULTY_MASK = 0x3F << WHEEL_FAULTY_SHIFT

BOGIE_INHIBITED_SHIFT = 22
BOGIE_INHIBITED_0 = 1 << BOGIE_INHIBITED_SHIFT
"""Bits 22..24: ``BOGIE_INHIBITED_0 << b`` while bogie b is inhibited by the safety timer."""
BOGIE_INHIBITED_MASK = 0x7 << BOGIE_INHIBITED_SHIFT

FACTORS_REJECTED = 1 << 25
"""Status (``core.load_factors``'s return value, and every tick's faults until a factor
is learned): the diameter factors handed to load_factors had the wrong length, a
value that is not an int, or one outside the calibrated band; all six were set to 1."""

FACTORS_UNLEARNED = 1 << 26
"""Status, adaptive logic: the diameter factors are not learned yet (no valid
load_factors, and less than ``learned_after_s`` of learning since init). Wear within
the band is then allowed for in the slide decisions (firmware.adaptive)."""

FACTOR_OUT_OF_BAND = 1 << 27
"""Cause, adaptive logic: on a learning tick a wheelset's speed ratio asked for a
factor outside the calibrated band: its factor stays clamped at the band's edge (a
wheel worn beyond the band, or an encoder reading wrong)."""

WHEEL_JUMP = 1 << 28
"""Cause: on this tick a wheelset's measured speed changed by more than
``wheel_accel_max_mps2`` times the tick period since the previous tick."""

WHEEL_ZERO = 1 << 29
"""Cause: on this tick a wheelset had read (near) zero speed while v_est was above the
cut-off for longer than ``zero_time_s`` (longer than a slide under WSP can last)."""

WHEEL_NO_RECOVERY = 1 << 30
"""Cause: on this tick a wheelset of a bogie that was out of fill had shown creep above
the threshold for longer than ``no_recovery_time_s`` while the other wheelset of the
same bogie (same cylinder pressure) rolled: releasing did not bring it back, so the
slide it shows is its encoder's (a radius read too large), not the rail's."""

STATUS_MASK = 0xFFFF
"""The bits the WspStatus frame carries."""

N_FAULT_BITS = 32

NAMES = {
    NOT_READY: "NOT_READY",
    INPUT_INVALID: "INPUT_INVALID",
    INPUT_RANGE: "INPUT_RANGE",
    WHEEL_RESEEDED: "WHEEL_RESEEDED",
    NO_VALID_WHEEL: "NO_VALID_WHEEL",
    SATURATED: "SATURATED",
    WIDTH_VIOLATION: "WIDTH_VIOLATION",
    WHEEL_STALE: "WHEEL_STALE",
    WHEEL_IMPLAUSIBLE: "WHEEL_IMPLAUSIBLE",
    SAFETY_TIMER: "SAFETY_TIMER",
    WHEEL_JUMP: "WHEEL_JUMP",
    WHEEL_ZERO: "WHEEL_ZERO",
    WHEEL_NO_RECOVERY: "WHEEL_NO_RECOVERY",
    FACTORS_REJECTED: "FACTORS_REJECTED",
    FACTORS_UNLEARNED: "FACTORS_UNLEARNED",
    FACTOR_OUT_OF_BAND: "FACTOR_OUT_OF_BAND",
}
"""Summary bit -> name (for logs; not used by step)."""


def describe(faults: int) -> list[str]:
    """Names of the set bits, wheelsets as WHEEL_INVALID_1..6 (1-based, as people count).

    Latched per-wheelset faults are WHEEL_FAULTY_1..6, inhibited bogies
    BOGIE_INHIBITED_1..3.  Unknown bits are listed as BIT_n.  For logs and tests, never
    called by step.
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
        elif WHEEL_FAULTY_SHIFT <= bit < WHEEL_FAULTY_SHIFT + 6:
            out.append(f"WHEEL_FAULTY_{bit - WHEEL_FAULTY_SHIFT + 1}")
        elif BOGIE_INHIBITED_SHIFT <= bit < BOGIE_INHIBITED_SHIFT + 3:
            out.append(f"BOGIE_INHIBITED_{bit - BOGIE_INHIBITED_SHIFT + 1}")
        else:
            out.append(f"BIT_{bit}")
    return out
