"""The adaptive logic of the core (firmware/adaptive.py): load_factors, reset, learning
against an independent float reference and against the radii themselves, and the
fixed-point decisions against tests/float_reference.py's FloatAdaptive tick by tick.

Expected factors are derived from the wheel radii, never read from the core: a
coasting wheelset j of true radius R_j, calibrated as R_cal, reads v R_cal / R_j, so the
learning target mean_k(raw_k) / raw_j is (R_j / R_cal) * mean_k(R_cal / R_k).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from float_reference import AdaptiveParams, EncoderSim, FloatAdaptive, latch_into
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as hs

from firmware.calibration import DEFAULT_PATH, PAPER_PATH, Calibration, load_calibration
from firmware.core import MODE_ADAPTIVE, MODE_PAPER, init, load_factors, reset, step
from firmware.faults import (
    FACTORS_REJECTED,
    FACTORS_UNLEARNED,
    SAFETY_TIMER,
    WHEEL_FAULTY_MASK,
)
from firmware.fixed import WHEEL_FACTOR_ONE
from firmware.slide_logic import BOGIE_FILL, BOGIE_HOLD, BOGIE_RELEASE
from firmware.state import CoreInputs, CoreOutputs, CoreState
from plant_sim.params import WagonParams
from plant_sim.scenario import Scenario

R_CAL = 0.46
PPR = 100
TICK = 0.1
ONE = float(WHEEL_FACTOR_ONE)


def adaptive_cal(**changes: object) -> Calibration:
    return dataclasses.replace(load_calibration(DEFAULT_PATH), **changes)  # type: ignore[arg-type]


def params_of(cal: Calibration) -> AdaptiveParams:
    """The float reference's parameters, read field by field from the calibration."""
    names = [f.name for f in dataclasses.fields(AdaptiveParams)]
    values = {n: getattr(cal, "a_min_mps2_adaptive" if n == "a_min_mps2" else n) for n in names}
    return AdaptiveParams(**values)


# --- mode, load_factors, reset ---------------------------------------------------------------


def test_the_calibration_files_select_the_logics() -> None:
    assert init(load_calibration(DEFAULT_PATH)).mode == MODE_ADAPTIVE
    assert init(load_calibration(PAPER_PATH)).mode == MODE_PAPER


def test_load_factors_takes_six_in_band_ints_and_counts_them_learned() -> None:
    st = init(adaptive_cal())
    band = round(0.03 * ONE)  # factor_band_pct = 3.0
    good = [
        WHEEL_FACTOR_ONE - band,
        WHEEL_FACTOR_ONE + band,
        WHEEL_FACTOR_ONE,
        16_800_000,
        16_700_000,
        16_777_000,
    ]
    assert load_factors(st, good) == 0
    assert st.wheel_factor == good and st.factors_learned == 1 and st.factor_status == 0


@given(
    hs.one_of(
        hs.lists(hs.integers(), min_size=0, max_size=5),
        hs.lists(hs.integers(), min_size=7, max_size=9),
        hs.lists(hs.integers(16_000_000, 17_500_000), min_size=6, max_size=6).filter(
            lambda f: any(abs(x - WHEEL_FACTOR_ONE) > 0.03 * ONE + 1 for x in f)
        ),
        hs.lists(hs.one_of(hs.floats(), hs.text(max_size=2), hs.none()), min_size=6, max_size=6),
        hs.none(),
        hs.text(max_size=6),
        hs.integers(),
    )
)
@settings(max_examples=150, deadline=None)
def test_load_factors_never_raises_and_rejects_whatever_is_not_six_in_band_ints(
    factors: object,
) -> None:
    st = init(adaptive_cal())
    st.wheel_factor[2] = 12345  # a previous value must not survive a rejection
    assert load_factors(st, factors) == FACTORS_REJECTED
    assert st.wheel_factor == [WHEEL_FACTOR_ONE] * 6
    assert st.factors_learned == 0 and st.factor_status == 1


def test_reset_keeps_the_factors_and_init_sets_them_to_one() -> None:
    st = init(adaptive_cal())
    f = [WHEEL_FACTOR_ONE + 1000 * j for j in range(6)]
    load_factors(st, f)
    reset(st)
    assert st.wheel_factor == f and st.factors_learned == 1
    assert init(adaptive_cal()).wheel_factor == [WHEEL_FACTOR_ONE] * 6


def test_rejected_factors_are_reported_every_tick_until_learned() -> None:
    st = init(adaptive_cal())
    load_factors(st, [0] * 6)
    inp, out = CoreInputs(), CoreOutputs()
    encs = [EncoderSim(R_CAL, PPR, v0=20.0) for _ in range(6)]
    for e in encs:
        e.drive_to(10.0, 20.0)
    for k in range(5):
        latch_into(encs, inp, [0.05 + k * TICK] * 6)
        step(st, inp, out)
    assert out.faults & FACTORS_REJECTED and out.faults & FACTORS_UNLEARNED


# --- learning ---------------------------------------------------------------------------------


def coast(radii: tuple[float, ...], v: float, seconds: float) -> tuple[list[EncoderSim], int]:
    encs = [
        EncoderSim(r, PPR, clock_offset_us=77_000 * j, count_offset=600 * j, phase=0.1 * j, v0=v)
        for j, r in enumerate(radii)
    ]
    for e in encs:
        e.drive_to(seconds + 1.0, v)
    return encs, int(round(seconds / TICK))


def truth(radii: tuple[float, ...]) -> list[float]:
    """The learning target of each wheelset, from the radii alone (module doc)."""
    m = sum(R_CAL / r for r in radii) / 6.0
    return [r / R_CAL * m for r in radii]


@given(
    u=hs.lists(hs.floats(-0.028, 0.028), min_size=6, max_size=6),
    v=hs.floats(7.0, 40.0),
)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_factors_after_30_s_of_coasting_are_within_0_1_pct_of_the_radii(
    u: list[float], v: float
) -> None:
    radii = tuple(R_CAL * (1.0 + x) for x in u)
    assume(all(abs(w - 1.0) < 0.0295 for w in truth(radii)))  # the learnable band: 3 %
    cal = adaptive_cal()
    st = init(cal, debug=True)
    ref = FloatAdaptive((R_CAL,) * 6, PPR, params_of(cal))
    inp, out = CoreInputs(), CoreOutputs()
    encs, n = coast(radii, v, 30.0)
    for k in range(n):
        latch_into(encs, inp, [0.095 + k * TICK] * 6)
        step(st, inp, out)
        ref.step(inp.pulse_count, inp.edge_time_us, inp.sample_time_us, inp.valid)
    want = truth(radii)
    for j in range(6):
        f = st.wheel_factor[j] / ONE
        assert abs(f - want[j]) < 0.001, (j, f, want[j])
        assert abs(f - ref.factor[j]) < 2e-5, (j, f, ref.factor[j])
    assert st.factors_learned == 1 and not out.faults & FACTORS_UNLEARNED
    assert st.width_violations == 0
    assert out.no_cmd == [0, 0, 0] and out.nc_cmd == [0, 0, 0]


def test_no_learning_while_braking_or_below_the_learning_speed() -> None:
    radii = (0.455, 0.46, 0.465, 0.46, 0.452, 0.468)
    for v0, decel in ((25.0, -0.5), (4.0, 0.0)):  # braking at 0.5 m/s^2; 14 km/h
        st = init(adaptive_cal())
        inp, out = CoreInputs(), CoreOutputs()
        encs = [EncoderSim(r, PPR, v0=v0) for r in radii]
        for e in encs:
            e.drive_to(20.0, max(0.0, v0 + decel * 20.0))
        for k in range(150):
            latch_into(encs, inp, [0.09 + k * TICK] * 6)
            step(st, inp, out)
        assert st.wheel_factor == [WHEEL_FACTOR_ONE] * 6, (v0, decel)
        assert st.learn_ticks == 0


