"""Fixed-point core vs the float reference, tick by tick, over the input space.

Scenarios (hypothesis): vehicle speeds 0-40 m/s with accelerations from -3 to +1 m/s^2,
per-wheelset slides and locks (up to 100 % for tens of ticks: no pulses at all), per-
wheel radii 0.40-0.50 m and pulses per revolution, clock offsets near the 20-bit wrap,
count offsets near the 12-bit wrap, sample jitter, random and long runs of invalid
readings.  Both cores see the same integer readings from tests/float_reference.py's
encoder.  Asserted on every tick, with the bounds documented in firmware.fixed and
firmware.estimator:

- readiness and which wheelsets are measured agree exactly;
- |wheel speed| difference <= SPEED_ERROR_MPS;
- |v_est| difference <= b_k, the estimator's recursive bound;
- |creep| difference <= creep_error_bound(...);
- the bogie decisions are identical, except on ticks where v_est is within its bound
  (+ rounding of the limit) of a band edge or the cut-off, or, per bogie, where a
  wheelset's float creep is within its bound (+ threshold rounding) of the threshold;
- the valve pulses are identical (the paper's logic has none: every command lasts the
  tick).

And the adaptive logic's valve pulses, against FloatAdaptive: on braking runs with
slides and lost readings, a calibration whose re-application steps and hold breaks are
pulses gives the float reference's pulses and bogie states on every tick until the two
first part (near a threshold, rarely), and its pressure estimate stays within the
reference's tolerance.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from float_reference import FloatCore, latch_into
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

from firmware import fixed
from firmware.calibration import PAPER_PATH, load_calibration
from firmware.core import CoreInputs, CoreOutputs, CoreState, init, step
from firmware.faults import SAFETY_TIMER, WHEEL_FAULTY_MASK

CLOCK_MASK = (1 << 20) - 1
Q = 65536.0
E_V = fixed.SPEED_ERROR_MPS
E_A = fixed.ACCEL_DT_ERROR_MPS
TICK = 0.1


@dataclass
class Scenario:
    n_ticks: int
    ppr: int
    radii: tuple[float, ...]
    v0: float
    accels: list[float]
    slips: list[list[tuple[int, int, float, int]]]  # per wheel: (start, length, depth, ramp)
    clock_offsets: list[int]
    count_offsets: list[int]
    phases: list[float]
    p_invalid: float
    gap: tuple[int, int, int] | None  # wheel, start, length
    seed: int


@hs.composite
def scenarios(draw: hs.DrawFn) -> Scenario:
    n = draw(hs.integers(8, 90))
    slip = hs.tuples(hs.integers(0, n), hs.integers(1, 60), hs.floats(0.0, 1.0), hs.integers(0, 4))
    clock = hs.one_of(hs.integers(0, CLOCK_MASK), hs.integers(CLOCK_MASK - 400_000, CLOCK_MASK))
    count = hs.one_of(hs.integers(0, 4095), hs.integers(3900, 4095))
    return Scenario(
        n_ticks=n,
        ppr=draw(hs.sampled_from([60, 100, 128])),
        radii=tuple(draw(hs.floats(0.40, 0.50)) for _ in range(6)),
        v0=draw(hs.one_of(hs.floats(0.0, 40.0), hs.sampled_from([0.0, 0.5, 3.4, 40.0]))),
        accels=draw(hs.lists(hs.floats(-3.0, 1.0), min_size=1, max_size=10)),
        slips=[draw(hs.lists(slip, max_size=2)) for _ in range(6)],
        clock_offsets=[draw(clock) for _ in range(6)],
        count_offsets=[draw(count) for _ in range(6)],
        phases=[draw(hs.floats(0.0, 0.999)) for _ in range(6)],
        p_invalid=draw(hs.sampled_from([0.0, 0.0, 0.05, 0.3])),
        gap=draw(hs.none() | hs.tuples(hs.integers(0, 5), hs.integers(0, n), hs.integers(1, 14))),
        seed=draw(hs.integers(0, 2**32 - 1)),
    )


def wheel_speeds(sc: Scenario) -> list[list[float]]:
    """Per tick k (t = k * 0.1 s), the six wheelset speeds in m/s."""
    rows = []
    v = sc.v0
    for k in range(sc.n_ticks + 1):
        if k:
            v = min(40.0, max(0.0, v + sc.accels[(k // 10) % len(sc.accels)] * TICK))
        row = []
        for j in range(6):
            slip = 0.0
            for start, length, depth, ramp in sc.slips[j]:
                if start <= k < start + length:
                    slip = max(slip, depth * min(1.0, (k - start + 1) / (ramp + 1)))
            row.append(v * (1.0 - slip))
        rows.append(row)
    return rows


class Bounds:
    """The estimator's documented error recursion, fed by the float reference."""

    def __init__(self) -> None:
        self.b = E_V

    def update(self, was_ready: bool, fresh_any: bool, margin: float) -> float:
        if fresh_any and (not was_ready or margin > self.b + E_A + E_V):
            self.b = E_V
        else:
            self.b = max(E_V, self.b + E_A)
        return self.b


