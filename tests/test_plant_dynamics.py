"""The plant driven step by step: standstill, air mass balance, fill regimes, eq (4)."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hand_brake import emergency_stop

from plant_sim.params import G_MPS2, N_BOGIES, N_WHEELSETS, load_params
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import BrakeCommand, Scenario, load_scenario

RHO_ANR = 1e5 / (287.05 * 293.15)  # ISO 8778 normal air, 1.188372 kg/m^3


def _scenario(name: str, **changes: object) -> Scenario:
    """A shipped scenario with top-level fields replaced (re-validated)."""
    return dataclasses.replace(load_scenario(name), **changes)  # type: ignore[arg-type]


def _finite_state(plant: Plant) -> bool:
    values = [plant.v, plant.x, plant.accel, *plant.omega, *plant.force, *plant.creep]
    values += [plant.p_cyl_g(b) for b in range(N_BOGIES)] + list(plant.theta)
    return all(math.isfinite(x) for x in values)


# ---- standstill ---------------------------------------------------------------------


@pytest.mark.parametrize("cond", ["dry", "degraded"])
@pytest.mark.parametrize("ideal", [False, True])
def test_plant_from_walking_pace_stops_with_finite_numbers(cond, ideal) -> None:
    """0.5 km/h (0.139 m/s) is allowed by the scenario and below the 0.2 m/s creep
    regularisation speed: creep is (v - omega R) / 0.2 from the first step."""
    base = load_scenario("paper-dry-loaded")
    sc = dataclasses.replace(
        base,
        initial_speed_kmh=0.5,
        adhesion=dataclasses.replace(base.adhesion, condition=cond),
        brake=BrakeCommand(command="emergency", start_s=0.0),
    )
    plant = Plant(load_params("loaded"), sc, ideal=ideal)
    v_prev = plant.v
    while not plant.done:
        plant.step()
        assert _finite_state(plant), plant.n
        assert 0.0 <= plant.v <= v_prev + 1e-12
        assert all(w >= 0.0 for w in plant.omega)
        assert all(c <= 1.0 + 1e-12 for c in plant.creep)
        v_prev = plant.v
    assert plant.stopped and plant.v == 0.0
    # Resistance alone (0.0128 m/s^2) would stop it in 10.9 s over 0.75 m. The brake,
    # worked out by hand (tests/hand_brake.py: pipe, distributor, cylinder fill, eq 4,
    # the wheelsets' inertia, ideal or not), stops it in about 1.1 s over 0.11 m, well
    # before adhesion limits anything (peak even on degraded rail, 0.08 x 196 kN, is
    # three times the 5.5 kN demanded at 1 bar). Within 2 %: the hand integration and
    # the plant's 10 ms step differ by a step's timing in a stop that short.
    hand = emergency_stop(load_params("loaded"), 0.5 / 3.6)
    assert plant.t_stop == pytest.approx(hand.time_s, rel=0.02)
    assert plant.distance_since_brake == pytest.approx(hand.distance_m, rel=0.03)


def test_wheel_at_standstill_with_regularised_creep_is_finite() -> None:
    """A held wheel at v = 0.05 m/s (below v_reg) and a wheel turning faster than the
    vehicle: one step each, no NaN, and the block brake never turns a wheel backwards."""
    sc = _scenario("paper-degraded-loaded", initial_speed_kmh=0.18)  # 0.05 m/s
    plant = Plant(load_params("loaded"), sc)
    plant.omega = [0.0, 0.0, 0.3, 0.3, 0.05 / 0.46, 1e-9]
    plant.step()
    assert _finite_state(plant)
    assert all(w >= 0.0 for w in plant.omega)
    # Creep from the regularised definition: (v - omega R) / 0.2, |.| <= v / 0.2 + ...
    for j in range(N_WHEELSETS):
        assert abs(plant.creep[j]) < 1.0


# ---- air mass balance ---------------------------------------------------------------

_PATTERN = ((0, 0), (1, 0), (1, 1), (0, 1))  # fill, hold, release, both open


def test_air_mass_is_conserved_while_valves_cycle() -> None:
    """Brake (MBP to 3.5 bar), release (MBP back to 5 bar: distributor vents, the
    reservoirs recharge), with each bogie's valves stepping through fill / hold /
    release / both-open every few steps from 1 s to 6 s: no air is made or lost."""
    brake = BrakeCommand(
        command="profile",
        start_s=0.5,
        profile=((0.0, 5.0), (0.5, 3.5), (6.0, 3.5), (7.0, 5.0)),
    )
    sc = dataclasses.replace(load_scenario("paper-degraded-loaded", max_time_s=14.0), brake=brake)
    plant = Plant(load_params("loaded"), sc)
    m_aux0 = sum(plant.m_aux)
    m_cyl0 = sum(plant.m_cyl)
    total0 = plant.total_air_kg()
    p_aux_max = max(plant.p_aux_g(d) for d in range(2))
    worst = 0.0
    while not plant.done:
        n = plant.n
        if n % 7 == 0:
            phase = n // 7
            cycling = 100 < n < 600  # then back to fill, to follow the distributor's release
            cmds = [_PATTERN[(phase + b) % 4] if cycling else (0, 0) for b in range(N_BOGIES)]
            plant.set_valves([c[0] for c in cmds], [c[1] for c in cmds])
        plant.step()
        balance = (
            plant.total_air_kg() + plant.vented_wsp_kg + plant.vented_dist_kg - plant.recharged_kg
        )
        worst = max(worst, abs(balance - total0) / total0)
        for b in range(N_BOGIES):
            assert -1e-6 <= plant.p_cyl_g(b) <= p_aux_max
    assert worst < 1e-9
    # Each sub-balance too: reservoirs lose what is drawn and gain what is recharged;
    # cylinders gain what is drawn and lose what is vented.
    assert m_aux0 - sum(plant.m_aux) == pytest.approx(
        plant.air_drawn_kg - plant.recharged_kg, rel=1e-9, abs=1e-12
    )
    assert sum(plant.m_cyl) - m_cyl0 == pytest.approx(
        plant.air_drawn_kg - plant.vented_wsp_kg - plant.vented_dist_kg, rel=1e-9, abs=1e-12
    )
    # Every path was used.
    assert plant.air_drawn_kg > 0.0
    assert plant.vented_wsp_kg > 0.0
    assert plant.vented_dist_kg > 0.0
    assert plant.recharged_kg > 0.0
    assert min(plant.valve_cycles) > 10
    # Free air in normal litres: kg / (kg/m^3) * 1000.
    assert plant.air_consumed_nl == pytest.approx(plant.air_drawn_kg / RHO_ANR * 1000, rel=1e-9)


def test_air_consumed_of_one_application_by_hand() -> None:
    """One emergency application with the valves in fill fills each cylinder volume from
    0 to 3.6 bar gauge: dm = dp V / (R T) = 3.6e5 * (16 + 13 + 16) L / 84148.71
    = 3.6e5 * 0.045 / 84148.71 = 0.192516 kg = 162.0 NL."""
    sc = load_scenario("paper-dry-loaded", max_time_s=15.0)
    plant = Plant(load_params("loaded"), sc, ideal=True)
    while not plant.done:
        plant.step()
    assert plant.air_drawn_kg == pytest.approx(0.192516, rel=1e-4)
    assert plant.air_consumed_nl == pytest.approx(162.0, rel=1e-3)


# ---- fill regimes ----------------------------------------------------------------------


def _fill_times(wagon: str, regime: str, t_max: float) -> tuple[float, list[float], Plant]:
    """Emergency, valves in fill (never set): time of MBP <= 3.5 bar, then the time each
    cylinder first reaches 95 % of 3.6 bar."""
    base = load_scenario("paper-dry-loaded", max_time_s=t_max)
    sc = dataclasses.replace(
        base, initial_speed_kmh=160.0, brake=dataclasses.replace(base.brake, regime=regime)
    )
    plant = Plant(load_params(wagon), sc, ideal=True)  # ideal: no wheel dynamics to slow it
    t35 = math.nan
    t95 = [math.nan] * N_BOGIES
    while not plant.done:
        plant.step()
        assert plant.p_cyl_g(0) <= 3.6 * BAR * (1 + 1e-9)
        if math.isnan(t35) and plant.mbp_g <= 3.5 * BAR:
            t35 = plant.t
        for b in range(N_BOGIES):
            if math.isnan(t95[b]) and plant.p_cyl_g(b) >= 0.95 * 3.6 * BAR:
                t95[b] = plant.t
    return t35, t95, plant


# The command is at 1.0 s. By hand (tests/hand_brake.py): the MBP reaches 3.5 bar at
# 0.8 s * ln(5 / 3.5) = 0.2853 s after it (the plant sees it at the end of the 10 ms
# step that crosses it: 1.29 s); the distributor output lags the target by
# tau = fill_time / ln 20, and the cylinders lag the distributor through the NO valve
# (ISO 6358, C = 10 dm^3/(s bar), b = 0.3, 16 L or 13 L). Each cylinder's 95 % time
# from the command, within 6 plant steps (the plant detects on its 10 ms grid and
# updates the distributor on the step's new MBP).


def test_fill_time_regime_p() -> None:
    t35, t95, plant = _fill_times("loaded", "P", 12.0)
    hand = emergency_stop(load_params("loaded"), 160 / 3.6, regime="P", t_max_s=12.0)
    assert hand.t_full_service_s == pytest.approx(0.8 * math.log(5 / 3.5))
    assert t35 == pytest.approx(1.0 + hand.t_full_service_s, abs=0.011)
    for b in range(N_BOGIES):
        assert t95[b] - 1.0 == pytest.approx(hand.t95_s[b], abs=0.06), b
        assert plant.p_cyl_g(b) == pytest.approx(3.6 * BAR, rel=1e-3)
    # the distributor alone would reach 95 % 4 s after a step; the ramp and the
    # cylinder fill add 0.16 s
    assert 4.0 < hand.t95_s[0] < 4.2


def test_fill_time_regime_g() -> None:
    t35, t95, _ = _fill_times("loaded", "G", 35.0)
    hand = emergency_stop(load_params("loaded"), 160 / 3.6, regime="G", t_max_s=35.0)
    assert t35 == pytest.approx(1.0 + hand.t_full_service_s, abs=0.011)
    for b in range(N_BOGIES):
        assert t95[b] - 1.0 == pytest.approx(hand.t95_s[b], abs=0.08), b
    assert 24.0 < hand.t95_s[0] < 24.2


def test_empty_wagon_settles_at_the_weighing_valve_limit() -> None:
    _, t95, plant = _fill_times("empty", "P", 20.0)
    assert all(math.isnan(t) for t in t95)  # never near 3.6 bar
    # Figure 3: tare bogie 34.3 t / 3 = 11.4333 t < 36 t: 11433.33 / 36000 * 3.6 = 1.143333 bar.
    for b in range(N_BOGIES):
        assert plant.p_cyl_g(b) / BAR == pytest.approx(1.143333, abs=1e-5)
        assert plant.p_wv_g[b] / BAR == pytest.approx(1.143333, abs=1e-5)


# ---- braking torque eq (4) and longitudinal balance eq (2) ------------------------------


def test_full_pressure_demand_is_ten_percent_of_wheelset_weight() -> None:
    params = load_params("loaded")
    weight = 20000.0 * 9.80665  # 196133 N per wheelset
    # 0.025061 m^3 * 3.6e5 Pa / 0.46 m = 19613.4 N = 0.1000 of 196133 N.
    demand_ext = params.i_tot_m3(0) * 3.6e5 / params.wagon.wheel_radius_m
    assert demand_ext / weight == pytest.approx(0.10, rel=2e-3)
    demand_mid = params.i_tot_m3(2) * 3.6e5 / params.wagon.wheel_radius_m
    assert demand_mid / demand_ext == pytest.approx(0.96, rel=1e-3)  # "differs slightly"

    # In the plant: dry rail, 3.6 bar, the ideal wheelset rolls with the wagon, so by
    # eq (3) its rail force is the demand less J a / R^2 (90 / 0.46^2 = 425.33 kg of
    # rotating mass per wheelset), and eq (2) then decelerates the wagon's 120 t plus
    # the six wheelsets' 2552.0 kg: a = (demand + resistance) / 122552 kg.
    sc = load_scenario("paper-dry-loaded", max_time_s=15.0)
    plant = Plant(params, sc, ideal=True)
    while not plant.done:
        plant.step()
    assert plant.p_cyl_g(0) == pytest.approx(3.6 * BAR, rel=1e-3)
    total = 4 * 19613.4 + 2 * 0.96 * 19613.4  # 116111 N
    v = plant.v
    decel = (total + 120000.0 * (0.0128 + 2.36e-5 * v * v)) / (120000.0 + 6 * 425.33)
    assert -plant.accel == pytest.approx(decel, rel=3e-3)
    assert plant.force[0] == pytest.approx(19613.4 - 425.33 * decel, rel=3e-3)
    assert plant.force[2] == pytest.approx(0.96 * 19613.4 - 425.33 * decel, rel=3e-3)
    assert G_MPS2 == 9.80665