def test_a_wheel_beyond_the_band_is_clamped_at_its_edge() -> None:
    from firmware.faults import FACTOR_OUT_OF_BAND

    radii = (0.46 * 1.05, 0.46, 0.46, 0.46, 0.46, 0.46)
    st = init(adaptive_cal())
    inp, out = CoreInputs(), CoreOutputs()
    encs, n = coast(radii, 20.0, 20.0)
    seen = 0
    for k in range(n):
        latch_into(encs, inp, [0.095 + k * TICK] * 6)
        step(st, inp, out)
        seen |= out.faults
    assert seen & FACTOR_OUT_OF_BAND
    assert st.wheel_factor[0] == WHEEL_FACTOR_ONE + round(0.03 * ONE)


# --- decisions: fixed point vs float ------------------------------------------------------------


Run = tuple[float, float, list[tuple[int, int, int, float]], int, list[tuple[int, int, int]]]


@hs.composite
def braking_runs(draw: hs.DrawFn) -> Run:
    """(speed m/s, deceleration m/s^2, slides (wheelset, start tick, length, depth), ticks,
    lost readings (wheelset, start tick, length): up to 12 ticks, longer than the 8 a
    last speed is held for)."""
    n = draw(hs.integers(60, 160))
    slide = hs.tuples(
        hs.integers(0, 5), hs.integers(30, n), hs.integers(2, 25), hs.floats(0.005, 0.6)
    )
    lost = hs.tuples(hs.integers(0, 5), hs.integers(30, n), hs.integers(1, 12))
    return (
        draw(hs.floats(8.0, 38.0)),
        draw(hs.floats(-1.1, -0.2)),
        draw(hs.lists(slide, max_size=4)),
        n,
        draw(hs.lists(lost, max_size=5)),
    )


def speed_of(
    k: int, v0: float, a: float, slides: list[tuple[int, int, int, float]], j: int
) -> float:
    """Wheelset j's peripheral speed at tick k: 3 s of coasting, then braking at a, and
    triangular slides (depth reached at mid-length)."""
    v = v0 if k < 30 else max(0.0, v0 + a * (k - 30) * TICK)
    slip = 0.0
    for w, start, length, depth in slides:
        if w == j and start <= k < start + length:
            half = length / 2.0
            slip = max(slip, depth * (1.0 - abs(k - start - half) / half))
    return v * (1.0 - slip)


def driven_encoders(
    v0: float, a: float, slides: list[tuple[int, int, int, float]], n: int
) -> list[EncoderSim]:
    """The six encoders driven through ``n`` + 1 ticks of ``speed_of`` (each with its
    own clock offset, count offset and phase)."""
    encs = [
        EncoderSim(
            R_CAL, PPR, clock_offset_us=131_071 * j, count_offset=700 * j, phase=0.13 * j, v0=v0
        )
        for j in range(6)
    ]
    for k in range(1, n + 2):
        for j in range(6):
            encs[j].drive_to(k * TICK, speed_of(k, v0, a, slides, j))
    return encs


def feed_tick(
    encs: list[EncoderSim], inp: CoreInputs, lost: list[tuple[int, int, int]], k: int
) -> None:
    """Tick k's latched readings into ``inp``, the lost ones (wheelset, start tick,
    length) marked invalid."""
    latch_into(encs, inp, [0.097 + k * TICK] * 6)
    for w, start, length in lost:
        if start <= k < start + length:
            inp.valid[w] = 0


Q16_MPS = 2.0**-16
"""One least significant bit of the core's speeds (Q16.16 m/s)."""


def creep_tolerance(v_est_mps: float) -> float:
    """How far the core's creep may lie from the float reference's at ``v_est_mps``.

    2e-4 of arithmetic (Q16 creep, truncating divisions), 1e-3 more below 1 m/s (a few
    pulses per tick), and the speeds' quantisation seen through creep = 1 - v / v_est:
    the core's wheel speed and v_est each lie within 2 LSB of Q16 of the float ones
    (the truncated edge-timing division, the factor product, the extrapolation), which
    moves the creep by (2 + 2) LSB / v_est: 1e-4 at 0.6 m/s, 3.6e-3 at 0.017 m/s,
    where only the standstill end of a run is."""
    return 2e-4 + 1e-3 * (v_est_mps < 1.0) + 4 * Q16_MPS / max(v_est_mps, Q16_MPS)


@given(braking_runs())
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_fixed_point_decisions_follow_the_float_reference(run: Run) -> None:
    v0, a, slides, n, lost = run
    cal = adaptive_cal(safety_timer_s=20.0, no_recovery_time_s=20.0, zero_time_s=20.0)
    st = init(cal, debug=True)
    ref = FloatAdaptive((R_CAL,) * 6, PPR, params_of(cal))
    encs = driven_encoders(v0, a, slides, n)
    inp, out = CoreInputs(), CoreOutputs()
    compared = 0
    for k in range(n):
        feed_tick(encs, inp, lost, k)
        step(st, inp, out)
        f = ref.step(inp.pulse_count, inp.edge_time_us, inp.sample_time_us, inp.valid)
        assert abs(out.v_est / 65536.0 - f.v_est) < 2e-3, k
        for j in range(6):
            assert abs(out.creep[j] / 65536.0 - f.creep[j]) < creep_tolerance(f.v_est), (k, j)
        if ref.near:
            break  # a comparison within its error of a threshold: the two may part here
        if out.faults & (WHEEL_FAULTY_MASK | SAFETY_TIMER):
            break  # a safety reaction: the float reference has none
        assert list(out.bogie_state) == f.modes, (k, list(out.bogie_state), f.modes)
        compared += 1
    assert st.width_violations == 0
    # At least the 3 s of coasting before the brake: nothing there lies near a
    # threshold that decides (the float reference checks only those that do).
    assert compared >= 30


# --- closed loop ----------------------------------------------------------------------------------


def _matrix_case(**axes: str) -> tuple[Scenario, WagonParams]:
    """The scenario and wagon of a default-matrix case: a loaded wagon braked in
    emergency from 100 km/h on degraded rail at 1 s, 10 ms valve latency, calibrated
    radii; `axes` override any of these (hil.matrix.cases.Case's fields, as text)."""
    from hil.matrix.build import build_case
    from hil.matrix.cases import Case

    defaults = dict(speed_kmh="100", load="loaded", adhesion="degraded", radius_spread_pct="0",
                    radius_draw="0", brake="emergency:P", brake_start_s="1",
                    valve_latency_s="0.01")  # fmt: skip
    return build_case(Case(**{**defaults, **axes}), "test")


def _closed_loop(
    radius_spread_pct: float, adhesion: str, brake_start_s: float, speed_kmh: int = 100
):
    from hil.offline import run
    from hil.paper_controller import AdaptiveController

    sc, params = _matrix_case(speed_kmh=str(speed_kmh), adhesion=adhesion,
                              radius_spread_pct=f"{radius_spread_pct:g}", radius_draw="1",
                              brake_start_s=f"{brake_start_s:g}")  # fmt: skip
    ctl = AdaptiveController.from_scenario(sc)
    seen = [0]
    inner = ctl.tick

    def tick(k: int, enc: object, no: list[int], nc: list[int]) -> None:
        inner(k, enc, no, nc)  # type: ignore[arg-type]
        seen[0] |= ctl.board.outputs.faults

    ctl.tick = tick  # type: ignore[method-assign]
    res = run(params, sc, ctl)
    return sc, res, ctl.board.state, seen[0]


def test_closed_loop_30_s_coast_learns_the_worn_radii_to_0_1_pct() -> None:
    sc, res, st, _ = _closed_loop(2.0, "dry", 30.0)
    want = truth(sc.encoders.wheel_radius_m)
    got = [f / ONE for f in st.wheel_factor]
    assert max(abs(g - w) for g, w in zip(got, want, strict=True)) < 0.001, (got, want)
    assert res.series.stopped


