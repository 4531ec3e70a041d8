"""The valve driver: latency, pulses that end in a hold, and what a pulse fills."""

from __future__ import annotations

import pytest

from plant_sim.params import N_BOGIES, load_params
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import load_scenario
from plant_sim.valve_driver import ValveDriver

HOLD_ALL = ([1] * N_BOGIES, [0] * N_BOGIES)


class _Valves:
    """What the driver asks of a plant: its step and set_valves, recorded."""

    def __init__(self) -> None:
        self.n = 0
        self.log: list[tuple[int, list[int], list[int]]] = []

    def set_valves(self, no: list[int], nc: list[int]) -> None:
        self.log.append((self.n, list(no), list(nc)))


def _drive(driver: ValveDriver, valves: _Valves, steps: range) -> None:
    for n in steps:
        valves.n = n
        driver.apply_due(valves)  # type: ignore[arg-type]


def test_a_pulse_ends_in_a_hold_of_that_bogie_only() -> None:
    # 10 ms steps, 20 ms latency: bogie 1 fills for 30 ms, bogie 2 holds (no pulse),
    # bogie 3 releases for 20 ms.
    d, v = ValveDriver(0.01, 0.02), _Valves()
    d.command(0, [0, 1, 1], [0, 0, 1], [30, 0, 20])
    _drive(d, v, range(12))
    assert v.log == [
        (2, [0, 1, 1], [0, 0, 1]),
        (4, [0, 1, 1], [0, 0, 0]),  # bogie 3's release over: it holds
        (5, [1, 1, 1], [0, 0, 0]),  # bogie 1's fill over: it holds
    ]


def test_a_command_without_pulses_lasts_until_the_next() -> None:
    d, v = ValveDriver(0.01, 0.0), _Valves()
    d.command(0, [0, 0, 0], [0, 0, 0])
    d.command(10, [1, 1, 1], [1, 1, 1], [0, 0, 0])
    _drive(d, v, range(20))
    assert v.log == [(0, [0, 0, 0], [0, 0, 0]), (10, [1, 1, 1], [1, 1, 1])]


def test_a_newer_command_drops_the_pulse_end_still_pending() -> None:
    d, v = ValveDriver(0.01, 0.02), _Valves()
    d.command(0, [0, 0, 0], [0, 0, 0], [30, 30, 30])  # due at 2, its end at 5
    d.command(1, [1, 1, 1], [1, 1, 1])  # due at 3: it wins over the end at 5
    _drive(d, v, range(10))
    assert v.log == [(2, [0, 0, 0], [0, 0, 0]), (3, [1, 1, 1], [1, 1, 1])]


def _cylinder_rise(pulse_ms: int) -> float:
    """bar: what one fill command with ``pulse_ms`` (0: the whole 100 ms tick) adds to
    an empty cylinder, the distributor at its full output behind the NO valve."""
    sc = load_scenario("paper-degraded-loaded")
    plant = Plant(load_params("loaded"), sc)
    d = ValveDriver(plant.h, 0.0)
    d.command(0, *HOLD_ALL)  # hold from the start: the cylinders stay empty
    t_fill = sc.brake.start_s + 8.0  # the distributor is at its full output by then
    n_fill = round(t_fill / plant.h)
    n_tick = round(0.1 / plant.h)
    while plant.n < n_fill + 3 * n_tick:
        if plant.n == n_fill:
            d.command(plant.n, [0] * N_BOGIES, [0] * N_BOGIES, [pulse_ms] * N_BOGIES)
        elif plant.n == n_fill + n_tick:
            d.command(plant.n, *HOLD_ALL)
        if plant.n == n_fill:
            p0 = plant.p_cyl_g(0) / BAR
        d.apply_due(plant)
        plant.step()
    assert p0 < 0.01
    return plant.p_cyl_g(0) / BAR - p0


def test_a_30_ms_fill_pulse_gives_three_tenths_of_a_fill_tick() -> None:
    # From an empty cylinder (1.0 bar absolute) behind the 4.6 bar absolute full
    # output the NO valve is choked (ratio 0.22 < b = 0.3): the mass flow is constant,
    # so the pressure rise is proportional to the time the valve is open, and the
    # solenoid's first-order lag gives back after the pulse what it took before it.
    tick = _cylinder_rise(0)
    pulse = _cylinder_rise(30)
    assert tick > 0.1  # a fill tick fills
    assert 0.27 < pulse / tick < 0.34


def test_the_plant_counts_time_out_of_fill_to_its_step() -> None:
    # All three bogies hold from t = 0. At 2.0 s bogie 1 gets a 20 ms fill pulse,
    # bogie 2 a whole-tick fill, bogie 3 nothing; all hold again until 5.0 s, then
    # fill. Longest stretches out of fill: bogie 1 max(2.0, 5.0 - 2.02) = 2.98 s,
    # bogie 2 max(2.0, 5.0 - 2.1) = 2.9 s, bogie 3 5.0 s.
    sc = load_scenario("paper-degraded-loaded")
    plant = Plant(load_params("loaded"), sc)
    d = ValveDriver(plant.h, 0.0)
    n_tick = round(0.1 / plant.h)
    for k in range(60):
        n = k * n_tick
        if k == 20:
            d.command(n, [0, 0, 1], [0, 0, 0], [20, 0, 0])
        elif k < 50:
            d.command(n, *HOLD_ALL)
        else:
            d.command(n, [0] * N_BOGIES, [0] * N_BOGIES)
        for _ in range(n_tick):
            d.apply_due(plant)
            plant.step()
    assert plant.longest_out_of_fill_s == pytest.approx([2.98, 2.9, 5.0], abs=1e-9)
    assert plant.out_of_fill_s == [0.0, 0.0, 0.0]  # in fill at the end
