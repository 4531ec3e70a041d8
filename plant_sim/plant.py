"""The wagon plant: brake pneumatics, wheelsets, vehicle, encoders, one integrator.

State (all SI, pressures absolute in Pa unless named `_g` for gauge):
vehicle speed and distance; per wheelset angular speed and angle; per bogie the
distributor/weighing-valve output pressure, the cylinder air mass, the NO and NC
valve positions (eq 10); per distributor the auxiliary reservoir air mass; the MBP
pressure.

Integrator, fixed step h (scenario `run.time_step_s`):
- wheelsets: backward (implicit) Euler on omega, because the creep dynamics are
  stiff (time constant of a few ms at speed, far less near standstill). Each
  wheelset's implicit equation is solved by Newton's method inside a bracket, with
  the Polach force and its analytic slope dF/ds from `plant_sim.adhesion.creep_law`.
  The block brake is a friction torque: it can stop a wheel, never turn it backwards.
- creep is regularised: s = (v - omega R) / max(v, v_reg), v_reg from the parameters.
- valve lags, MBP and distributor responses: exact exponential updates.
- air masses: explicit Euler with flows clipped so a step never carries a volume
  past the pressure it flows toward; every kilogram leaving one place arrives in
  another or is counted as vented, so air mass is conserved to rounding.
- vehicle: explicit Euler (its time constant is seconds), trapezoidal distance.
At standstill the last step is cut at the zero crossing of v.

In `ideal` mode there are no valves and no wheel slide: each wheelset rolls with the
vehicle and its force is min(brake demand less what decelerates its own rotation,
peak adhesion at the current speed), the physical limit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from plant_sim import pneumatics as pn
from plant_sim.adhesion import (
    ContactPatch,
    ForceAndSlope,
    PeakTable,
    contact_patch,
    creep_law,
    peak_table,
)
from plant_sim.encoder import EncoderBank
from plant_sim.params import (
    BOGIE_OF_WHEELSET,
    G_MPS2,
    N_BOGIES,
    N_WHEELSETS,
    PolachSet,
    WagonParams,
)
from plant_sim.scenario import Scenario

BAR = pn.BAR


class _WheelsetLaw(NamedTuple):
    """A wheelset's (two wheels') creep law on one rail condition, as the Newton solve
    unpacks it: mu0 for the bracket, then (force, slope) of creep and speed."""

    mu0: float
    force_and_slope: ForceAndSlope

    @classmethod
    def of(cls, p: PolachSet, patch: ContactPatch) -> _WheelsetLaw:
        return cls(p.mu0, creep_law(p, patch, wheels=2))


class Plant:
    """One braking run of the wagon. Call `step()` until `done`."""

    def __init__(self, params: WagonParams, scenario: Scenario, ideal: bool = False) -> None:
        self.params = params
        self.scenario = scenario
        self.ideal = ideal
        run = scenario.run
        self.h = run.time_step_s
        self.n = 0
        self.t = 0.0
        self.n_brake = int(round(scenario.brake.start_s / self.h))
        self.n_sample = int(round(scenario.encoders.sample_period_s / self.h))
        self.n_max = int(round(run.max_time_s / self.h))
        air = params.air
        self.temp_k = air.temperature_k
        self.p_atm = air.atmosphere_bar_a * BAR
        self.rt = pn.R_AIR * air.temperature_k

        # Vehicle
        self.mass = params.wagon.mass_kg
        self._res_a_mps2 = params.resistance.a_mps2
        self._res_c_per_m = params.resistance.c_per_m
        self.v = scenario.initial_speed_mps
        self.x = 0.0
        self.x_brake = 0.0
        self.stopped = False
        self.t_stop = math.nan
        self.accel = 0.0

        # Wheelsets: true radius per wheelset comes from the scenario's encoders
        # block (wheels differ in diameter in service); the wagon's radius is nominal.
        self.radius = list(scenario.encoders.wheel_radius_m)
        self.inertia = params.wagon.wheelset_inertia_kgm2
        # Each wheelset's rotating mass J / R^2 [kg]: what eq (3) adds to the wagon's
        # mass while it rolls (the ideal mode's rail force).
        self.rotating_mass_kg = [self.inertia / (r * r) for r in self.radius]
        self.omega = [self.v / r for r in self.radius]
        self.theta = [0.0] * N_WHEELSETS
        self.i_tot = [params.i_tot_m3(j) for j in range(N_WHEELSETS)]
        self.force = [0.0] * N_WHEELSETS  # braking force of each wheelset on the rail [N]
        self.creep = [0.0] * N_WHEELSETS
        self.newton_iterations = 0  # wheelset solver effort, for the benchmark
        self.offset_m = params.wagon.wheelset_offset_m
        wheel_load = self.mass * G_MPS2 / (2 * N_WHEELSETS)
        self.patch = contact_patch(params.contact, wheel_load)
        self.v_reg = params.contact.creep_regularisation_speed_mps
        self.stretches = scenario.adhesion.stretches()
        self.polach = {c: scenario.adhesion.scaled(params.polach(c)) for c in ("dry", "degraded")}
        self._laws = {c: _WheelsetLaw.of(p, self.patch) for c, p in self.polach.items()}
        # one rail condition everywhere: skip the per-wheelset track lookup
        self._single_law = (
            self._laws[self.stretches[0].condition] if len(self.stretches) == 1 else None
        )
        # Peak adhesion per rail condition against speed: the ideal mode's limit, built
        # at once for it and on the first peak_adhesion_n call otherwise.
        self.peaks: dict[str, PeakTable] = self._peak_tables() if ideal else {}

        # Brake pipe and distributors
        bp = params.brake_pipe
        self.mbp_g = bp.running_bar_g * BAR
        self._mbp_running_g = bp.running_bar_g * BAR
        # The MBP target once braking, when it is constant (a profile is not): gauge Pa
        self._mbp_command_g = {
            "none": self._mbp_running_g,
            "emergency": bp.emergency_bar_g * BAR,
            "full_service": bp.full_service_bar_g * BAR,
        }.get(scenario.brake.command)
        regime = (
            params.distributor.regime_p
            if scenario.brake.regime == "P"
            else params.distributor.regime_g
        )
        self.tau_fill = pn.fill_time_constant_s(regime.fill_time_s)
        self.tau_release = pn.release_time_constant_s(regime.release_time_s)
        dist = params.distributor
        self.wv_limit_g = [
            pn.weighing_valve_limit_bar_g(m, dist.weighing_full_mass_kg, dist.cylinder_max_bar_g)
            * BAR
            for m in params.wagon.bogie_mass_kg
        ]
        self.p_wv_g = [0.0] * N_BOGIES  # distributor + weighing valve output, gauge

        # Air volumes
        self.v_cyl = [params.bogie_cylinder_volume_m3(b) for b in range(N_BOGIES)]
        self.v_aux = [v * 1e-3 for v in air.aux_reservoir_volume_l]
        self.dist_of = air.distributor_of_bogie
        self.m_cyl = [self.p_atm * v / self.rt for v in self.v_cyl]
        p_aux0 = air.aux_reservoir_initial_bar_g * BAR + self.p_atm
        self.m_aux = [p_aux0 * v / self.rt for v in self.v_aux]
        self.air_drawn_kg = 0.0  # taken from the auxiliary reservoirs
        self.vented_wsp_kg = 0.0  # vented by the WSP NC valves
        self.vented_dist_kg = 0.0  # vented by the distributors (brake release)
        self.recharged_kg = 0.0  # taken from the MBP into the reservoirs

        # WSP valves: commanded (w, eq 10) and actual (delta) positions
        self.w_no = [0] * N_BOGIES
        self.w_nc = [0] * N_BOGIES
        self.d_no = [0.0] * N_BOGIES
        self.d_nc = [0.0] * N_BOGIES
        self.valve_cycles = [0] * N_BOGIES  # fill -> not-fill transitions commanded
        # Per bogie, the step from which its solenoids have been out of fill (NO or NC
        # energised; None: in fill), and the longest such stretch that has ended, in
        # steps: the safety timer's truth, to the step (out_of_fill_s and
        # longest_out_of_fill_s; a pulse shorter than a tick included).
        self._out_since: list[int | None] = [None] * N_BOGIES
        self._longest_steps = [0] * N_BOGIES
        vno, vnc = params.wsp_valve.no, params.wsp_valve.nc
        self.k_no = 1.0 - math.exp(-self.h / vno.time_constant_s)
        self.k_nc = 1.0 - math.exp(-self.h / vnc.time_constant_s)
        self.iso = run.flow_model == "iso6358"
        self._valves = (vno, vnc)
        tau_apply = (
            bp.emergency_time_constant_s
            if scenario.brake.command == "emergency"
            else bp.service_time_constant_s
        )
        self._k_mbp_apply = 1.0 - math.exp(-self.h / tau_apply)
        self._k_mbp_release = 1.0 - math.exp(-self.h / bp.release_time_constant_s)
        self._k_fill = 1.0 - math.exp(-self.h / self.tau_fill)
        self._k_rel = 1.0 - math.exp(-self.h / self.tau_release)
        self._cyl_max_bar = dist.cylinder_max_bar_g

        enc = scenario.encoders
        self.encoders = EncoderBank(
            enc.pulses_per_rev, enc.count_offset, enc.clock_offset_us, enc.clock_drift_ppm
        )

    # ---- inputs -------------------------------------------------------------
    def set_valves(self, no_cmd: list[int], nc_cmd: list[int]) -> None:
        """Apply a valve command now (1 = solenoid energised), per bogie."""
        for b in range(N_BOGIES):
            no, nc = 1 if no_cmd[b] else 0, 1 if nc_cmd[b] else 0
            was_fill, fill = (self.w_no[b], self.w_nc[b]) == (0, 0), (no, nc) == (0, 0)
            if was_fill and not fill:
                self.valve_cycles[b] += 1
                self._out_since[b] = self.n
            elif fill and not was_fill:
                self._longest_steps[b] = max(self._longest_steps[b], self._out_steps(b))
                self._out_since[b] = None
            self.w_no[b] = no
            self.w_nc[b] = nc

    # ---- outputs ------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.stopped or self.n >= self.n_max

    def _out_steps(self, b: int) -> int:
        since = self._out_since[b]
        return 0 if since is None else self.n - since

    @property
    def out_of_fill_s(self) -> list[float]:
        """Per bogie, how long its solenoids have now been out of fill without a break [s]."""
        return [self._out_steps(b) * self.h for b in range(N_BOGIES)]

    @property
    def longest_out_of_fill_s(self) -> list[float]:
        """Per bogie, the longest stretch of the run so far out of fill [s]."""
        return [max(self._longest_steps[b], self._out_steps(b)) * self.h for b in range(N_BOGIES)]

    def p_cyl_g(self, b: int) -> float:
        return self.m_cyl[b] * self.rt / self.v_cyl[b] - self.p_atm

    def p_aux_g(self, d: int) -> float:
        return self.m_aux[d] * self.rt / self.v_aux[d] - self.p_atm

    def _peak_tables(self) -> dict[str, PeakTable]:
        return {c: peak_table(p, self.patch) for c, p in self.polach.items()}

    def peak_adhesion_n(self, j: int) -> float:
        """The largest braking force the rail under wheelset j offers it (both wheels)
        at the current speed [N]: the peak of its creep-force curve (the ideal mode's
        limit). The peak tables are built on the first call outside the ideal mode."""
        if not self.peaks:
            self.peaks = self._peak_tables()
        return 2.0 * self.peaks[self.condition_at(j)].at(self.v)[0]

    @property
    def air_consumed_nl(self) -> float:
        """Free air drawn from the auxiliary reservoirs, normal litres (ISO 8778 ANR)."""
        return self.air_drawn_kg / pn.RHO_ANR * 1e3

    @property
    def distance_since_brake(self) -> float:
        return self.x - self.x_brake

    def total_air_kg(self) -> float:
        return sum(self.m_cyl) + sum(self.m_aux)

    # ---- models ---------------------------------------------------------------
    def mbp_target_g(self) -> float:
        if self.n < self.n_brake:
            return self._mbp_running_g
        if self._mbp_command_g is not None:
            return self._mbp_command_g
        # profile, in time since the brake command
        cmd = self.scenario.brake
        tb = self.t - cmd.start_s
        pts = cmd.profile
        if tb <= pts[0][0]:
            return pts[0][1] * BAR
        for (t0, p0), (t1, p1) in zip(pts, pts[1:], strict=False):
            if tb <= t1:
                return (p0 + (p1 - p0) * (tb - t0) / (t1 - t0)) * BAR
        return pts[-1][1] * BAR

    def condition_at(self, j: int) -> str:
        """Rail condition under wheelset j now (its track position x - offset)."""
        if len(self.stretches) == 1:
            return self.stretches[0].condition
        pos = self.x - self.offset_m[j]
        cond = self.stretches[0].condition
        for s in self.stretches:
            if pos >= s.from_m:
                cond = s.condition
        return cond

    def _valve_flow(self, which: int, p_up: float, p_down: float) -> float:
        """Mass flow [kg/s] through the fully open NO (0) or NC (1) valve, p_up > p_down."""
        v = self._valves[which]
        if self.iso:
            return pn.iso6358_mass_flow(
                v.sonic_conductance_dm3_s_bar, v.critical_pressure_ratio, p_up, p_down, self.temp_k
            )
        return pn.orifice_mass_flow(
            v.discharge_coefficient,
            v.orifice_area_mm2 * 1e-6,
            p_up,
            p_down,
            self.temp_k,
            self.p_atm / self.rt,
        )

    def _step_pneumatics(self) -> None:
        h = self.h
        bp = self.params.brake_pipe
        # MBP: first-order toward its commanded pressure
        target = self.mbp_target_g()
        if target != self.mbp_g:
            if target < self.mbp_g:
                k = self._k_mbp_apply
            else:
                k = self._k_mbp_release
            self.mbp_g += (target - self.mbp_g) * k
        p_dist = (
            pn.distributor_target_bar_g(
                self.mbp_g / BAR, bp.running_bar_g, bp.full_service_bar_g, self._cyl_max_bar
            )
            * BAR
        )
        k_fill = self._k_fill
        k_rel = self._k_rel
        valve_flow = self._valve_flow
        rt = self.rt
        p_atm = self.p_atm
        k_no, k_nc = self.k_no, self.k_nc
        dist_of, wv_limit_g, p_wv_g = self.dist_of, self.wv_limit_g, self.p_wv_g
        m_aux, v_aux, m_cyl, v_cyl = self.m_aux, self.v_aux, self.m_cyl, self.v_cyl
        w_no, w_nc, d_no, d_nc = self.w_no, self.w_nc, self.d_no, self.d_nc
        for b in range(N_BOGIES):
            d = dist_of[b]
            # Distributor + weighing valve output, never above its reservoir
            tgt = min(p_dist, wv_limit_g[b])
            p = p_wv_g[b]
            p += (tgt - p) * (k_fill if tgt > p else k_rel)
            p_aux_g = m_aux[d] * rt / v_aux[d] - p_atm
            if p > p_aux_g:
                p = max(0.0, p_aux_g)
            p_wv_g[b] = p
            # WSP valves: first-order lag on the solenoid command (eq 10)
            d_no[b] += (w_no[b] - d_no[b]) * k_no
            d_nc[b] += (w_nc[b] - d_nc[b]) * k_nc
            open_no = 1.0 - d_no[b]  # NO: normally open, closes when energised
            open_nc = d_nc[b]  # NC: normally closed, opens when energised
            cap = v_cyl[b] / rt  # kg per Pa
            p_cyl = m_cyl[b] * rt / v_cyl[b]
            p_src = p + p_atm
            dm = 0.0
            if open_no > 1e-9:
                if p_src > p_cyl:
                    flow = open_no * valve_flow(0, p_src, p_cyl) * h
                    flow = min(flow, cap * (p_src - p_cyl), m_aux[d])
                    m_aux[d] -= flow
                    self.air_drawn_kg += flow
                    dm += flow
                elif p_cyl > p_src:
                    flow = open_no * valve_flow(0, p_cyl, p_src) * h
                    flow = min(flow, cap * (p_cyl - p_src))
                    self.vented_dist_kg += flow
                    dm -= flow
            if open_nc > 1e-9 and p_cyl > p_atm:
                flow = open_nc * valve_flow(1, p_cyl, p_atm) * h
                flow = min(flow, cap * (p_cyl - p_atm) + max(0.0, dm))
                self.vented_wsp_kg += flow
                dm -= flow
            m_cyl[b] += dm
        # Reservoir recharge from the MBP through a check valve (only when MBP is higher)
        p_mbp = self.mbp_g + p_atm
        for d in range(len(m_aux)):
            p_aux = m_aux[d] * rt / v_aux[d]
            if p_mbp > p_aux:
                flow = (
                    pn.iso6358_mass_flow(
                        self.params.air.recharge_conductance_dm3_s_bar,
                        0.5,
                        p_mbp,
                        p_aux,
                        self.temp_k,
                    )
                    * h
                )
                flow = min(flow, v_aux[d] / rt * (p_mbp - p_aux))
                m_aux[d] += flow
                self.recharged_kg += flow

    def _wheel_forces_ideal(self) -> float:
        """Ideal: every wheelset rolls with the vehicle (omega R = v (1 - s), no slide)
        and delivers the most the brake and the rail allow. Returns the total force.

        A rolling wheelset's rail force follows from eq (3) with omega' = -a / R: the
        brake demand T_b / R less J a / R^2, the part of the brake torque that
        decelerates the wheelset's own rotation (a its share of the wagon's rotating
        mass, about 2.1 % of the loaded and 7.4 % of the empty wagon's), at most the
        peak adhesion force at the current speed. The deceleration a in it is the one
        those forces and the resistance give: the total is concave and decreasing in
        a, so Newton's method from a = 0 reaches its root, piecewise linear, in at
        most one step more than there are wheelsets changing side."""
        v = self.v
        mass = self.mass
        res = mass * (self._res_a_mps2 + self._res_c_per_m * v * v)
        demand = [0.0] * N_WHEELSETS
        peak = [0.0] * N_WHEELSETS
        s_peak = [0.0] * N_WHEELSETS
        k_rot = self.rotating_mass_kg
        for j in range(N_WHEELSETS):
            b = BOGIE_OF_WHEELSET[j]
            r = self.radius[j]
            demand[j] = self.i_tot[j] * max(0.0, self.p_cyl_g(b)) / r
            f_peak, s_pk = self.peaks[self.condition_at(j)].at(v)
            peak[j] = 2.0 * f_peak  # two wheels
            s_peak[j] = s_pk
        decel = 0.0
        for _ in range(N_WHEELSETS + 2):
            excess = res - mass * decel  # g(a) = sum of forces + resistance - m a
            slope = mass
            for j in range(N_WHEELSETS):
                rolling = demand[j] - k_rot[j] * decel
                if rolling < peak[j]:
                    excess += rolling
                    slope += k_rot[j]
                else:
                    excess += peak[j]
            step = excess / slope
            decel += step
            if abs(step) <= 1e-12 * (1.0 + abs(decel)):
                break
        total = 0.0
        for j in range(N_WHEELSETS):
            f = min(demand[j] - k_rot[j] * decel, peak[j])
            f_pk = peak[j]
            s = s_peak[j] * f / f_pk if f_pk > 0 else 0.0  # rising branch, linearised
            self.force[j] = f
            self.creep[j] = s
            self.omega[j] = v * (1.0 - s) / self.radius[j]
            total += f
        return total

    def _step_wheelsets(self) -> float:
        """Backward-Euler update of the six wheelsets. Returns the total braking force
        at the end of the step (applied to the vehicle).

        Each wheelset solves r(w') = w' - w - h (F(s(w')) R - T_b) / J = 0, a scalar
        root found by Newton's method inside a bracket (bisection when a Newton step
        leaves it). r is increasing in w' for Table 1's sets (the falling branch of
        the creep curve is shallow), so the root is unique. If r(0) >= 0 the block
        brake holds the wheel: w' = 0.
        """
        h = self.h
        v = self.v
        vd = v if v > self.v_reg else self.v_reg
        n_w = self.patch.wheel_load_n
        total = 0.0
        rt, p_atm = self.rt, self.p_atm
        p_cyl = [
            max(0.0, m * rt / vol - p_atm) for m, vol in zip(self.m_cyl, self.v_cyl, strict=True)
        ]
        hj = h / self.inertia
        omega = self.omega
        force = self.force
        creep = self.creep
        radius = self.radius
        i_tot = self.i_tot
        iterations = 0
        for j in range(N_WHEELSETS):
            mu0, force_and_slope = self._single_law or self._laws[self.condition_at(j)]
            r = radius[j]
            w = omega[j]
            t_b = i_tot[j] * p_cyl[BOGIE_OF_WHEELSET[j]]
            lo, hi = 0.0, w + hj * 2.7 * n_w * 2.0 * mu0 * r + 1e-9
            # predictor: explicit step with the previous force, kept inside the bracket
            x = w + hj * (force[j] * r - t_b)
            if not lo < x < hi:
                x = w
            f = 0.0
            s = 0.0
            for _ in range(40):
                iterations += 1
                s = (v - x * r) / vd
                f, df = force_and_slope(s, v)
                res = x - w - hj * (f * r - t_b)
                if res > 0.0:
                    hi = x
                else:
                    lo = x
                if -1e-8 < res < 1e-8:
                    break
                slope = 1.0 + hj * df * r * r / vd  # dr/dw'
                x_new = x - res / slope if slope > 0.0 else 0.5 * (lo + hi)
                if not lo < x_new < hi:
                    x_new = 0.5 * (lo + hi)
                if hi - lo < 1e-12:
                    break
                x = x_new
            if x <= 0.0 or lo == 0.0 and hi - lo < 1e-12:
                x = 0.0
                s = (v - 0.0) / vd
            omega[j] = x
            force[j] = f
            creep[j] = s
            total += f
        self.newton_iterations += iterations
        return total

    def step(self) -> None:
        """Advance one time step h."""
        if self.stopped or self.n >= self.n_max:  # done
            return
        h = self.h
        if self.n == self.n_brake:
            self.x_brake = self.x
        self._step_pneumatics()
        if self.ideal:
            total = self._wheel_forces_ideal()
            omega0 = list(self.omega)
        else:
            omega0 = list(self.omega)
            total = self._step_wheelsets()
        v = self.v
        decel = (total + self.mass * (self._res_a_mps2 + self._res_c_per_m * v * v)) / self.mass
        self.accel = -decel
        v_new = v - h * decel
        t0 = self.t
        if v_new <= 0.0:
            dt = v / decel if decel > 0 else h
            self.x += 0.5 * v * dt
            self.t_stop = t0 + dt
            self.v = 0.0
            self.stopped = True
            v_new = 0.0
        else:
            self.x += 0.5 * (v + v_new) * h
            self.v = v_new
        if self.ideal:
            for j in range(N_WHEELSETS):
                self.omega[j] = self.v * (1.0 - self.creep[j]) / self.radius[j]
        enc = self.encoders
        pitch = enc.pitch_rad
        pulses = enc.pulses
        every_step = enc.faulty  # injected faults see every step of every wheel
        theta = self.theta
        omega = self.omega
        for j in range(N_WHEELSETS):
            w0 = omega0[j]
            w1 = omega[j]
            th0 = theta[j]
            th1 = th0 + 0.5 * (w0 + w1) * h
            theta[j] = th1
            if th1 // pitch > pulses[j] or every_step:  # an edge in this step (cheap test)
                enc.advance(j, th0, th1, w0, w1, t0, h)
        self.n += 1
        self.t = self.n * h
        if self.n % self.n_sample == 0:
            enc.latch(self.t)