def test_closed_loop_brake_at_power_up_with_worn_wheels_is_no_fault() -> None:
    sc, res, st, seen = _closed_loop(3.0, "degraded", 0.0, 60)
    assert seen & WHEEL_FAULTY_MASK == 0 and seen & SAFETY_TIMER == 0
    from hil.metrics import compute_metrics

    assert res.series.stopped
    assert compute_metrics(res.series, 1.0)["locked_time_s"] == 0.0


def test_closed_loop_dry_rail_without_a_slide_leaves_the_valves_alone() -> None:
    sc, res, st, _ = _closed_loop(2.0, "dry", 1.0)
    assert not res.series.no_cmd.any() and not res.series.nc_cmd.any()


def test_closed_loop_degraded_rail_beats_the_papers_logic_on_distance_and_air() -> None:
    """The matrix's central case (100 km/h, loaded, degraded rail, emergency brake):
    holding and stepped re-application stop no longer than the paper's release-only
    logic, draw less air from the auxiliary reservoirs, and lock no wheel."""
    from hil.metrics import compute_metrics
    from hil.offline import make_controller, run

    sc, params = _matrix_case()
    got = {}
    for name in ("paper", "adaptive"):
        res = run(params, sc, make_controller(name, sc))
        got[name] = compute_metrics(res.series, res.series.stopping_distance_m)
    ad, pa = got["adaptive"], got["paper"]
    assert ad["locked_time_s"] == 0.0
    assert ad["stopping_distance_m"] <= pa["stopping_distance_m"]
    assert ad["air_consumed_nl"] < pa["air_consumed_nl"]
    assert ad["min_aux_reservoir_bar"] > pa["min_aux_reservoir_bar"]


def test_a_hold_is_broken_by_one_fill_tick_before_the_safety_timer() -> None:
    """A bogie whose wheels creep at the peak holds (no slow step): on the tick that
    would be the safety timer's last out of fill it fills once instead, so the timer
    never inhibits the bogie (which would lock its wheels on low rail)."""
    cal = adaptive_cal()
    safety_ticks = round(cal.safety_timer_s / cal.tick_period_s)  # 50
    st = init(cal)
    v = 20.0
    speeds = [v * 0.97, v * 0.97, v, v, v, v]  # bogie 0 creeps 3 %, above half the target
    encs = [
        EncoderSim(R_CAL, PPR, clock_offset_us=99_991 * j, count_offset=300 * j, v0=speeds[j])
        for j in range(6)
    ]
    inp, out = CoreInputs(), CoreOutputs()
    modes, faults = [], 0
    for k in range(3 * safety_ticks + 3):
        t = 0.097 + k * TICK
        for j in range(6):
            encs[j].drive_to(t + TICK, speeds[j])
        latch_into(encs, inp, [t] * 6)
        step(st, inp, out)
        if k == 2:  # modulating at 2 bar after a runaway at 2.2 bar: slow steps only
            st.mod_active[0] = 1
            st.p_est[0] = round(2.0 * 65536)
            st.p_slip[0] = round(2.2 * 65536)
            st.hold_len[0] = 40
            st.step_count[0] = 0
            st.clean_run = 255  # every reading arrived for longer than the timer
        elif k > 2:
            modes.append(out.bogie_state[0])
            faults |= out.faults
    fills = [i for i, m in enumerate(modes) if m == 1]
    assert faults & SAFETY_TIMER == 0
    assert all(m == 2 for i, m in enumerate(modes) if i not in fills)  # HOLD otherwise
    # out of fill for safety_ticks - 1 ticks, then one fill tick: every safety_ticks.
    assert fills == [safety_ticks - 1, 2 * safety_ticks - 1, 3 * safety_ticks - 1], fills


def test_closed_loop_loaded_drop_from_dry_at_60_kmh_locks_no_wheel_with_anticipation() -> None:
    """A loaded wagon at 60 km/h runs from dry onto degraded rail at the full
    application (the matrix's drop@100): from 3.6 bar the cylinders vent to what the
    degraded rail takes in about a second, longer than a wheel takes to lock.  With the
    other bogies released as soon as the first one runs away, no wheel locks; without,
    the last bogie's wheels do."""
    from firmware.board import Board
    from hil.metrics import compute_metrics
    from hil.offline import run
    from hil.paper_controller import AdaptiveController

    sc, params = _matrix_case(speed_kmh="60", adhesion="drop@100")
    locked = {}
    for ticks in (0, 2):
        cal = dataclasses.replace(adaptive_cal(), anticipate_release_ticks=ticks)
        res = run(params, sc, AdaptiveController(Board(cal)))
        locked[ticks] = compute_metrics(res.series, 1.0)["locked_time_s"]
    assert locked[0] > 0.0 and locked[2] == 0.0, locked


# --- missing readings ----------------------------------------------------------------------------

MAX_GAP_TICKS = (2**20 - 2 * 100_000) // 100_000
"""8: the ticks a wheelset's last speed is held for without a reading (the 20-bit
encoder clock spans 1.048576 s, less two 0.1 s ticks of margin: firmware.wheel_speed)."""


def _steady(
    speeds: list[float],
    ticks: int,
    setup: dict[str, float],
    missing: Callable[[int, int], bool] = lambda k, j: False,
    stale: Callable[[int, int], bool] = lambda k, j: False,
) -> tuple[list[tuple[int, int, int]], list[int], list[int], int]:
    """A wagon at steady wheel speeds ``speeds`` (m/s); after tick 2 bogie 0 is set to
    modulate (``setup``: p_est / p_slip bar, hold_len, step_count).  ``missing(k, j)``
    drops wheelset j's reading on tick k (valid 0); ``stale(k, j)`` hands it the
    previous tick's reading again (valid 1).  Returns, per tick after the set-up,
    bogie 0's (state, no, nc), its p_est and mod_active, and the faults seen."""
    st = init(adaptive_cal())
    encs = [
        EncoderSim(R_CAL, PPR, clock_offset_us=99_991 * j, count_offset=300 * j, v0=speeds[j])
        for j in range(6)
    ]
    inp, out = CoreInputs(), CoreOutputs()
    prev = (list(inp.pulse_count), list(inp.edge_time_us), list(inp.sample_time_us))
    got, p_est, mod, faults = [], [], [], 0
    for k in range(ticks):
        t = 0.097 + k * TICK
        for j in range(6):
            encs[j].drive_to(t + TICK, speeds[j])
        latch_into(encs, inp, [t] * 6)
        now = (list(inp.pulse_count), list(inp.edge_time_us), list(inp.sample_time_us))
        for j in range(6):
            if missing(k, j):
                inp.valid[j] = 0
            elif stale(k, j):
                inp.pulse_count[j], inp.edge_time_us[j] = prev[0][j], prev[1][j]
                inp.sample_time_us[j] = prev[2][j]
        prev = now
        step(st, inp, out)
        if k == 2:
            st.mod_active[0] = 1
            st.p_est[0] = round(setup["p_est"] * 65536)
            st.p_slip[0] = round(setup["p_slip"] * 65536)
            st.hold_len[0] = int(setup["hold_len"])
            st.step_count[0] = int(setup["step_count"])
        elif k > 2:
            got.append((out.bogie_state[0], out.no_cmd[0], out.nc_cmd[0]))
            p_est.append(st.p_est[0])
            mod.append(st.mod_active[0])
            faults |= out.faults
    return got, p_est, mod, faults


HOLD = (2, 1, 0)  # bogie state HOLD, NO energised, NC not
FILL = (1, 0, 0)
OFF = (0, 0, 0)  # passive: valves de-energised, the brake applies as without WSP
QUICK = {"p_est": 1.0, "p_slip": 3.0, "hold_len": 16, "step_count": 0}
"""Quick re-application: 1.0 bar after a runaway at 3.0 bar, far below 0.9 x 3.0 bar,
so one fill tick after every reapply_hold = 2 hold ticks."""


