"""Valve flow laws, weighing valve and distributor (plant_sim.pneumatics).

Reference values are worked out by hand from ISO 6358 (docs/physics.md), paper eq (12)-(13)
with the units made explicit, and Figure 3; the arithmetic is in the comments.
"""

from __future__ import annotations

import math

import pytest

from plant_sim import pneumatics as pn

T20 = 293.15
# Density of ANR air (ISO 8778: 100 kPa, 20 C): 1e5 / (287.05 * 293.15)
#   = 1e5 / 84148.71 = 1.188372 kg/m^3.
RHO_ANR = 1.188372


def test_anr_density() -> None:
    assert pn.RHO_ANR == pytest.approx(RHO_ANR, rel=1e-6)


def test_iso6358_choked_by_hand() -> None:
    # C = 10 dm^3/(s bar) = 10 * 1e-3 m^3 / (s * 1e5 Pa) = 1e-7 m^3/(s Pa).
    # P1 = 5 bar a, P2 = 1 bar a: r = 0.2 <= b = 0.3, choked.
    # m = 1e-7 * 5e5 * 1.188372 = 0.05941862 kg/s.
    m = pn.iso6358_mass_flow(10.0, 0.3, 5.0e5, 1.0e5, T20)
    assert m == pytest.approx(0.05941862, rel=1e-6)
    # Choked flow does not depend on P2.
    assert pn.iso6358_mass_flow(10.0, 0.3, 5.0e5, 1.5e5, T20) == pytest.approx(m, rel=1e-12)
    # Exactly at r = b still choked.
    assert pn.iso6358_mass_flow(10.0, 0.3, 5.0e5, 1.5e5 - 1e-9, T20) == pytest.approx(m)
    # Colder upstream air: times sqrt(293.15 / 273.15) = 1.035963.
    cold = pn.iso6358_mass_flow(10.0, 0.3, 5.0e5, 1.0e5, 273.15)
    assert cold == pytest.approx(0.05941862 * 1.035963, rel=1e-6)
    # Proportional to C and to P1.
    assert pn.iso6358_mass_flow(2.5, 0.3, 10.0e5, 1.0e5, T20) == pytest.approx(0.5 * m)


def test_iso6358_subsonic_by_hand() -> None:
    # P1 = 5 bar a, P2 = 3 bar a: r = 0.6 > b = 0.3;
    # x = (0.6 - 0.3) / 0.7 = 0.4285714; sqrt(1 - 0.1836735) = 0.9035079;
    # m = 0.05941862 * 0.9035079 = 0.05368519 kg/s.
    m = pn.iso6358_mass_flow(10.0, 0.3, 5.0e5, 3.0e5, T20)
    assert m == pytest.approx(0.05368519, rel=1e-6)
    # b = 0.528 (ideal nozzle), C = 1, P1 = 4.6 bar a, P2 = 4.0 bar a:
    # r = 0.8695652; x = 0.3415652 / 0.472 = 0.7236551; sqrt(1 - 0.5236767) = 0.6901618;
    # m = 1e-8 * 4.6e5 * 1.188372 * 0.6901618 = 0.003772778 kg/s.
    m2 = pn.iso6358_mass_flow(1.0, 0.528, 4.6e5, 4.0e5, T20)
    assert m2 == pytest.approx(0.003772778, rel=1e-6)


def test_iso6358_no_flow_without_pressure_drop() -> None:
    assert pn.iso6358_mass_flow(10.0, 0.3, 3.0e5, 3.0e5, T20) == 0.0
    assert pn.iso6358_mass_flow(10.0, 0.3, 3.0e5, 4.0e5, T20) == 0.0
    assert pn.iso6358_mass_flow(10.0, 0.3, 0.0, -1.0, T20) == 0.0


def test_iso6358_continuous_at_b_and_at_the_laminar_joint() -> None:
    p1 = 5.0e5
    for b in (0.2, 0.3, 0.528):
        lo = pn.iso6358_mass_flow(10.0, b, p1, p1 * (b - 1e-9), T20)
        hi = pn.iso6358_mass_flow(10.0, b, p1, p1 * (b + 1e-9), T20)
        assert hi == pytest.approx(lo, rel=1e-6)
        r = pn.ISO_LAMINAR_RATIO
        assert r == 0.995
        below = pn.iso6358_mass_flow(10.0, b, p1, p1 * (r - 1e-10), T20)
        above = pn.iso6358_mass_flow(10.0, b, p1, p1 * (r + 1e-10), T20)
        assert above == pytest.approx(below, rel=1e-5)
        # Value at the joint by hand for b = 0.3: x = 0.695 / 0.7 = 0.9928571,
        # sqrt(1 - 0.9857653) = 0.1193092.
        if b == 0.3:
            assert below == pytest.approx(0.05941862 * 0.1193092, rel=1e-5)
        # Laminar above the joint: linear in (1 - r), zero at r = 1.
        half = pn.iso6358_mass_flow(10.0, b, p1, p1 * (1.0 - 0.0025), T20)
        assert half == pytest.approx(0.5 * below, rel=1e-6)