def run_and_compare(sc: Scenario) -> tuple[int, int, int]:
    """Run both cores; assert the documented agreement.

    Returns (decisions compared, decisions excused, compared decisions that were RELEASE).
    """
    from float_reference import EncoderSim

    # The float reference is the paper's logic alone: the plausibility tests and the
    # safety timer (firmware.safety, tested in tests/test_safety.py) are set out of reach
    # of these synthetic slips; a bogie with an unusable reading is passive (OFF).
    cal = replace(
        load_calibration(PAPER_PATH),
        pulses_per_rev=sc.ppr,
        wheel_radius_m=sc.radii,
        wheel_accel_max_mps2=1000.0,
        zero_time_s=20.0,
        safety_timer_s=20.0,
        no_recovery_time_s=20.0,
    )
    st: CoreState = init(cal, debug=True)
    ref = FloatCore(sc.radii, sc.ppr, reference_rank=cal.reference_rank)
    speeds = wheel_speeds(sc)
    encs = [
        EncoderSim(sc.radii[j], sc.ppr, sc.clock_offsets[j], sc.count_offsets[j],
                   sc.phases[j], v0=speeds[0][j])
        for j in range(6)
    ]  # fmt: skip
    rng = random.Random(sc.seed)
    inp, out = CoreInputs(), CoreOutputs()
    bounds = Bounds()
    edges = ref.bands[1:] + [ref.cutoff]
    compared = excused = releases = 0
    for k in range(1, sc.n_ticks + 1):
        t = k * TICK
        for j in range(6):
            encs[j].drive_to(t, speeds[k][j])
        latch_into(encs, inp, [t - rng.uniform(0.0, 0.008) for _ in range(6)])
        for j in range(6):
            bad = rng.random() < sc.p_invalid
            if sc.gap and sc.gap[0] == j and sc.gap[1] <= k < sc.gap[1] + sc.gap[2]:
                bad = True
            inp.valid[j] = 0 if bad else 1
        was_ready = ref.v_ready
        fo = ref.step(inp.pulse_count, inp.edge_time_us, inp.sample_time_us, inp.valid)
        step(st, inp, out)
        ctx = f"tick {k}"

        assert list(out.pulse_ms) == fo.pulse_ms == [0, 0, 0], ctx
        assert bool(st.v_est_ready) == fo.v_ready, ctx
        assert [bool(x) for x in st.ready] == fo.ready, ctx
        assert [bool(x) for x in st.fresh] == fo.fresh, ctx
        for j in range(6):
            if fo.ready[j] and out.wheel_speed[j] < fixed.I32_MAX:
                assert abs(out.wheel_speed[j] / Q - fo.speed[j]) <= E_V, (ctx, j)
        if not fo.v_ready:
            assert out.bogie_state == [1, 1, 1], ctx
            continue
        b = bounds.update(was_ready, any(fo.fresh), fo.branch_margin)
        assert abs(out.v_est / Q - fo.v_est) <= b + 1e-12, (ctx, b)
        ve = fo.v_est
        cb = [
            fixed.creep_error_bound(ve, fo.speed[j], b, E_V) if fo.ready[j] else 0.0
            for j in range(6)
        ]
        for j in range(6):
            if fo.ready[j] and math.isfinite(cb[j]):
                assert abs(out.creep[j] / Q - fo.creep[j]) <= cb[j] + 1e-12, (ctx, j)
        if any(abs(ve - e) <= b + fixed.SPEED_LIMIT_ERROR_MPS for e in edges):
            excused += 3
            continue
        for bogie in range(3):
            if not (inp.valid[2 * bogie] and inp.valid[2 * bogie + 1]):
                assert out.bogie_state[bogie] == 0, (ctx, bogie)  # passive, not compared
                continue
            near = any(
                fo.ready[j] and abs(fo.creep[j] - fo.threshold) <= cb[j] + fixed.THRESHOLD_ERROR
                for j in (2 * bogie, 2 * bogie + 1)
            )
            if near:
                excused += 1
                continue
            compared += 1
            releases += fo.modes[bogie] == 3
            assert out.bogie_state[bogie] == fo.modes[bogie], (ctx, bogie)
    assert st.width_violations == 0
    return compared, excused, releases


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(scenarios())
def test_fixed_matches_float(sc: Scenario) -> None:
    run_and_compare(sc)