def test_a_missing_reading_while_modulating_holds_for_at_most_max_gap_ticks() -> None:
    """Bogie 0 re-applies quickly (hold, hold, fill, ...).  From the 7th tick after the
    set-up its wheelset 0 gives no reading: the bogie holds (the pressure estimate
    stays) for MAX_GAP_TICKS ticks while the last speed is held, then, the speed
    forgotten, goes passive (OFF) and stops modulating, as with any unusable wheelset."""
    assert MAX_GAP_TICKS == 8
    gap_from = 3 + 1 + 6  # tick index of the first missing reading (set-up at tick 2)
    got, p_est, mod, faults = _steady(
        [20.0] * 6,
        gap_from + MAX_GAP_TICKS + 4,
        QUICK,
        missing=lambda k, j: j == 0 and k >= gap_from,
    )
    n_before = gap_from - 3
    assert got[:n_before] == [HOLD, HOLD, FILL, HOLD, HOLD, FILL, HOLD]
    assert got[n_before : n_before + MAX_GAP_TICKS] == [HOLD] * MAX_GAP_TICKS
    assert len(set(p_est[n_before - 1 : n_before + MAX_GAP_TICKS])) == 1
    assert got[n_before + MAX_GAP_TICKS :] == [OFF] * 4
    assert mod[n_before + MAX_GAP_TICKS] == 0
    assert faults & WHEEL_FAULTY_MASK == 0


def test_readings_missing_on_every_other_tick_fill_once_out_of_fill_a_third_of_the_timer() -> None:
    """Bogie 0 holds at the peak (it creeps 3 %, above half the 4 % target: no slow
    step), and its wheelset 1 gives no reading on every even tick from tick 4.  Each
    missing tick is a hold too; with a reading missing within the safety timer, a
    hold ends in one fill tick once out of fill for a third of the timer less a tick
    (50 // 3 - 1 = 15 ticks: two valve commands lost in a row on such a bus then
    still leave time for a third before the timer).  Out of fill from tick 3 (index
    0), 15 ticks are reached at index 15, and then every 16."""
    cal = adaptive_cal()
    safety_ticks = round(cal.safety_timer_s / cal.tick_period_s)  # 50
    v = 20.0
    got, _, _, faults = _steady(
        [v * 0.97, v * 0.97, v, v, v, v],
        2 * safety_ticks + 3,
        {"p_est": 2.0, "p_slip": 2.2, "hold_len": 40, "step_count": 0},
        missing=lambda k, j: j == 1 and k > 3 and k % 2 == 0,
    )
    fills = [i for i, g in enumerate(got) if g == FILL]
    assert faults & SAFETY_TIMER == 0
    assert all(g == HOLD for i, g in enumerate(got) if i not in fills)
    assert fills == [15, 31, 47, 63, 79, 95], fills


def test_a_missing_reading_while_not_modulating_leaves_the_bogie_in_fill() -> None:
    """At the full application (not modulating) a missing reading makes the bogie
    passive: OFF, both valves de-energised, as a FILL tick commands them."""
    setup = {"p_est": 3.6, "p_slip": 3.6, "hold_len": 16, "step_count": 0}
    got, _, mod, faults = _steady(
        [20.0] * 6, 12, setup, missing=lambda k, j: j == 0 and k in (6, 7, 9)
    )
    # Tick 3 finds p_est at the full application: the modulation ends, plain FILL.
    assert mod[0] == 0
    assert got == [FILL, FILL, FILL, OFF, OFF, FILL, OFF, FILL, FILL]
    assert faults & WHEEL_FAULTY_MASK == 0


def test_a_faulty_wheelset_makes_its_modulating_bogie_passive() -> None:
    """Wheelset 0 hands in the same latch again on one tick (stale: judged faulty,
    latched until standstill): the modulating bogie goes passive at once and stays so;
    a missing reading is not faulty, a stale one is."""
    gap_from = 3 + 1 + 6
    got, _, mod, faults = _steady(
        [20.0] * 6, gap_from + 5, QUICK, stale=lambda k, j: j == 0 and k == gap_from
    )
    n_before = gap_from - 3
    assert got[:n_before] == [HOLD, HOLD, FILL, HOLD, HOLD, FILL, HOLD]
    assert got[n_before:] == [OFF] * 5
    assert mod[n_before] == 0
    assert faults & WHEEL_FAULTY_MASK != 0


# --- the spacing after a runaway that a step caused ---------------------------------------------


def test_near_max_leaves_a_lost_slow_step_within_the_safety_timer() -> None:
    """5 s / 0.1 s = 50 ticks of safety timer.  A slow step that the bus loses leaves
    the valves holding: out of fill for 1 release tick, 2 watching it, near_max hold
    ticks, the lost step and the next spacing (near_max / 2) before the next step:
    1 + 2 + 30 + 1 + 15 = 49 ticks, the timer's last tick before it would inhibit."""
    st = init(adaptive_cal())
    assert st.safety_ticks == 50 and st.near_max == 30
    assert 1 + 2 + st.near_max + 1 + st.near_max // 2 <= st.safety_ticks - 1
    assert st.step_runaway == 3 and st.reapply_hold_near == 16


def test_near_spacing_doubles_after_a_runaway_a_step_caused_and_restarts_otherwise() -> None:
    from firmware.adaptive import near_spacing

    # reapply_hold_near 8 so that a doubling shows below near_max (30 ticks)
    st = init(adaptive_cal(reapply_hold_near_ticks=8))
    assert st.near_max == 30
    st.clean_run = 50  # every reading arrived for the safety timer's 50 ticks
    cases = [
        # (mod_active, step_count, near_hold) -> spacing
        ((0, 0, 0), 8),  # from the full application
        ((0, 2, 30), 8),
        ((1, 3, 0), 16),  # 3 hold ticks after a step: the step's; no spacing yet: 2 x 8
        ((1, 0, 8), 16),
        ((1, 2, 16), 30),  # 32, capped at near_max
        ((1, 3, 30), 30),
        ((1, 4, 30), 8),  # 4 hold ticks after the step: the rail's, restart
        ((1, 40, 16), 8),
    ]
    for (mod, steps, near), want in cases:
        st.mod_active[0], st.step_count[0], st.near_hold[0] = mod, steps, near
        assert near_spacing(st, 0) == want, ((mod, steps, near), want)
    # A reading missing 49 ticks ago: the bus may lose commands too, no doubling.
    st.clean_run = 49
    st.mod_active[0], st.step_count[0], st.near_hold[0] = 1, 3, 16
    assert near_spacing(st, 0) == 8


def test_clean_run_counts_ticks_with_every_reading_and_restarts_on_a_missing_one() -> None:
    """step on the default calibration at standstill readings: clean_run counts the
    ticks on which all six readings arrived (saturating at 255) and drops to 0 on a
    tick with one missing."""
    st, inp, out = init(adaptive_cal()), CoreInputs(), CoreOutputs()
    got = []
    for k in range(300):
        for j in range(6):
            inp.valid[j] = 1
            inp.sample_time_us[j] = (k * 100_000) % (1 << 20)
        if k == 10:
            inp.valid[3] = 0
        step(st, inp, out)
        got.append(st.clean_run)
    assert got[:12] == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 0, 1]
    assert got[10 + 255] == 255 and got[-1] == 255


def _runaway_state(creep_pct: float) -> tuple[CoreState, list[int]]:
    """A default-calibration state whose six wheelsets are measured and trusted, with
    wheelset 0 decelerating 0.2 m/s per tick faster than v_est (twice slide_decel's
    0.1 m/s per tick) and no reading missing; and the creep per wheelset (Q16), 0
    except wheelset 0's ``creep_pct``."""
    st = init(adaptive_cal())
    for j in range(6):
        st.ready[j] = 1
        st.fresh[j] = 1
        st.wheel_dv[j] = 0
    st.wheel_dv[0] = -round(0.2 * 65536)
    st.clean_run = 255
    creep = [0] * 6
    creep[0] = round(creep_pct / 100 * 65536)
    return st, creep


