"""An emergency stop worked out by hand, from the parameter values and the physics the
README states, to hold the plant to (never from the plant's own code or output).

The chain, from the brake command at t = 0 (every WSP valve in fill):

- main brake pipe: vents to 0 bar gauge with its time constant, in closed form
  MBP(t) = 5 exp(-t / tau_e) bar gauge;
- distributor and weighing valve: the target rises linearly with the MBP drop, 0 at
  5 bar and 3.6 bar at 3.5 bar and below (capped at 3.6 bar * bogie mass / 36 t); the
  output follows it as a first-order lag that reaches 95 % of a step in the regime's
  fill time, tau_f = fill_time / ln 20;
- brake cylinder: filled from the distributor's output through the open NO valve,
  ISO 6358 flow (sonic conductance C, critical ratio b) into the cylinder volume,
  isothermal: dp/dt = R T m' / V, m' = C p_up rho_ANR psi(p_down / p_up), psi = 1 when
  choked, sqrt(1 - ((r - b) / (1 - b))^2) above b;
- brake force at the rail, eq (4): i_tot p_cyl / R per wheelset; the wheelsets turn
  with the vehicle (dry rail, no slide), so their rotational inertia adds 6 J / R^2 to
  the mass the brake decelerates; resistance, eq (1): m (A + C v^2).

The reservoirs never limit this stop: one full application leaves 4.04 bar gauge in
the 60 L one (6.013 * 60 - 3.6 * 16 = 303.2 bar L, / 60 L = 5.053 bar abs) and 3.96 bar
gauge in the 100 L one (6.013 * 100 - 3.6 * 29 = 496.9 bar L), both above 3.6 bar.

The ODEs are integrated here by explicit Euler with a 1 ms step (ten times finer than
the plant's), which is what "by hand" means for a lag chain without a closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_sim.params import WagonParams

R_AIR = 287.05  # J/(kg K), dry air
P_ANR_PA = 1e5  # ISO 8778 / ISO 6358 reference: 100 kPa, 20 C
T_ANR_K = 293.15
BAR = 1e5


@dataclass(frozen=True, slots=True)
class HandStop:
    """The hand-worked stop: distance and time from the brake command; the time
    (from the command) at which each cylinder first reached 95 % of its limit, and the
    time the MBP reached the full-service pressure."""

    distance_m: float
    time_s: float
    t95_s: tuple[float, float, float]
    t_full_service_s: float


def _psi(r: float, b: float) -> float:
    if r <= b:
        return 1.0
    x = (r - b) / (1.0 - b)
    return math.sqrt(max(0.0, 1.0 - x * x))


def emergency_stop(
    params: WagonParams,
    v0_mps: float,
    regime: str = "P",
    dt_s: float = 0.001,
    t_max_s: float = 120.0,
) -> HandStop:
    """The stop from ``v0_mps``, every wheelset rolling with the wagon (its rotating
    mass J / R^2 decelerated with it)."""
    w, bp, dist, air = params.wagon, params.brake_pipe, params.distributor, params.air
    valve = params.wsp_valve.no
    fill_s = (dist.regime_p if regime == "P" else dist.regime_g).fill_time_s
    tau_f = fill_s / math.log(20.0)
    p_atm = air.atmosphere_bar_a * BAR
    temp = air.temperature_k
    rho_anr = P_ANR_PA / (R_AIR * T_ANR_K)
    c_si = valve.sonic_conductance_dm3_s_bar * 1e-3 / 1e5  # m^3/(s Pa)
    b_crit = valve.critical_pressure_ratio
    vol = (
        2 * air.cylinder_volume_extremity_l * 1e-3,
        air.cylinder_volume_middle_l * 1e-3,
        2 * air.cylinder_volume_extremity_l * 1e-3,
    )  # m^3: two cylinders on each extremity bogie, one on the middle one
    limit_g = [
        dist.cylinder_max_bar_g * min(1.0, m / dist.weighing_full_mass_kg) * BAR
        for m in w.bogie_mass_kg
    ]
    i_tot = (
        params.rigging.i_tot_extremity_m3,
        params.rigging.i_tot_middle_m3,
        params.rigging.i_tot_extremity_m3,
    )  # per wheelset of each bogie, two wheelsets per bogie
    m_eff = w.mass_kg + 6 * w.wheelset_inertia_kgm2 / w.wheel_radius_m**2
    span = bp.running_bar_g - bp.full_service_bar_g
    p_wv = [0.0, 0.0, 0.0]
    p_cyl = [0.0, 0.0, 0.0]  # gauge, Pa
    t95 = [math.nan, math.nan, math.nan]
    v, x, t = v0_mps, 0.0, 0.0
    t_fs = bp.emergency_time_constant_s * math.log(bp.running_bar_g / bp.full_service_bar_g)
    while v > 0.0 and t < t_max_s:
        mbp = bp.running_bar_g * math.exp(-t / bp.emergency_time_constant_s)
        frac = min(1.0, max(0.0, (bp.running_bar_g - mbp) / span))
        force = 0.0
        for b in range(3):
            target = min(frac * dist.cylinder_max_bar_g * BAR, limit_g[b])
            p_wv[b] += (target - p_wv[b]) * dt_s / tau_f
            up, down = p_wv[b] + p_atm, p_cyl[b] + p_atm
            if up > down:
                m_dot = c_si * up * rho_anr * math.sqrt(T_ANR_K / temp) * _psi(down / up, b_crit)
                p_cyl[b] = min(p_wv[b], p_cyl[b] + R_AIR * temp * m_dot / vol[b] * dt_s)
            if math.isnan(t95[b]) and p_cyl[b] >= 0.95 * limit_g[b]:
                t95[b] = t + dt_s
            force += 2 * i_tot[b] * p_cyl[b] / w.wheel_radius_m
        res = params.resistance
        decel = (force + w.mass_kg * (res.a_mps2 + res.c_per_m * v * v)) / m_eff
        if decel * dt_s >= v:  # stops within this step: v^2 / (2 decel) further
            x += v * v / (2 * decel)
            t += v / decel
            v = 0.0
            break
        x += v * dt_s - 0.5 * decel * dt_s * dt_s
        v -= decel * dt_s
        t += dt_s
    return HandStop(x, t, (t95[0], t95[1], t95[2]), t_fs)
