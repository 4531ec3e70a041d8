"""The C core (ctypes) against the Python core on the same hypothesis-drawn inputs.

Each example is a calibration (both logics, paper and adaptive; radii, pulses per turn
down to 1, tick period, a_min, reference rank, thresholds, the adaptive logic's
learning and modulation constants and its valve pulses, debug on or off), diameter
factors loaded or not (valid, out of band, wrong length: load_factors' result compared
too) and a run of up to 250 ticks from an integer encoder model per wheelset: its own
pulse rate (0 to 4095 pulses a tick, so 12-bit count wraps and zero pulses), or all six
coasting together (radius ratios within the band, slowly braking, short slides of one
wheelset: the adaptive logic learns and modulates), 20-bit clock wraps with jitter,
locks, and readings tampered with: valid 0, 2 or 255, counts and times beyond their
widths (up to the C type's maximum), stale and repeated samples, an edge after its
sample, long gaps (re-seed) and readings of random bits.  After every step every output
field AND every field of the changing state (CoreVars) must be equal.
"""

from __future__ import annotations

import dataclasses
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from port_build import ensure_port_built

from firmware import faults as F
from firmware.calibration import Calibration, load_calibration
from firmware.core import init, load_factors, step
from firmware.state import CoreInputs, CoreOutputs, CoreState, CoreVars

CLOCK_MASK = (1 << 20) - 1
U16, U32, U8 = 0xFFFF, 0xFFFFFFFF, 0xFF


@pytest.fixture(scope="module", autouse=True)
def _built() -> None:
    ensure_port_built()


@dataclasses.dataclass(frozen=True)
class Case:
    cal: Calibration
    debug: bool
    seed: int
    n_ticks: int
    tamper: float  # probability that a reading is tampered with
    max_rate: int  # pulses per tick, upper bound of a wheelset's rate
    coast: bool = False  # all six at one vehicle rate (learning, modulation)
    factors: tuple[int, ...] | None = None  # handed to load_factors after init