def test_a_runaway_two_ticks_after_a_slow_step_doubles_the_next_first_spacing() -> None:
    """modulate on a crafted tick: bogie 0 modulates after a fill step two hold ticks ago
    (filled, step_count 2) and its wheelset 0 now decelerates 0.2 m/s per tick faster
    than v_est (slide_decel 1.0 m/s^2 x 0.1 s = 0.1 m/s per tick) at 2 % creep (above
    half the 1.5 % minimum target): a runaway, so RELEASE, p_slip = p_est, and the
    first slow step will wait 2 x 16 = 32 hold ticks, capped at near_max (30)."""
    from firmware.adaptive import modulate

    st, creep = _runaway_state(2.0)
    st.mod_active[0], st.filled[0], st.step_count[0], st.near_hold[0] = 1, 1, 2, 16
    st.p_est[0] = round(2.5 * 65536)
    lim = st.target[0] + st.band_margin  # 4 % + 3 %: the 2 % creep is below it
    mode = modulate(st, 0, creep, 0, lim, 1)
    assert mode == BOGIE_RELEASE
    assert st.p_slip[0] == round(2.5 * 65536)
    assert st.near_hold[0] == 30 and st.hold_len[0] == 30 and st.step_count[0] == 0
    # The same runaway five hold ticks after the step is the rail's: 16 again.
    st.mod_active[0], st.filled[0], st.step_count[0], st.near_hold[0] = 1, 1, 5, 30
    assert modulate(st, 0, creep, 0, lim, 1) == BOGIE_RELEASE
    assert st.near_hold[0] == 16 and st.hold_len[0] == 16


def test_a_modulating_bogies_runaway_after_a_fill_arms_the_bogie_at_the_full_application() -> None:
    """A wagon at 15 m/s.  After tick 2, bogie 0 modulates at 2.5 bar with a fill
    step on its last tick (back on good rail, re-applying), bogie 1 is at the full
    application and bogie 2 modulates at 2.0 bar.  From tick 4 wheelset 0 loses
    0.3 m/s per tick (3 m/s^2, three times slide_decel) while the others keep their
    speed: bogie 0 runs away, and the rail that did it lies ahead of bogie 1, which
    stands on rail that takes the full application.  Bogie 1 then releases
    anticipate_release_ticks (2) ticks from that tick on (it comes after bogie 0 in
    the tick) and waits one bogie pitch (15.3 m, no margin; 1.5 m of it travelled on
    that tick) before it steps up; bogie 2, whose own wheels decide, is left as it
    was."""
    st = init(adaptive_cal())
    assert abs(st.bogie_pitch / 65536 - 15.3) < 1e-4 and st.follow_margin == 0
    v = 15.0
    encs = [
        EncoderSim(R_CAL, PPR, clock_offset_us=99_991 * j, count_offset=300 * j, v0=v)
        for j in range(6)
    ]
    inp, out = CoreInputs(), CoreOutputs()
    states, follow = [], []
    for k in range(8):
        t = 0.097 + k * TICK
        for j in range(6):
            slip = 0.3 * max(0, k - 3) if j == 0 else 0.0
            encs[j].drive_to(t + TICK, v - slip)
        latch_into(encs, inp, [t] * 6)
        step(st, inp, out)
        if k == 2:
            st.mod_active[0], st.filled[0], st.step_count[0] = 1, 1, 0
            st.p_est[0], st.p_slip[0], st.hold_len[0] = round(2.5 * 65536), st.p_full, 16
            st.mod_active[1], st.p_est[1] = 0, st.p_full
            st.mod_active[2], st.filled[2], st.step_count[2] = 1, 0, 0
            st.p_est[2], st.p_slip[2], st.hold_len[2] = round(2.0 * 65536), st.p_full, 30
        elif k > 2:
            states.append(list(out.bogie_state))
            follow.append(st.follow[1])
    first = next(i for i, s in enumerate(states) if s[0] == BOGIE_RELEASE)
    assert first > 0 and all(s[1] == BOGIE_FILL for s in states[:first]), states
    assert [s[1] for s in states[first:]] == [BOGIE_RELEASE] * 2 + [BOGIE_HOLD] * (
        len(states) - first - 2
    ), states
    assert BOGIE_RELEASE not in [s[2] for s in states], states
    assert abs(follow[first] / 65536 - (15.3 - v * TICK)) < 0.01, follow


def test_a_runaway_from_the_full_application_needs_a_quarter_of_the_lowest_target() -> None:
    """modulate on crafted ticks: wheelset 0 decelerates 0.2 m/s per tick faster than
    v_est (twice slide_decel's 0.1 m/s per tick).  At 0.5 % creep (above a quarter of
    the 1.5 % minimum target, 0.375 %, below half of it, 0.75 %) that is a runaway of
    a bogie at the full application, not of one that modulates; at 0.3 % it is
    neither, and at 0.8 % both."""
    from firmware.adaptive import modulate
    from firmware.slide_logic import BOGIE_FILL, BOGIE_HOLD, BOGIE_RELEASE

    def decide(creep_pct: float, modulating: int) -> int:
        st, creep = _runaway_state(creep_pct)
        st.mod_active[0], st.filled[0] = modulating, 1
        st.p_est[0] = round((3.6 if modulating == 0 else 2.0) * 65536)
        st.hold_len[0] = 16
        lim = st.target[0] + st.learned_margin  # 4.5 %: every creep here is below it
        return modulate(st, 0, creep, 0, lim, 1)

    assert decide(0.5, 0) == BOGIE_RELEASE
    assert decide(0.5, 1) == BOGIE_HOLD  # modulating, no runaway: a hold tick
    assert decide(0.3, 0) == BOGIE_FILL
    assert decide(0.3, 1) == BOGIE_HOLD
    assert decide(0.8, 0) == BOGIE_RELEASE
    assert decide(0.8, 1) == BOGIE_RELEASE


def test_a_locked_wheel_is_not_taken_for_one_that_recovers() -> None:
    """modulate on crafted ticks: a modulating bogie whose wheelset 0 is far above its
    creep limit while v_est falls 0.07 m/s per tick (0.7 m/s^2, the wagon on degraded
    rail).  Locked, the wheel's speed changes by 0: 0.07 m/s per tick more than v_est,
    above reaccel's 0.05, which alone would read as recovering and hold the cylinder
    where it cannot turn.  At 99 % creep such a wheel is stalled: the bogie vents on.
    The same wheel spinning up (+0.3 m/s per tick) recovers (hold), and at 20 % creep
    a wheel decelerating less than the wagon is coming back (hold)."""
    from firmware.adaptive import modulate
    from firmware.slide_logic import BOGIE_HOLD, BOGIE_RELEASE

    dv_est = -round(0.07 * 65536)

    def decide(creep_pct: float, wheel_dv_mps: float) -> int:
        st, creep = _runaway_state(creep_pct)
        st.wheel_dv[0] = round(wheel_dv_mps * 65536)
        st.wheel_dv[1] = dv_est  # the partner rolls with the wagon
        st.mod_active[0], st.filled[0], st.step_count[0] = 1, 0, 5
        st.p_est[0] = round(1.5 * 65536)
        lim = st.target[0] + st.learned_margin
        return modulate(st, 0, creep, dv_est, lim, 1)

    assert decide(99.0, 0.0) == BOGIE_RELEASE
    assert decide(99.0, 0.3) == BOGIE_HOLD
    assert decide(20.0, 0.0) == BOGIE_HOLD


