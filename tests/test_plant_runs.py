"""Whole braking runs through hil.offline.run: convergence in the time step and the
acceptance facts of the plant (no WSP on degraded and dry rail, the ideal limit)."""

from __future__ import annotations

import dataclasses
from functools import cache
from typing import Any

import pytest
from hand_brake import emergency_stop

from hil.metrics import compute_metrics
from hil.offline import RunResult, run
from plant_sim.params import load_params
from plant_sim.scenario import list_scenarios, load_scenario


@cache
def _run(name: str, ideal: bool, time_step_s: float = 0.01) -> RunResult:
    sc = load_scenario(name, time_step_s=time_step_s)
    return run(load_params(sc.wagon), sc, None, ideal=ideal)


def _metrics_off(name: str) -> dict[str, Any]:
    off = _run(name, False)
    ideal = _run(name, True)
    return compute_metrics(off.series, ideal.series.stopping_distance_m)


@pytest.mark.parametrize("name", ["paper-degraded-loaded", "paper-dry-loaded"])
@pytest.mark.parametrize("ideal", [False, True], ids=["off", "ideal"])
def test_stopping_distance_converges_in_time_step(name, ideal) -> None:
    coarse = _run(name, ideal, 0.01)
    fine = _run(name, ideal, 0.005)
    assert coarse.series.stopped and fine.series.stopped
    d1 = coarse.series.stopping_distance_m
    d2 = fine.series.stopping_distance_m
    assert abs(d2 - d1) / d2 < 0.005
    t1 = coarse.plant.t_stop
    t2 = fine.plant.t_stop
    assert abs(t2 - t1) / t2 < 0.005


def test_no_wsp_on_degraded_rail_locks_the_wheels() -> None:
    m = _metrics_off("paper-degraded-loaded")
    # The brake command is at 1 s; the cylinders reach 3.4 bar ~4 s later.
    assert m["first_lock_s"] is not None and 0.0 < m["first_lock_s"] < 5.0
    # Locked for most of the stop.
    assert m["locked_time_s"] > 0.6 * m["stopping_time_s"]
    assert m["adhesion_utilisation"] < 0.7
    assert m["stopping_distance_m"] > 1.4 * m["ideal_stopping_distance_m"]
    assert min(m["max_creep"]) > 0.9  # every wheelset ended up sliding
    assert m["valve_cycles"] == [0, 0, 0]


def test_no_wsp_on_dry_rail_is_near_the_limit() -> None:
    m = _metrics_off("paper-dry-loaded")
    assert m["locked_time_s"] == 0.0
    assert m["first_lock_s"] is None
    assert m["adhesion_utilisation"] > 0.95
    assert max(m["max_creep"]) < 0.05
    # About 1 m/s^2 from 100 km/h (27.8 m/s): 27.8^2 / 2 / 0.98 ~ 394 m plus the fill.
    # Worked out by hand (tests/hand_brake.py: the pipe, distributor and cylinder lags,
    # eq (4) at the rail, the six wheelsets' inertia, 6 x 90 / 0.46^2 = 2552 kg more
    # to decelerate, resistance): 446.3 m. The wheels do not slide on dry rail, so
    # the plant must agree within its own convergence in the time step (0.5 %) plus
    # the hand integration's: 1 %.
    hand = emergency_stop(load_params("loaded"), 100 / 3.6)
    assert m["stopping_distance_m"] == pytest.approx(hand.distance_m, rel=0.01)
    assert m["stopping_time_s"] == pytest.approx(hand.time_s, rel=0.01)
    # Where no wheel slides the ideal reference is this same stop: its wheelsets roll
    # with the wagon and carry their inertia (without it, the hand stop is 2 % shorter
    # and a perfect brake would score 0.98).
    assert m["ideal_stopping_distance_m"] == pytest.approx(hand.distance_m, rel=0.01)
    assert m["adhesion_utilisation"] == pytest.approx(1.0, abs=0.002)


def test_an_empty_wagon_that_does_not_slide_stops_as_the_ideal() -> None:
    """The empty wagon's six wheelsets are 6 x 90 / 0.46^2 = 2552 kg of rotating mass
    beside its 34.3 t (7.4 %): a reference without them would score a perfect brake
    0.94. On dry rail, 100 km/h, no WSP, the weighing valve's 1.143 bar: the stop by
    hand (tests/hand_brake.py) and the ideal agree with it."""
    base = load_scenario("paper-dry-loaded")
    sc = dataclasses.replace(base, wagon="empty")
    params = load_params("empty")
    off = run(params, sc, None).series
    ideal = run(params, sc, None, ideal=True).series
    m = compute_metrics(off, ideal.stopping_distance_m)
    assert m["locked_time_s"] == 0.0 and max(m["max_creep"]) < 0.05
    hand = emergency_stop(params, base.initial_speed_mps)
    assert off.stopping_distance_m == pytest.approx(hand.distance_m, rel=0.01)
    assert ideal.stopping_distance_m == pytest.approx(hand.distance_m, rel=0.01)
    assert m["adhesion_utilisation"] == pytest.approx(1.0, abs=0.003)


@pytest.mark.parametrize("name", list_scenarios())
def test_ideal_is_never_longer_than_off(name) -> None:
    ideal = _run(name, True)
    off = _run(name, False)
    assert ideal.series.stopped and off.series.stopped
    # Where no wheel slides the two are one stop integrated two ways (the off run's
    # wheels creep by a few 0.1 %, the ideal's follow the rising branch): within
    # 0.01 %, the step's rounding.
    assert ideal.series.stopping_distance_m <= off.series.stopping_distance_m * (1 + 1e-4)
    # The reference is the same brake demand: it cannot beat demand-limited braking,
    # nor brake with no pressure. At most ~1 m/s^2 (10 % of the weight, plus
    # resistance) from v0 after the ~1 s MBP/fill lag: d > v0^2 / (2 * 1.05).
    v0 = load_scenario(name).initial_speed_mps
    assert ideal.series.stopping_distance_m > v0 * v0 / (2 * 1.05)
