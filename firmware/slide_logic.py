"""Creep per wheelset (eq 14), Table 2 threshold, and the bogie valve decision.

Creep, eq (14): lambda_j = (v_est - v_j) / v_est, in Q16 (65536 = 100 %), computed as
C's truncating ``(int64)(v_est - v_j) * 65536 / v_est``, saturated to int32.  The
arithmetic error is below 1 LSB; the error carried from the speeds is bounded by
``fixed.creep_error_bound``.  v_est == 0 gives creep 0 (eq 14 is undefined there, and
the WSP is off below the cut-off anyway).

Threshold, Table 2: band i covers band_lower[i] <= v_est < band_lower[i+1] (lower edge
inclusive), the last band is open above (70-120 km/h and beyond keep 1 %).

Decision per bogie (paper sec. 3, last paragraph):
- v_est < cut-off (3 km/h): OFF, valves de-energised (NO=0, NC=0).
- any of the bogie's wheelsets with a speed has creep > threshold: RELEASE (NO=1, NC=1).
- otherwise (all at or below): FILL (NO=0, NC=0).
HOLD (NO=1, NC=0) exists in the seams and has a state code, but the paper's logic
never commands it.  There is no hysteresis and no timer: the decision
is made afresh each tick, as in the paper.  Decisions agree with exact arithmetic
except when a creep lies within its error bound (+ THRESHOLD_ERROR) of the threshold, or
v_est within its bound (+ SPEED_LIMIT_ERROR_MPS) of a band edge or the cut-off.
"""

from __future__ import annotations

from firmware.fixed import I32_MAX, I32_MIN, Q16_ONE, div_trunc

BOGIE_OFF = 0
BOGIE_FILL = 1
BOGIE_HOLD = 2
BOGIE_RELEASE = 3

NO_CMD_OF_STATE = (0, 0, 1, 1)
"""NO solenoid per bogie state (OFF, FILL, HOLD, RELEASE); for documentation and tests."""
NC_CMD_OF_STATE = (0, 0, 0, 1)
"""NC solenoid per bogie state."""


def creep_q16(v_est: int, v: int) -> int:
    """Eq (14) in Q16 from Q16.16 speeds; 0 when v_est <= 0; saturating int32."""
    if v_est <= 0:
        return 0
    num = (v_est - v) * Q16_ONE  # int64: |v_est - v| < 2**32, product < 2**48
    c = div_trunc(num, v_est)
    if c > I32_MAX:
        return I32_MAX
    if c < I32_MIN:
        return I32_MIN
    return c


def threshold_q16(band_lower: list[int], threshold: list[int], n_bands: int, v_est: int) -> int:
    """Table 2 creep threshold (Q16) for v_est (Q16.16): the highest band v_est reaches."""
    i = n_bands - 1
    while i > 0 and v_est < band_lower[i]:
        i -= 1
    return threshold[i]


def bogie_decision(
    creep_a: int, ready_a: int, creep_b: int, ready_b: int, thr: int, active: int
) -> int:
    """Bogie state from its two wheelsets' creep (Q16) and readiness, threshold, activity.

    active == 0 means v_est is below the cut-off: OFF.  A wheelset without a speed
    (ready == 0) cannot ask for release.
    """
    if active == 0:
        return BOGIE_OFF
    if (ready_a != 0 and creep_a > thr) or (ready_b != 0 and creep_b > thr):
        return BOGIE_RELEASE
    return BOGIE_FILL