def test_closed_loop_alternating_rail_at_45_kmh_does_not_hold_a_locked_wheel() -> None:
    """A loaded wagon at 45 km/h on rail alternating 70 m dry and 70 m degraded
    (outside the default matrix): a bogie that comes back to the full application on
    dry rail runs onto the degraded stretch there, and at this speed its leading wheel
    locks before the cylinder can vent (a controller that reads the plant's rail and
    pressures, hil/truth_oracle.py, locks 0.6 s on this run).  Taken for recovering
    against the falling v_est, the locked wheel was held and stayed locked for 9.3 s;
    venting on until it turns, it is locked for under 2 s."""
    from hil.metrics import compute_metrics
    from hil.offline import run
    from hil.paper_controller import AdaptiveController

    sc, params = _matrix_case(speed_kmh="45", adhesion="alternating@70+70")
    res = run(params, sc, AdaptiveController.from_scenario(sc))
    m = compute_metrics(res.series, 1.0)
    assert m["stopped"] and m["locked_time_s"] < 3.0, m["locked_time_s"]


def test_a_hold_after_power_up_breaks_at_half_the_timer_until_the_timer_has_passed() -> None:
    """Bogie 0 holds at the peak from tick 3 with every reading arriving.  Within the
    safety timer of power-up (50 ticks) no reading has been missed, but none has been
    seen long enough either: a hold ends in one fill tick at half the timer less a
    tick (24 ticks out of fill: index 24, tick 27).  Past the timer the bus counts as
    clean: the next holds end at the timer's last tick (49 out of fill: index 24 + 1
    + 49 = 74, then 124).  A reading missed since power-up would give a third of the
    timer (15 ticks: the test above)."""
    v = 20.0
    got, _, _, faults = _steady(
        [v * 0.97, v * 0.97, v, v, v, v],
        153,
        {"p_est": 2.0, "p_slip": 2.2, "hold_len": 40, "step_count": 0},
    )
    fills = [i for i, g in enumerate(got) if g == FILL]
    assert faults & SAFETY_TIMER == 0
    assert all(g == HOLD for i, g in enumerate(got) if i not in fills)
    assert fills == [24, 74, 124], fills


def test_a_wheel_spinning_up_long_after_a_release_marks_the_rail_come_back() -> None:
    """modulate on crafted ticks: a modulating bogie holds at 3.0 bar (estimate) after
    a runaway at 3.1 bar, so the next step (0.1 bar or more) is above 93 % of 3.1 bar:
    a slow step, 16 hold ticks away.  Its wheelset 0 now re-accelerates: +0.1 m/s per
    tick while v_est falls 0.07 (0.17 above v_est, past reaccel's 0.05; its own
    speed rising; past rail_back_accel's 0.1 too).  Eight ticks after the last
    release no release can be acting yet, so the rail under it came back: the bogie
    holds this tick (the wheel recovers), and the next step is a quick one, after
    reapply_hold (2) hold ticks.  The same spin-up two ticks after a release is that
    release's (no change), and so is a wheel that was already spinning up on the
    tick before, and a wheel spinning up at 0.06 m/s per tick above v_est,
    recovering but slower than the rail's return."""
    from firmware.adaptive import modulate
    from firmware.slide_logic import BOGIE_FILL, BOGIE_HOLD, BOGIE_RELEASE

    dv_est = -round(0.07 * 65536)

    def bogie(since_release: int, rising_before: int) -> tuple[CoreState, list[int], int]:
        st, creep = _runaway_state(1.0)
        st.wheel_dv[0] = round(0.1 * 65536)
        st.wheel_dv[1] = dv_est
        st.mod_active[0], st.filled[0], st.step_count[0] = 1, 1, 0
        st.p_est[0], st.p_slip[0], st.hold_len[0] = round(3.0 * 65536), round(3.1 * 65536), 16
        st.prev_mode[0], st.since_release[0], st.rising[0] = (
            BOGIE_HOLD,
            since_release,
            rising_before,
        )
        return st, creep, st.target[0] + st.learned_margin

    st, creep, lim = bogie(7, 0)
    assert modulate(st, 0, creep, dv_est, lim, 1) == BOGIE_HOLD
    assert st.rail_back[0] == 1 and st.since_release[0] == 8 and st.rising[0] == 1
    st.wheel_dv[0] = dv_est  # rolling with the wagon again
    creep[0] = 0
    modes = [modulate(st, 0, creep, dv_est, lim, 1) for _ in range(4)]
    assert modes == [BOGIE_HOLD, BOGIE_HOLD, BOGIE_FILL, BOGIE_HOLD]
    assert st.rising[0] == 0
    for since, before in ((1, 0), (7, 1)):
        st, creep, lim = bogie(since, before)
        assert modulate(st, 0, creep, dv_est, lim, 1) == BOGIE_HOLD
        assert st.rail_back[0] == 0
    # A wheel coming back late from a release on uniform low rail spins up slowly: at
    # 0.6 m/s^2 above v_est (past reaccel's 0.5, below rail_back_accel's 1.0; its own
    # speed rising 0.03 m/s per tick while v_est falls 0.03) it is recovering (the
    # bogie holds) but no sign of the rail.
    st, creep, lim = bogie(7, 0)
    assert st.reacc_dv < round(0.06 * 65536) < st.back_dv, (st.reacc_dv, st.back_dv)
    slow_dv_est = -round(0.03 * 65536)
    st.wheel_dv[0], st.wheel_dv[1] = round(0.03 * 65536), slow_dv_est
    assert modulate(st, 0, creep, slow_dv_est, lim, 1) == BOGIE_HOLD
    assert st.rail_back[0] == 0 and st.rising[0] == 1
    # A release ends it.
    st, creep, lim = bogie(7, 0)
    modulate(st, 0, creep, dv_est, lim, 1)
    creep[0] = round(0.2 * 65536)  # 20 % creep, the wheel decelerating with the wagon
    st.wheel_dv[0] = dv_est
    assert modulate(st, 0, creep, dv_est, lim, 1) == BOGIE_RELEASE
    assert st.rail_back[0] == 0


def _v_est_lag(bogies_at_full: int) -> float:
    """Every wheel of a wagon decelerating at 0.95 m/s^2 from 20 m/s (two bogies at the
    full application on dry rail and one at the degraded peak decelerate a loaded wagon
    at about 0.89 m/s^2; more than the modulating bound's 0.8): bogie 0 modulates, the
    first ``bogies_at_full`` of bogies 1 and 2 are at the full application, the other
    modulates too.  Returns v_est less the wheels' measured speed after 2 s (m/s)."""
    st = init(adaptive_cal())
    encs = [
        EncoderSim(R_CAL, PPR, clock_offset_us=99_991 * j, count_offset=300 * j, v0=20.0)
        for j in range(6)
    ]
    inp, out = CoreInputs(), CoreOutputs()
    for k in range(25):
        t = 0.097 + k * TICK
        for e in encs:
            e.drive_to(t + TICK, 20.0 - 0.95 * max(0.0, t + TICK - 0.5))
        latch_into(encs, inp, [t] * 6)
        if k >= 3:
            for b in range(3):
                full = 1 <= b <= bogies_at_full
                st.mod_active[b] = 0 if full else 1
                st.p_est[b] = st.p_full if full else round(2.0 * 65536)
        step(st, inp, out)
    return (out.v_est - max(out.wheel_speed)) / 65536


def test_two_bogies_at_the_full_application_give_v_est_the_full_brakes_bound() -> None:
    """With two bogies at the full application v_est follows the wheels down at
    0.95 m/s^2 (it is their measured speed); with one, the modulating bound
    (0.8 m/s^2) holds it up, 0.15 m/s^2 x about 2 s = 0.3 m/s above them."""
    assert abs(_v_est_lag(2)) < 0.01, _v_est_lag(2)
    assert 0.2 < _v_est_lag(1) < 0.4, _v_est_lag(1)


