"""Fixed-point formats, units and integer helpers of the controller core (the one place).

Every number that `firmware.core.step` handles is a Python ``int`` standing for one C
integer type.  This module declares those types, their scaling, range, resolution and
worst-case rounding error, and the helpers that keep Python ints inside C widths.
Floats appear here only in the ``to_fixed`` conversion (used by ``init``) and in the
error-bound constants the tests use; ``step`` never sees a float.

C port rules (so the port is a transliteration):
- ``a // b`` is used only where both operands are non-negative; there floor division
  equals C's truncating ``/``.  Where a sign can be negative, ``div_trunc`` is used.
- No right shift of a negative value, no left shift of a signed value (multiply by
  ``Q16_ONE`` instead): both are implementation-defined or undefined in C.
- ``x & COUNT_MASK`` / ``x & CLOCK_MASK`` of a difference is C's unsigned wrap-around
  subtraction ``(uint32_t)(a - b) & MASK``.
- ``sat32`` is the saturating narrowing of an int64 intermediate to int32.

Formats (name: C type, scaling, range, resolution, rounding error)
------------------------------------------------------------------
SPEED (wheel speed, v_est): int32, Q16.16 m/s (value = q / 65536 m/s).
    Range [-32768, 32768 - 2**-16] m/s (speeds are never negative here; 40 m/s uses
    0.12 % of it).  Resolution 2**-16 m/s = 15.26 um/s = 5.5e-5 km/h.
    A measured wheel speed is ``(dc * K) // dt_us`` with ``K`` rounded to the nearest
    integer: error against the exact quotient of the same readings is
    ``(-(1 + 0.5 * dc / dt_us), 0.5 * dc / dt_us]`` LSB, i.e. below ``SPEED_ERROR_LSB``
    (2 LSB = 3.05e-5 m/s) for any pulse rate up to 2 pulses per microsecond.
CREEP: int32, Q16 (1.0 = 65536).  Range [-32768, 32768) (saturating; creep of a real
    wheel lies in [0, 1]).  Resolution 2**-16 = 1.53e-5 = 0.0015 % creep.  Truncated
    division: arithmetic error below 1 LSB; see ``creep_error_bound`` for the error
    propagated from the speeds.
THRESHOLD (Table 2 creep references): int32 Q16, rounded to nearest: error <= 0.5 LSB
    (e.g. 1 % -> 655, exact 655.36).
ACCEL_DT (a_min * tick period): int32 Q16.16 m/s per tick, rounded to nearest: error
    <= 0.5 LSB per tick (-0.15 m/s -> -9830, exact -9830.4).  While v_est follows the
    a_min slope this error adds up tick after tick (see ``firmware.estimator``).
SPEED LIMITS (band edges, cut-off): int32 Q16.16 m/s, rounded to nearest: <= 0.5 LSB.
TIME: durations in int32 microseconds, saturating at I32_MAX (2147 s = 35.8 min);
    resolution 1 us, exact.  Raw encoder times are uint32 holding 20 bits (CLOCK_MASK),
    wrapping every 2**20 us = 1.048576 s.
COUNT: raw pulse counts are uint16 holding 12 bits (COUNT_MASK), wrapping at 4096.
WHEEL_FACTOR (learned diameter correction, ``CoreVars.wheel_factor``): int32, Q8.24
    (WHEEL_FACTOR_ONE = 2**24 = 1.0): a wheelset's true rolling radius over its
    calibrated one, so corrected speed = speed * factor // WHEEL_FACTOR_ONE (int64
    product < 2**31 * 2**25 = 2**56).  Range held to 1 +- the calibrated band (at most
    10 %, firmware.calibration), i.e. [15099494, 18454938].  Resolution 2**-24 = 6e-8;
    the first-order learning truncates toward its target, leaving at most 2**shift - 1
    LSB (shift <= 12: 2.4e-4 %) short of it.
ACCEL (per-tick speed change, firmware.adaptive): int32 Q16.16 m/s per tick;
    ``accel_f`` holds it filtered, times ACCEL_FILTER_GAIN (int32: |a| < 2**27 LSB).
PRESSURE (the adaptive logic's cylinder-pressure estimate, ``CoreVars.p_est``): int32,
    Q16 bar gauge (65536 = 1 bar).  Range [0, 10 bar] = [0, 655360] (the calibration
    bounds the full pressure to 10 bar); resolution 2**-16 bar = 0.15 Pa.  The per-tick
    fill and vent steps are tabulated by ``init`` at PRESS_SEGS + 1 evenly spaced
    pressures (rounded to nearest, <= 0.5 LSB) and interpolated linearly with truncating
    division (< 1 LSB more); a product step difference x offset is < 2**20 * 2**17.
K_PULSE (per wheelset, computed in ``init``): int64, distance per pulse scaled so that
    ``speed_q16 = dc * K // dt_us``: K = round(2 pi R / ppr * 1e6 * 65536)
    (0.46 m, 100 ppr: K = 1 894 164 229, exact ...228.54).  Relative error <= 0.5 / K.
    Calibration limits (R <= 1 m, ppr >= 1) keep K < 4.2e11 and dc * K < 1.8e15: int64.

What this cannot do: it does not make Python ints wrap by themselves.  Every operation
whose C result could overflow is written with ``sat32`` or a mask; the debug mode of the
core (``CoreState.debug``) checks the rest with ``violations_i32`` / ``violations_i64``.
"""

from __future__ import annotations

import math

