"""Vehicle speed estimate v_est, paper eq (15)-(17), integers only (Q16.16 m/s).

Eq (15): v_max, the reference peripheral speed, is chosen at the start of a tick
(``firmware.tick_start``) among the wheelsets measured and trusted this tick: the
fastest (``reference_rank`` 1, the paper's rule) or the second fastest
(``reference_rank`` 2, so that one encoder reading fast cannot raise v_est on its own;
the fastest when only one was measured; the adaptive logic takes the second fastest
until its diameter factors are learned).  This module takes that v_max as given.

Eq (16)-(17) as read here: eq (17) defines a_est from v_est(t) itself, which eq (16)
is computing, so a_est is evaluated with the candidate v_max:

    a_est = (v_max - v_est_prev) / dt                 dt = nominal tick period
    v_est = v_max                  if a_est >  a_min
    v_est = v_est_prev + a_min*dt  if a_est <= a_min

Multiplying by dt > 0 gives the integer test ``v_max - v_est_prev > amin_dt`` with
``amin_dt = a_min * dt`` in Q16.16 (computed once in init), so no division is needed.
The result is clamped at 0 (a speed).  The two branches meet at the boundary, so v_est
is max(v_max, v_est_prev + a_min*dt): it may rise at any rate (the paper limits only
the deceleration), it can never fall faster than a_min.

Error bound against exact arithmetic on the same readings: let b_prev be the bound of
the previous tick and E_V = fixed.SPEED_ERROR_MPS.  Both branches are 1-Lipschitz, and
amin_dt carries up to fixed.ACCEL_DT_ERROR_MPS (0.5 LSB), so
    b = E_V                                 if exact v_max - (v_prev + a_min dt) exceeds
                                               b_prev + ACCEL_DT_ERROR + E_V (both pick v_max)
    b = max(E_V, b_prev + ACCEL_DT_ERROR)   otherwise,
i.e. the error grows by at most 0.5 LSB per tick on the a_min slope (267 ticks from
40 m/s to 0: 134 LSB = 2 mm/s) and drops back to E_V when the wheels lead again.

What it cannot do: if every wheelset slides for longer than the vehicle takes to
decelerate at |a_min|, v_est is too low and creep is under-estimated (the paper's
limitation); with no measured wheelset it can only extrapolate along a_min.
"""

from __future__ import annotations


def estimate(v_max: int, v_prev: int, prev_ready: int, amin_dt: int) -> int:
    """v_est (Q16.16 m/s, >= 0) from this tick's v_max (Q16.16) and the previous v_est.

    prev_ready == 0 (first estimate after reset): v_est = v_max.
    Widths: v_prev in [0, I32_MAX], amin_dt in [-327680, 0): the sum fits int32.
    """
    if prev_ready == 0:
        return v_max
    if v_max - v_prev > amin_dt:  # a_est > a_min
        return v_max
    v = v_prev + amin_dt  # a_est <= a_min: follow the a_min slope
    if v < 0:
        v = 0
    return v


def extrapolate(v_prev: int, amin_dt: int) -> int:
    """v_est when no wheelset was measured this tick: eq (16) second branch, >= 0."""
    v = v_prev + amin_dt
    if v < 0:
        v = 0
    return v