@hs.composite
def cases(draw: hs.DrawFn) -> Case:
    base = load_calibration()
    radii = tuple(draw(hs.floats(0.1, 1.0)) if draw(hs.booleans()) else 0.46 for _ in range(6))
    cal = dataclasses.replace(
        base,
        wheel_radius_m=radii,
        pulses_per_rev=draw(hs.sampled_from([1, 7, 100, 100, 1000])),
        tick_period_s=draw(hs.sampled_from([0.01, 0.05, 0.1, 0.1, 0.3])),
        a_min_mps2=draw(hs.floats(-10.0, -0.01)),
        reference_rank=draw(hs.sampled_from([1, 2])),
        creep_threshold_pct=tuple(draw(hs.floats(0.01, 50.0)) for _ in range(4)),
        safety_timer_s=draw(hs.sampled_from([0.5, 2.0, 5.0])),
        zero_time_s=draw(hs.sampled_from([0.2, 2.0])),
        no_recovery_time_s=draw(hs.sampled_from([0.2, 1.0])),
        mode=draw(hs.sampled_from(["paper", "adaptive", "adaptive"])),
        factor_band_pct=draw(hs.sampled_from([0.1, 3.0, 10.0])),
        learn_settle_s=draw(hs.sampled_from([0.1, 2.0])),
        learn_time_constant_s=draw(hs.sampled_from([0.2, 3.2, 600.0])),
        learned_after_s=draw(hs.sampled_from([0.1, 1.0, 10.0])),
        a_min_mps2_adaptive=draw(hs.floats(-10.0, -0.01)),
        target_rise_pct_per_s=draw(hs.sampled_from([0.0, 1.0, 20.0])),
        slide_decel_mps2=draw(hs.sampled_from([0.2, 3.0, 50.0])),
        reaccel_mps2=draw(hs.sampled_from([0.1, 1.0])),
        rail_back_accel_mps2=draw(hs.sampled_from([0.1, 0.75, 3.0])),
        reapply_hold_ticks=draw(hs.sampled_from([0, 2, 20])),
        reapply_hold_near_ticks=draw(hs.sampled_from([0, 12, 40])),
        reapply_gap_pct=draw(hs.sampled_from([0.0, 10.0, 50.0])),
        a_min_modulating_mps2=draw(hs.floats(-10.0, -0.01)),
        a_full_application_mps2=draw(hs.sampled_from([0.1, 1.2, 10.0])),
        a_unbraked_max_mps2=draw(hs.sampled_from([0.0, 0.2, 5.0])),
        bogie_pitch_m=draw(hs.sampled_from([1.0, 15.3, 100.0])),
        anticipate_follow_margin_m=draw(hs.sampled_from([0.0, 3.0, 100.0])),
        cylinder_full_bar_g=draw(hs.sampled_from([0.5, 3.6, 10.0])),
        cylinder_volume_l=tuple(draw(hs.sampled_from([1.0, 13.0, 100.0])) for _ in range(3)),
        no_valve_conductance_dm3_s_bar=draw(hs.sampled_from([0.5, 5.0, 10.0, 100.0])),
        nc_valve_conductance_dm3_s_bar=draw(hs.sampled_from([0.5, 10.0, 100.0])),
        valve_critical_ratio=draw(hs.sampled_from([0.05, 0.3, 0.9])),
        # valve pulses, also as long as the tick or longer (the whole tick's step)
        step_pulse_ms=draw(hs.sampled_from([0, 10, 30, 100, 250])),
        quick_pulse_ms=draw(hs.sampled_from([0, 20, 50, 255])),
        break_pulse_ms=draw(hs.sampled_from([0, 10, 30, 255])),
    )
    one = 1 << 24
    factors = draw(
        hs.one_of(
            hs.none(),
            hs.lists(hs.integers(one - one // 10, one + one // 10), min_size=6, max_size=6),
            hs.lists(hs.integers(-(2**31), 2**31 - 1), min_size=0, max_size=8),
        )
    )
    return Case(
        cal=cal,
        debug=draw(hs.booleans()),
        seed=draw(hs.integers(0, 2**32)),
        n_ticks=draw(hs.integers(1, 250)),
        tamper=draw(hs.sampled_from([0.0, 0.02, 0.1, 0.5])),
        max_rate=draw(hs.sampled_from([5, 120, 600, 4095])),
        coast=draw(hs.booleans()),
        factors=None if factors is None else tuple(factors),
    )


class Wheel:
    """An integer encoder: total pulses, absolute time of the latest edge."""

    def __init__(self, rng: random.Random, max_rate: int) -> None:
        self.rng = rng
        self.max_rate = max_rate
        self.rate = rng.randint(0, max_rate)
        self.count = rng.randint(0, 1 << 20)
        self.offset = rng.randint(0, CLOCK_MASK)
        self.edge = self.offset
        self.last = (0, 0, 0)

    def read(
        self, sample_abs: int, ds: int, n: int | None = None, back: int | None = None
    ) -> tuple[int, int, int]:
        """The latched reading at sample_abs; ``n`` pulses since the last one, the latest
        ``back`` us before the sample (default: the wheelset's own rate, changing now and
        then, and a random edge time)."""
        r = self.rng
        if n is None:
            if r.random() < 0.05:  # change of pace, locks included
                self.rate = 0 if r.random() < 0.3 else r.randint(0, self.max_rate)
            n = self.rate if self.rate == 0 else max(0, self.rate + r.randint(-3, 3))
        if n > 0:
            self.count += n
            self.edge = sample_abs - (r.randint(0, ds // n) if back is None else back)
        self.last = (self.count & 0xFFF, self.edge & CLOCK_MASK, sample_abs & CLOCK_MASK)
        return self.last


def tamper(r: random.Random, reading: tuple[int, int, int], prev: tuple[int, int, int]):
    count, edge, sample = reading
    kind = r.randrange(7)
    valid = 1
    if kind == 0:
        valid = r.choice([0, 2, 255])
    elif kind == 1:
        count = r.randint(0x1000, U16)
    elif kind == 2:
        if r.random() < 0.5:
            edge = r.randint(CLOCK_MASK + 1, U32)
        else:
            sample = r.randint(CLOCK_MASK + 1, U32)
    elif kind == 3:  # stale: the previous latch again, or a sample barely advanced
        count, edge, sample = (
            prev if r.random() < 0.5 else (count, edge, (prev[2] + 1) & CLOCK_MASK)
        )
    elif kind == 4:  # the latest edge after the sample
        edge = (sample + r.randint(1, 50_000)) & CLOCK_MASK
    elif kind == 5:  # random bits
        count, edge, sample, valid = r.randint(0, U16), r.randint(0, U32), r.randint(0, U32), 1
    else:
        count = r.randint(0, 0xFFF)
    return count, edge, sample, valid


def compare(k: int, py: CoreState, out_py: CoreOutputs, c_out: CoreOutputs, c_vars: dict) -> None:
    for name in CoreOutputs.__slots__:
        a, b = getattr(out_py, name), getattr(c_out, name)
        assert a == b, f"tick {k}: output {name}: Python {a}, C {b}"
    for name in CoreVars.__slots__:
        a = getattr(py, name)
        assert a == c_vars[name], f"tick {k}: state {name}: Python {a}, C {c_vars[name]}"


def run_both(case: Case) -> set[str]:
    """Step both cores through the case; return what was reached (coverage): the fault
    bits by name, "state<N>" for each bogie state, "learned", "factor_moved",
    "target_moved", "pulsed" (a valve pulse commanded)."""
    from firmware.c_core import CCore

    py = init(case.cal, debug=case.debug)
    cc = CCore(py)
    if case.factors is not None:
        got_py = load_factors(py, list(case.factors))
        got_c = cc.load_factors(list(case.factors))
        assert got_py == got_c, f"load_factors: Python {got_py}, C {got_c}"
        compare(-1, py, CoreOutputs(), CoreOutputs(), cc.vars_of())
    inp, out_py, out_c = CoreInputs(), CoreOutputs(), CoreOutputs()
    r = random.Random(case.seed)
    wheels = [Wheel(r, case.max_rate) for _ in range(6)]
    tick_us = py.tick_us
    t = 0
    gap = [0] * 6
    seen: set[str] = set()
    # Coasting: a vehicle rate (pulses a tick, fractional) shared by all six, each
    # wheelset's own radius ratio, a slow deceleration, now and then one slides.
    veh = r.uniform(25.0, 140.0) * tick_us / 100_000
    ratio = [r.uniform(0.985, 1.015) for _ in range(6)]
    decel = r.choice([0.0, 0.0, 0.05, 0.5])
    slide = [0] * 6
    acc = [0.0] * 6
    for k in range(case.n_ticks):
        ds = tick_us + r.randint(-tick_us // 20, tick_us // 20)
        t += ds
        for j, w in enumerate(wheels):
            prev = w.last
            n = back = None
            if case.coast:
                if slide[j] == 0 and r.random() < 0.002:
                    slide[j] = r.randint(1, 8)
                depth = 0.0
                if slide[j] > 0:
                    slide[j] -= 1
                    depth = r.uniform(0.02, 0.15)
                per_tick = veh * ratio[j] * (1.0 - depth)
                acc[j] += per_tick * ds / tick_us
                n = int(acc[j])
                acc[j] -= n
                back = int(acc[j] / per_tick * tick_us) if per_tick > 0 else 0
            reading = w.read(w.offset + t, ds, n, back)
            if gap[j] == 0 and r.random() < (0.001 if case.coast else 0.01):
                gap[j] = r.randint(1, 15)  # a run of missing readings (re-seed past max_gap)
            if gap[j] > 0:
                gap[j] -= 1
                count, edge, sample, valid = (*reading, 0)
            elif r.random() < case.tamper:
                count, edge, sample, valid = tamper(r, reading, prev)
            else:
                count, edge, sample, valid = (*reading, 1)
            inp.pulse_count[j] = count
            inp.edge_time_us[j] = edge
            inp.sample_time_us[j] = sample
            inp.valid[j] = valid
        veh = max(0.0, veh - decel)
        step(py, inp, out_py)
        cc.step(inp, out_c)
        compare(k, py, out_py, out_c, cc.vars_of())
        seen.update(F.describe(out_py.faults & ~(F.WHEEL_INVALID_MASK | F.WHEEL_FAULTY_MASK)))
        seen.update(f"state{m}" for m in out_py.bogie_state)
        if py.factors_learned:
            seen.add("learned")
        if any(f != 1 << 24 for f in py.wheel_factor):
            seen.add("factor_moved")
        if any(t != py.target_init for t in py.target):
            seen.add("target_moved")
        if any(out_py.pulse_ms):
            seen.add("pulsed")
    return seen


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_c_core_equals_python_core_outputs_and_state_every_step(case: Case) -> None:
    run_both(case)


def test_the_drawn_runs_reach_the_cores_branches() -> None:
    """The generator is not vacuous: over a fixed set of cases of each logic, the paths
    above (saturation, re-seed, stale, range, jump, the safety timer; for the adaptive
    logic also learning to the end, factors clamped at the band, a moving creep target,
    HOLD and valve pulses) all occur, with both cores still equal."""
    base = load_calibration()
    rng = random.Random(7)
    need = {
        "paper": {"SATURATED", "WHEEL_RESEEDED", "WHEEL_STALE", "INPUT_RANGE", "WHEEL_JUMP",
                  "SAFETY_TIMER", "NO_VALID_WHEEL", "state0", "state1", "state3"},
        "adaptive": {"SATURATED", "WHEEL_RESEEDED", "WHEEL_STALE", "INPUT_RANGE",
                     "SAFETY_TIMER", "FACTORS_UNLEARNED", "FACTORS_REJECTED",
                     "FACTOR_OUT_OF_BAND", "learned", "factor_moved", "target_moved",
                     "state0", "state1", "state2", "state3", "pulsed"},
    }  # fmt: skip
    for mode, want in need.items():
        seen: set[str] = set()
        for i in range(40):
            coast = i % 2 == 1
            radii = tuple(rng.uniform(0.1, 1.0) for _ in range(6))
            cal = dataclasses.replace(
                base,
                mode=mode,
                pulses_per_rev=100 if coast else [1, 100, 1000][(i // 2) % 3],
                reference_rank=1 + (i // 4) % 2,
                wheel_radius_m=base.wheel_radius_m if coast else radii,
                safety_timer_s=5.0 if coast else 0.5,
                factor_band_pct=[0.1, 3.0][(i // 2) % 2],
                learn_settle_s=0.1,
                learned_after_s=1.0,
                step_pulse_ms=30 if i % 4 >= 2 else 0,
                quick_pulse_ms=20 if i % 4 >= 2 else 0,
                break_pulse_ms=30 if i % 4 >= 2 else 0,
                pulse_above_pct=[0.0, 8.0, 30.0][i % 3],
            )
            factors = ((1 << 24) + 10**7,) * 6 if i % 5 == 0 else None  # out of band
            tamper = [0.0, 0.02][(i // 2) % 2] if coast else [0.0, 0.1, 0.5][(i // 6) % 3]
            case = Case(cal, bool(i % 3), 1000 + i, 250, tamper, [120, 4095][i % 2], coast, factors)
            seen |= run_both(case)
        missing = sorted(want - seen)
        assert not missing, f"{mode}: never reached: {missing}"