def test_iso6358_monotone_in_downstream_pressure() -> None:
    p1 = 4.8e5
    flows = [pn.iso6358_mass_flow(10.0, 0.3, p1, p1 * k / 1000, T20) for k in range(1, 1001)]
    assert all(a >= b for a, b in zip(flows, flows[1:], strict=False))
    assert flows[-1] == 0.0


def test_orifice_by_hand() -> None:
    # Eq (12)-(13) read as m = Cd A rho_up sqrt(2 dp / rho_ref):
    # Cd = 0.8, A = 16 mm^2, P_up = 4.6 bar a, P_down = 1.0 bar a, T = 293.15 K,
    # rho_ref = 1.01325e5 / 84148.71 = 1.204118 kg/m^3 (atmosphere);
    # rho_up = 4.6e5 / 84148.71 = 5.466513 kg/m^3;
    # sqrt(2 * 3.6e5 / 1.204118) = sqrt(597947.9) = 773.2709 m/s;
    # m = 0.8 * 16e-6 * 5.466513 * 773.2709 = 0.05410682 kg/s.
    rho_ref = 1.01325e5 / (287.05 * T20)
    m = pn.orifice_mass_flow(0.8, 16e-6, 4.6e5, 1.0e5, T20, rho_ref)
    assert m == pytest.approx(0.05410682, rel=1e-6)
    # the wagon's parameters: Cd A chosen to pass the ISO model's flow at 4.6 -> 1.0 bar a:
    # ISO: 1e-7 * 4.6e5 * 1.188372 = 0.05466513 kg/s, within 1.1 %.
    iso = pn.iso6358_mass_flow(10.0, 0.3, 4.6e5, 1.0e5, T20)
    assert m == pytest.approx(iso, rel=0.015)


def test_orifice_no_flow_and_laminar_joint() -> None:
    rho_ref = 1.204119
    assert pn.orifice_mass_flow(0.8, 16e-6, 2.0e5, 2.0e5, T20, rho_ref) == 0.0
    assert pn.orifice_mass_flow(0.8, 16e-6, 2.0e5, 2.5e5, T20, rho_ref) == 0.0
    dp = pn.ORIFICE_LAMINAR_DP_PA
    p_down = 2.0e5
    below = pn.orifice_mass_flow(0.8, 16e-6, p_down + dp * (1 - 1e-9), p_down, T20, rho_ref)
    above = pn.orifice_mass_flow(0.8, 16e-6, p_down + dp * (1 + 1e-9), p_down, T20, rho_ref)
    assert above == pytest.approx(below, rel=1e-6)
    # Turbulent side by hand at dp = 500 Pa: rho_up = 200500 / 84148.71 = 2.382687;
    # sqrt(1000 / 1.204119) = 28.81810; m = 1.28e-5 * 2.382687 * 28.81810 = 8.789055e-4.
    assert above == pytest.approx(8.789055e-4, rel=1e-5)


@pytest.mark.parametrize(
    ("mass_kg", "expected_bar"),
    [
        (0.0, 0.0),
        (9000.0, 0.9),  # 9 / 36 * 3.6
        (11433.333333, 1.1433333333),  # the empty wagon's bogie: tare 34.3 t / 3
        (18000.0, 1.8),
        (36000.0, 3.6),  # the knee of Figure 3
        (40000.0, 3.6),  # the loaded wagon's bogie: capped
        (80000.0, 3.6),
    ],
)
def test_weighing_valve_curve(mass_kg, expected_bar) -> None:
    got = pn.weighing_valve_limit_bar_g(mass_kg, 36000.0, 3.6)
    assert got == pytest.approx(expected_bar, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("mbp_bar", "expected_bar"),
    [
        (5.2, 0.0),  # above running pressure: released
        (5.0, 0.0),
        (4.75, 0.6),  # 3.6 * 0.25 / 1.5
        (4.25, 1.8),  # half way
        (4.0, 2.4),  # 3.6 * 1 / 1.5
        (3.5, 3.6),
        (2.0, 3.6),
        (0.0, 3.6),  # emergency: held at the maximum
    ],
)
def test_distributor_target(mbp_bar, expected_bar) -> None:
    got = pn.distributor_target_bar_g(mbp_bar, 5.0, 3.5, 3.6)
    assert got == pytest.approx(expected_bar, rel=1e-9, abs=1e-12)


def test_fill_and_release_time_constants() -> None:
    # 95 % of a step after the fill time: tau = t / ln 20 (4 s -> 1.335 s).
    tau = pn.fill_time_constant_s(4.0)
    assert tau == pytest.approx(1.335232, rel=1e-6)
    assert 1.0 - math.exp(-4.0 / tau) == pytest.approx(0.95)
    # 3.8 bar -> 0.4 bar in the release time: tau = t / ln 9.5 = 17.5 / 2.251292 = 7.773315 s.
    tau_r = pn.release_time_constant_s(17.5)
    assert tau_r == pytest.approx(7.773315, rel=1e-6)
    assert 3.8 * math.exp(-17.5 / tau_r) == pytest.approx(0.4)