def test_excused_decisions_are_rare() -> None:
    """Over many varied scenarios, nearly every decision is compared (not excused)."""
    rng = random.Random(12345)
    compared = excused = releases = 0
    for _ in range(40):
        n = 80
        slips = [
            [(rng.randrange(n), rng.randrange(5, 40), rng.random(), rng.randrange(4))]
            for _ in range(6)
        ]
        sc = Scenario(
            n_ticks=n,
            ppr=100,
            radii=tuple(rng.uniform(0.40, 0.50) for _ in range(6)),
            v0=rng.uniform(5.0, 40.0),
            accels=[rng.uniform(-2.0, 0.5)],
            slips=slips,
            clock_offsets=[rng.randrange(1 << 20) for _ in range(6)],
            count_offsets=[rng.randrange(4096) for _ in range(6)],
            phases=[rng.random() for _ in range(6)],
            p_invalid=0.02,
            gap=None,
            seed=rng.randrange(2**32),
        )
        c, e, r = run_and_compare(sc)
        compared += c
        excused += e
        releases += r
    assert compared > 5000
    assert releases > 500  # both decisions were exercised
    assert excused <= 0.01 * (compared + excused)


# --- the adaptive logic's valve pulses -----------------------------------------------------


def _adaptive_pulsed_run(seed: int) -> tuple[int, int, bool]:
    """One braking run (test_core_adaptive's profile: 3 s of coasting, then braking with
    triangular slides; lost readings) under the adaptive logic with pulses, the fixed
    core beside FloatAdaptive.  Returns (ticks compared, bogie ticks with a pulse,
    whether the bogie states parted before the end)."""
    from float_reference import FloatAdaptive
    from test_core_adaptive import (
        PPR,
        R_CAL,
        adaptive_cal,
        driven_encoders,
        feed_tick,
        params_of,
    )

    r = random.Random(seed)
    n = r.randint(60, 160)
    slides = [
        (r.randint(0, 5), r.randint(30, n), r.randint(2, 25), r.uniform(0.005, 0.6))
        for _ in range(r.randint(1, 4))
    ]
    lost = [(r.randint(0, 5), r.randint(30, n), r.randint(1, 12)) for _ in range(r.randint(0, 2))]
    v0, a = r.uniform(8.0, 38.0), r.uniform(-1.1, -0.2)
    cal = adaptive_cal(
        safety_timer_s=20.0,
        no_recovery_time_s=20.0,
        zero_time_s=20.0,
        step_pulse_ms=30,
        quick_pulse_ms=20,
        break_pulse_ms=30,
        pulse_above_pct=[0.0, 8.0, 30.0][seed % 3],
    )
    st = init(cal, debug=True)
    ref = FloatAdaptive((R_CAL,) * 6, PPR, params_of(cal))
    encs = driven_encoders(v0, a, slides, n)
    inp, out = CoreInputs(), CoreOutputs()
    compared = pulsed = 0
    for k in range(n):
        feed_tick(encs, inp, lost, k)
        step(st, inp, out)
        f = ref.step(inp.pulse_count, inp.edge_time_us, inp.sample_time_us, inp.valid)
        if out.faults & (WHEEL_FAULTY_MASK | SAFETY_TIMER):
            break  # a safety reaction: the float reference has none
        if list(out.bogie_state) != f.modes:
            return compared, pulsed, True  # a comparison near its threshold parted them
        assert list(out.pulse_ms) == f.pulse_ms, (seed, k, list(out.pulse_ms), f.pulse_ms)
        for b in range(3):
            assert abs(st.p_est[b] / Q - ref.p_est[b]) < ref.PRESS_EPS, (seed, k, b)
        compared += 1
        pulsed += sum(1 for x in out.pulse_ms if x)
    assert st.width_violations == 0
    return compared, pulsed, False


def test_adaptive_valve_pulses_follow_the_float_reference() -> None:
    compared = pulsed = parted = 0
    runs = 40
    for seed in range(runs):
        c, p, gone = _adaptive_pulsed_run(seed)
        compared += c
        pulsed += p
        parted += gone
    assert compared > 3000
    assert pulsed > 200  # the pulsed steps and breaks were exercised (a third of the runs
    # pulse only where a tick adds more than 30 % of the pressure)
    assert parted <= runs // 10