def _back_at_full_after_s(speed_kmh: str, adhesion: str, dry_from_m: float) -> float:
    """Seconds from the rear wheelset reaching dry rail (the track position
    ``dry_from_m``) until every cylinder is within 95 % of the run's highest pressure
    (inf if never)."""
    import numpy as np

    from hil.offline import run
    from hil.paper_controller import AdaptiveController

    sc, params = _matrix_case(speed_kmh=speed_kmh, adhesion=adhesion)
    res = run(params, sc, AdaptiveController.from_scenario(sc))
    s = res.series
    x_brake = res.plant.x - res.plant.distance_since_brake  # the leading wheelset's, m
    rear = x_brake + s.x - max(params.wagon.wheelset_offset_m)
    i0 = int(np.argmax(rear >= dry_from_m))
    back = (s.p_cyl >= 0.95 * s.p_cyl.max()).all(axis=1)[i0:]
    return float(s.t[i0 + int(np.argmax(back))] - s.t[i0]) if back.any() else float("inf")


def test_closed_loop_dry_rail_after_a_low_stretch_is_braked_at_the_full_application_soon() -> None:
    """A loaded wagon leaving degraded rail for dry (a 50 m patch at 100 km/h; for good
    at 60 km/h): its wheels spin up at the pressure the low rail took, and the bogies
    step back to the full application in quick steps, about 3 s from half of it at a
    fill tick every three ticks, so within 4 s of the rear wheelset reaching dry rail.
    In slow steps, each waiting 16 hold ticks and then half as many, it took 5.9 s and
    longer than the stop."""
    assert _back_at_full_after_s("100", "patch@100+50", 150.0) < 4.0
    assert _back_at_full_after_s("60", "recovery@150", 150.0) < 4.0


def test_a_release_pulse_is_watched_on_while_it_turns_the_wheel() -> None:
    """modulate on crafted ticks: a bogie released one pulse four ticks ago (not filled
    since, step_count 4, past the two ticks a pulse is watched), its wheelset 0 at 6 %
    creep, over the 4.5 % limit but under twice it.  Decelerating 0.02 m/s per tick
    less than v_est (its creep falls: the pulse is turning it), the bogie holds on; at
    the same creep decelerating 0.02 m/s per tick more than v_est (not yet a runaway,
    which needs 0.1), the next pulse comes."""
    from firmware.adaptive import modulate
    from firmware.slide_logic import BOGIE_HOLD, BOGIE_RELEASE

    dv_est = -round(0.07 * 65536)

    def decide(rel_mps: float) -> int:
        st, creep = _runaway_state(6.0)
        st.wheel_dv[0] = dv_est + round(rel_mps * 65536)
        st.wheel_dv[1] = dv_est
        st.mod_active[0], st.filled[0], st.step_count[0] = 1, 0, 4
        st.p_est[0], st.p_slip[0], st.hold_len[0] = round(2.0 * 65536), round(2.4 * 65536), 16
        st.prev_mode[0] = BOGIE_HOLD
        lim = st.target[0] + st.learned_margin  # 4.5 %
        return modulate(st, 0, creep, dv_est, lim, 1)

    assert decide(+0.02) == BOGIE_HOLD
    assert decide(-0.02) == BOGIE_RELEASE


# --- the power-up probe ------------------------------------------------------------------------

P_ATM = 1.01325  # bar absolute


def _iso_vent_time_s(p_from_g: float, p_to_g: float, volume_l: float, c: float, b: float) -> float:
    """Seconds for a cylinder of ``volume_l`` behind a valve of ISO 6358 conductance
    ``c`` (dm^3/(s bar)) and critical ratio ``b`` to vent from ``p_from_g`` to
    ``p_to_g`` (bar gauge): dp/dt = -p phi(p_atm / p) c / V, integrated in 10 us steps."""
    p, t, h = p_from_g + P_ATM, 0.0, 1e-5
    while p > p_to_g + P_ATM:
        r = P_ATM / p
        phi = 1.0 if r <= b else math.sqrt(max(0.0, 1.0 - ((r - b) / (1.0 - b)) ** 2))
        p -= p * phi * c / volume_l * h
        t += h
    return t