# --- C integer limits ------------------------------------------------------------------
I32_MIN = -(1 << 31)
I32_MAX = (1 << 31) - 1
I64_MIN = -(1 << 63)
I64_MAX = (1 << 63) - 1
U16_MASK = 0xFFFF

# --- raw encoder widths (docs/seams.md) ---------------------------------------------------
COUNT_BITS = 12
COUNT_MASK = (1 << COUNT_BITS) - 1  # 4095
CLOCK_BITS = 20
CLOCK_MOD = 1 << CLOCK_BITS  # 1 048 576 us
CLOCK_MASK = CLOCK_MOD - 1

# --- Q formats --------------------------------------------------------------------------
Q16_SHIFT = 16
Q16_ONE = 1 << Q16_SHIFT  # 1.0 in Q16 (creep) and 1 m/s in Q16.16 (speed)
US_PER_S = 1_000_000
WHEEL_FACTOR_SHIFT = 24
WHEEL_FACTOR_ONE = 1 << WHEEL_FACTOR_SHIFT  # 1.0 in Q8.24 (diameter factor)
WHEEL_FACTOR_MIN = WHEEL_FACTOR_ONE - WHEEL_FACTOR_ONE // 10  # band <= 10 %
WHEEL_FACTOR_MAX = WHEEL_FACTOR_ONE + WHEEL_FACTOR_ONE // 10
ACCEL_FILTER_SHIFT = 3
ACCEL_FILTER_GAIN = 1 << ACCEL_FILTER_SHIFT  # accel_f = 8 x the filtered change per tick
PRESS_ONE_BAR = Q16_ONE  # 1 bar in the PRESSURE format
PRESS_MAX = 10 * PRESS_ONE_BAR  # upper bound of the PRESSURE format
PRESS_SEGS = 16  # segments of the cylinder-pressure step tables (firmware.adaptive)

# --- documented worst-case errors (used by the tests, never by step) ----------------------
SPEED_ERROR_LSB = 2  # measured wheel speed vs exact quotient, LSB of Q16.16
SPEED_ERROR_MPS = SPEED_ERROR_LSB / Q16_ONE  # 3.05e-5 m/s
ROUND_ERROR_LSB = 0.5  # any constant converted by to_fixed
ACCEL_DT_ERROR_MPS = ROUND_ERROR_LSB / Q16_ONE  # per tick on the a_min slope
CREEP_DIV_ERROR = 1.0 / Q16_ONE  # truncated creep division, < 1 LSB
THRESHOLD_ERROR = ROUND_ERROR_LSB / Q16_ONE  # Table 2 threshold rounding
SPEED_LIMIT_ERROR_MPS = ROUND_ERROR_LSB / Q16_ONE  # band edge / cut-off rounding


def creep_error_bound(v_est: float, v_wheel: float, e_v_est: float, e_wheel: float) -> float:
    """Worst-case |fixed creep - exact creep| for eq (14), in creep units (1.0 = 100 %).

    v_est, v_wheel: exact speeds in m/s; e_v_est, e_wheel: bounds of their fixed-point
    errors in m/s.  Derivation: with v' = v + dv and ve' = ve + dve,
    |v/ve - v'/ve'| <= (e_wheel + |v| e_v_est / ve) / (ve - e_v_est), plus the truncated
    division (< 1 LSB).  Cannot bound anything when ve <= e_v_est: returns +inf.
    """
    if v_est <= e_v_est:
        return math.inf
    return CREEP_DIV_ERROR + (e_wheel + abs(v_wheel) * e_v_est / v_est) / (v_est - e_v_est)


# --- conversions (init only: floats in, ints out) -------------------------------------------
def to_fixed(x: float, scale: int | float) -> int:
    """round(x * scale) to nearest, ties away from zero (C: lround).  Error <= 0.5 LSB."""
    y = x * scale
    if y >= 0.0:
        return int(math.floor(y + 0.5))
    return -int(math.floor(-y + 0.5))


# --- integer helpers (step and what it calls) ---------------------------------------------
def sat32(x: int) -> int:
    """Saturate an int64 intermediate to int32 (C: clamp then cast)."""
    if x > I32_MAX:
        return I32_MAX
    if x < I32_MIN:
        return I32_MIN
    return x


def div_trunc(n: int, d: int) -> int:
    """C99 integer division ``n / d``: quotient truncated toward zero.

    Python's ``//`` floors; the two differ only for a negative, inexact quotient, which
    is corrected here.  d == 0 is undefined in C; here it returns 0 and callers must not
    rely on it (every caller in the core guards d > 0).
    """
    if d == 0:
        return 0
    q = n // d
    if q < 0 and q * d != n:
        q += 1
    return q


def delta_count(new: int, old: int) -> int:
    """Pulses between two 12-bit wrapped counts (C: (uint16_t)(new - old) & 0xFFF).

    Unambiguous only if fewer than 4096 pulses happened in between.
    """
    return (new - old) & COUNT_MASK


def delta_clock(new: int, old: int) -> int:
    """Microseconds between two 20-bit wrapped times (C: (uint32_t)(new - old) & 0xFFFFF).

    Unambiguous only if less than 2**20 us (1.048576 s) elapsed in between.
    """
    return (new - old) & CLOCK_MASK


def violations_i32(x: int) -> int:
    """1 if x does not fit int32, else 0 (debug-mode width check; never raises)."""
    if x > I32_MAX or x < I32_MIN:
        return 1
    return 0


def violations_i64(x: int) -> int:
    """1 if x does not fit int64, else 0 (debug-mode width check; never raises)."""
    if x > I64_MAX or x < I64_MIN:
        return 1
    return 0
