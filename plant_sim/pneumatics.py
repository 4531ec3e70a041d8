"""Brake pneumatics: valve flow laws, the weighing valve, the distributor target.

Pressures in function arguments are absolute [Pa] unless the name says `_gauge`.
The air is an ideal gas at constant temperature (the paper's T0 = 20 C); there is
no heat exchange, no pipe dynamics and no piston travel (the paper's constant
cylinder volume, eq 11).
"""

from __future__ import annotations

import math

R_AIR = 287.05  # J/(kg K), specific gas constant of dry air
T_ANR_K = 293.15  # ISO 8778 standard reference atmosphere: 20 C, 100 kPa
P_ANR_PA = 100_000.0
RHO_ANR = P_ANR_PA / (R_AIR * T_ANR_K)  # 1.1884 kg/m^3: density of "normal" air
BAR = 1e5

# ISO 6358 subsonic law has an infinite slope at P2/P1 -> 1; above this ratio the
# flow is taken linear in (1 - P2/P1) (Simscape's ISO 6358 orifice does the same
# above ~0.995), which keeps the cylinder ODE smooth near equilibrium.
ISO_LAMINAR_RATIO = 0.995
# Below this pressure difference the paper's sqrt(dp) law is replaced by a
# linear one of equal value at the joint, for the same reason.
ORIFICE_LAMINAR_DP_PA = 500.0


def _iso_subsonic_factor(ratio: float, b: float) -> float:
    if ratio <= b:
        return 1.0
    x = (ratio - b) / (1.0 - b)
    return math.sqrt(max(0.0, 1.0 - x * x))


def iso6358_mass_flow(
    conductance_dm3_s_bar: float, b: float, p_up_pa: float, p_down_pa: float, temp_k: float
) -> float:
    """ISO 6358 mass flow [kg/s] from p_up to p_down (both absolute), >= 0.

    Choked when p_down/p_up <= b: Q = C p_up sqrt(T_ANR/T) (standard volume flow);
    subsonic: times sqrt(1 - ((r - b)/(1 - b))^2). C in dm^3/(s bar) is converted to
    m^3/(s Pa) by 1e-3 / 1e5. Returns 0 when p_down >= p_up (call it the other way
    round for reverse flow).
    """
    if p_down_pa >= p_up_pa or p_up_pa <= 0.0:
        return 0.0
    c_si = conductance_dm3_s_bar * 1e-8
    ratio = p_down_pa / p_up_pa
    if ratio > ISO_LAMINAR_RATIO:
        phi = _iso_subsonic_factor(ISO_LAMINAR_RATIO, b) * (1.0 - ratio) / (1.0 - ISO_LAMINAR_RATIO)
    else:
        phi = _iso_subsonic_factor(ratio, b)
    return c_si * p_up_pa * RHO_ANR * math.sqrt(T_ANR_K / temp_k) * phi


def orifice_mass_flow(
    cd: float, area_m2: float, p_up_pa: float, p_down_pa: float, temp_k: float, rho_ref: float
) -> float:
    """Paper eq (12)-(13) with the units made explicit [kg/s], >= 0.

    As printed, m = Cd A / (R T0) * P_up * sqrt(P_up - P_down) does not come out in
    kg/s. Here the square root is read as sqrt(2 (P_up - P_down) / rho_ref), i.e. the
    incompressible orifice law Cd A rho_up sqrt(2 dp / rho) with the density under the
    root held at the fixed reference rho_ref [kg/m^3]. It does not choke: that is the
    paper's law, not a gas-dynamics model (use ISO 6358 for that).
    """
    dp = p_up_pa - p_down_pa
    if dp <= 0.0:
        return 0.0
    rho_up = p_up_pa / (R_AIR * temp_k)
    if dp < ORIFICE_LAMINAR_DP_PA:
        root = math.sqrt(2.0 * ORIFICE_LAMINAR_DP_PA / rho_ref) * dp / ORIFICE_LAMINAR_DP_PA
    else:
        root = math.sqrt(2.0 * dp / rho_ref)
    return cd * area_m2 * rho_up * root


def weighing_valve_limit_bar_g(
    bogie_mass_kg: float, full_mass_kg: float, max_bar_g: float
) -> float:
    """Figure 3: maximum cylinder pressure proportional to the bogie mass up to full_mass.

    The paper gives no empty-wagon pressure, so the line is taken through the
    origin (a real empty-load valve has a floor; this one has none).
    """
    return max_bar_g * min(1.0, max(0.0, bogie_mass_kg / full_mass_kg))


def distributor_target_bar_g(
    mbp_bar_g: float, running_bar_g: float, full_service_bar_g: float, max_bar_g: float
) -> float:
    """Cylinder target from the MBP drop: 0 at running pressure, max at full service.

    Linear in between (paper: "based on the MBP's pressure decrease"); a real
    distributor also has a first-stage jump and an insensitivity band, not modelled.
    """
    drop = (running_bar_g - mbp_bar_g) / (running_bar_g - full_service_bar_g)
    return max_bar_g * min(1.0, max(0.0, drop))


def fill_time_constant_s(fill_time_s: float) -> float:
    """First-order time constant that reaches 95 % of a step in fill_time_s."""
    return fill_time_s / math.log(20.0)


def release_time_constant_s(release_time_s: float) -> float:
    """Time constant that falls from 3.8 to 0.4 bar gauge in release_time_s (UIC)."""
    return release_time_s / math.log(3.8 / 0.4)