def _standstill_power_up(ticks: int) -> list[list[int]]:
    """The bogie states of ``ticks`` ticks from power-up on a standing wagon: every
    reading valid, no pulse ever."""
    st = init(adaptive_cal(), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    modes = []
    for k in range(ticks):
        for j in range(6):
            inp.pulse_count[j] = 100 * j
            inp.edge_time_us[j] = 1000 * j
            inp.sample_time_us[j] = (k * 100_000 + 50_000 + 7 * j) & 0xFFFFF
            inp.valid[j] = 1
        step(st, inp, out)
        modes.append(list(out.bogie_state))
    assert st.width_violations == 0
    return modes


def test_a_standstill_power_up_vents_bogie_1_to_empty_once_and_fills_the_others() -> None:
    cal = adaptive_cal()
    # Half a table step of the full application (3.6 / 16 / 2 bar) is "empty", then
    # five more ticks: the release lasts the vent time of bogie 1's 16 L through the
    # NC valve, rounded up to ticks, plus 5.
    empty = cal.cylinder_full_bar_g / 32.0
    t_vent = _iso_vent_time_s(
        cal.cylinder_full_bar_g, empty, cal.cylinder_volume_l[0],
        cal.nc_valve_conductance_dm3_s_bar, cal.valve_critical_ratio,
    )  # fmt: skip
    expected = math.ceil(t_vent / cal.tick_period_s) + 5
    modes = _standstill_power_up(120)
    released = [k for k, m in enumerate(modes) if m[0] == BOGIE_RELEASE]
    assert released == list(range(1, 1 + len(released))), released  # one run, from tick 1
    assert abs(len(released) - expected) <= 1, (len(released), expected, t_vent)
    assert all(m[1] == BOGIE_FILL and m[2] == BOGIE_FILL for m in modes)
    assert all(m[0] == BOGIE_FILL for m in modes[released[-1] + 1 :])


def test_a_power_up_on_rolling_wheels_that_agree_within_the_band_never_probes() -> None:
    # Coasting at 20 m/s on wheels 2.9 % small and 2.9 % large (nearly the band's
    # opposite edges): the speeds agree within twice the band.
    radii = (R_CAL * 0.971, R_CAL * 1.029, R_CAL, R_CAL, R_CAL, R_CAL)
    encs, n = coast(radii, 20.0, 3.0)
    st = init(adaptive_cal(), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    for k in range(n):
        latch_into(encs, inp, [0.097 + k * TICK] * 6)
        step(st, inp, out)
        assert list(out.bogie_state) == [BOGIE_FILL] * 3, k


def test_a_power_up_on_a_wheel_beyond_twice_the_band_probes_bogie_1() -> None:
    radii = (R_CAL * 0.965, R_CAL * 1.035, R_CAL, R_CAL, R_CAL, R_CAL)  # 7 % apart
    encs, n = coast(radii, 20.0, 3.0)
    st = init(adaptive_cal(), debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    first = None
    for k in range(n):
        latch_into(encs, inp, [0.097 + k * TICK] * 6)
        step(st, inp, out)
        if first is None and out.bogie_state[0] == BOGIE_RELEASE:
            first = k
        assert out.bogie_state[1] == BOGIE_FILL and out.bogie_state[2] == BOGIE_FILL
    assert first == 2  # the first tick with measured speeds


@hs.composite
def locked_power_ups(draw: hs.DrawFn) -> tuple[float, list[int], int]:
    """(wagon speed m/s at power-up, the tick each wheelset starts to spin up, ticks)."""
    return (
        draw(hs.floats(3.0, 38.0)),
        draw(hs.lists(hs.integers(3, 60), min_size=6, max_size=6)),
        draw(hs.integers(40, 100)),
    )


@given(locked_power_ups())
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_power_up_with_every_wheel_locked_follows_the_float_reference(
    run: tuple[float, list[int], int],
) -> None:
    v0, spin, n = run
    cal = adaptive_cal(safety_timer_s=20.0, no_recovery_time_s=20.0, zero_time_s=20.0)
    st = init(cal, debug=True)
    ref = FloatAdaptive((R_CAL,) * 6, PPR, params_of(cal))
    encs = [
        EncoderSim(R_CAL, PPR, clock_offset_us=131_071 * j, count_offset=700 * j, phase=0.13 * j)
        for j in range(6)
    ]
    for k in range(1, n + 2):
        v = max(0.0, v0 - 0.05 * k)
        for j in range(6):
            creep = 1.0 if k < spin[j] else max(0.02, 1.0 - 0.2 * (k - spin[j]))
            encs[j].drive_to(k * TICK, v * (1.0 - creep))
    inp, out = CoreInputs(), CoreOutputs()
    whole = True  # every bogie compared (until a comparison lies near a threshold)
    probe_ticks = 0
    for k in range(n):
        feed_tick(encs, inp, [], k)
        step(st, inp, out)
        f = ref.step(inp.pulse_count, inp.edge_time_us, inp.sample_time_us, inp.valid)
        if k == 1:  # every bound below the cut-off on the first tick after the seed
            assert out.bogie_state[0] == BOGIE_RELEASE
        assert abs(out.v_est / 65536.0 - f.v_est) < 2e-3, k
        if ref.near or out.faults & (WHEEL_FAULTY_MASK | SAFETY_TIMER):
            whole = False
        if whole:
            assert list(out.bogie_state) == f.modes, (k, list(out.bogie_state), f.modes)
        # The probed bogie's release depends on its own pressure estimate alone, so the
        # two agree on it to the probe's end whatever the other bogies decide.
        if f.modes[0] == BOGIE_RELEASE and ref.probe == 0 or st.probe_bogie == 0:
            assert out.bogie_state[0] == f.modes[0] == BOGIE_RELEASE, k
            assert (st.probe_bogie == 0) == (ref.probe == 0), k
            probe_ticks += 1
    assert st.width_violations == 0
    assert st.probe_bogie == ref.probe == 3 and probe_ticks > 20


class _KilledAndRestarted:
    """The adaptive board killed at tick ``kill`` (the valve drivers' fallback: both
    valves de-energised, the brake applies) and restarted ``outage`` ticks later from
    init, its diameter factors loaded as from non-volatile memory."""

    def __init__(self, inner, kill: int, outage: int) -> None:  # type: ignore[no-untyped-def]
        self.inner, self.kill, self.restart = inner, kill, kill + outage
        self.tick_period_s = inner.tick_period_s

    @property
    def pulse_ms(self) -> list[int]:
        return self.inner.pulse_ms  # type: ignore[no-any-return]

    def tick(self, k: int, encoders: object, no_cmd: list[int], nc_cmd: list[int]) -> None:
        from firmware.board import Board

        if self.kill <= k < self.restart:
            no_cmd[:] = nc_cmd[:] = [0, 0, 0]
            self.inner.board.outputs.pulse_ms[:] = [0, 0, 0]
            return
        if k == self.restart:
            old = self.inner.board
            self.inner.board = Board(old.calibration)
            assert load_factors(self.inner.board.state, list(old.state.wheel_factor)) == 0
        self.inner.tick(k, encoders, no_cmd, nc_cmd)


def test_closed_loop_restart_with_every_wheel_locked_brings_the_wheels_back() -> None:
    """paper-degraded-loaded with the board dead for 1.5 s from 4 s: the full application
    locks every loaded wheel, and the restarted board reads no speed.  Without the
    power-up probe it stays below its cut-off and the wheels slide locked to
    standstill, about as far as with no WSP; with it, bogie 1's vented wheels give
    the reference and the others are released."""
    from hil.metrics import compute_metrics
    from hil.offline import run
    from hil.paper_controller import AdaptiveController
    from plant_sim.params import load_params
    from plant_sim.scenario import load_scenario

    sc = load_scenario("paper-degraded-loaded")
    params = load_params(sc.wagon)
    off = run(params, sc, None).series
    ctl = _KilledAndRestarted(AdaptiveController.from_scenario(sc), 40, 15)
    m = compute_metrics(run(params, sc, ctl).series, off.stopping_distance_m)
    # Locked to standstill the stop is within 5 % of WSP-off's and locked ~60 s.
    assert m["stopping_distance_m"] < 0.8 * off.stopping_distance_m
    assert m["locked_time_s"] < 10.0


def test_the_pressure_bound_is_the_unbraked_deceleration_plus_the_full_brakes_share() -> None:
    from firmware.adaptive import pressure_bound

    cal = adaptive_cal()
    st = init(cal, debug=True)
    third = st.p_full // 3
    st.p_est[:] = [third, third, third]
    # 0.2 + 1.2 x (1/3) = 0.6 m/s^2, over one 0.1 s tick: 0.06 m/s in Q16.16
    assert abs(pressure_bound(st) - 0.06 * 65536) <= 2
    st.p_est[:] = [0, 0, 0]
    assert abs(pressure_bound(st) - 0.02 * 65536) <= 1
    st.p_est[:] = [st.p_full] * 3
    assert abs(pressure_bound(st) - 0.14 * 65536) <= 1


class _SpeedWatch:
    """The adaptive controller, recording per tick (plant speed, v_est) in m/s."""

    def __init__(self, inner) -> None:  # type: ignore[no-untyped-def]
        self.inner = inner
        self.tick_period_s = inner.tick_period_s
        self.seen: list[tuple[float, float]] = []
        self.plant = None

    @property
    def pulse_ms(self) -> list[int]:
        return self.inner.pulse_ms  # type: ignore[no-any-return]

    def attach(self, plant) -> None:  # type: ignore[no-untyped-def]
        self.plant = plant

    def tick(self, k: int, encoders: object, no_cmd: list[int], nc_cmd: list[int]) -> None:
        self.inner.tick(k, encoders, no_cmd, nc_cmd)
        st = self.inner.board.state
        if st.v_est_ready:
            self.seen.append((self.plant.v, st.v_est / 65536.0))  # type: ignore[attr-defined]


def test_closed_loop_every_wheelset_sliding_together_does_not_drag_v_est_far_down() -> None:
    """An empty wagon from 140 km/h on degraded*0.4 (beyond-programme's ca1945585348):
    it decelerates 0.2-0.3 m/s^2, a third of the modulating bound, and its six
    wheelsets slide together.  With the bound alone v_est read up to 56 % below the
    wagon (33.8 s more than 5 % below); the pressure bound keeps it within 20 %."""
    from hil.offline import run
    from hil.paper_controller import AdaptiveController

    sc, params = _matrix_case(speed_kmh="140", load="empty", adhesion="degraded*0.4")
    watch = _SpeedWatch(AdaptiveController.from_scenario(sc))
    run(params, sc, watch)
    under = [(v - ve) / v for v, ve in watch.seen if v > 2.0]
    assert len(under) > 1000  # the stop lasts about 145 s
    assert max(under) < 0.20


def test_the_deceleration_bound_takes_the_pressure_bound_only_on_a_clean_bus() -> None:
    from firmware.adaptive import decel_bound

    st = init(adaptive_cal(), debug=True)
    assert decel_bound(st) == st.amin_dt_ad  # nothing modulates
    st.mod_active[:] = [1, 1, 1]
    st.p_est[:] = [0, 0, 0]
    st.clean_run = st.safety_ticks
    # 0.2 m/s^2 unbraked, over a 0.1 s tick, against the modulating bound's 0.8
    assert abs(decel_bound(st) + 0.02 * 65536) <= 1
    st.clean_run = st.safety_ticks - 1  # a reading missed within the safety timer
    assert decel_bound(st) == st.amin_dt_mod
    st.clean_run = st.safety_ticks
    st.mod_active[:] = [1, 0, 0]
    st.p_est[:] = [0, st.p_full, st.p_full]  # two bogies at the full application
    assert decel_bound(st) == st.amin_dt_ad
