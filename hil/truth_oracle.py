"""A study controller that knows the plant's truth: what the wagon's valves allow a WSP
that needs no estimate at all.

`TruthOracle` reads the plant itself, not the encoders: each wheelset's rail condition
and peak adhesion force at the current speed, its creep, and each bogie's cylinder
pressure. It holds every bogie just below the pressure at which its weaker wheelset's
brake demand meets the peak (eq 4: p* = F_peak R / i_tot, times ``margin``), and is
held to what the board's valves allow: one NO/NC command per bogie per 100 ms tick,
and a fill tick at the latest when a hold or release reaches the safety timer, off
below the cut-off (both from the default calibration). With ``pulses`` it may also end
a fill after 10-30 ms (ValveCommand PulseN, as the adaptive logic's steps do): it takes
the longest fill, the whole tick or a pulse, whose share of a whole tick's step (taken
as linear in the pulse, as firmware.adaptive's ``pulse_share`` does) keeps the cylinder
below the held pressure, and holds when not even the shortest pulse does; the fill that
ends a hold at the safety timer is then the shortest pulse (the timer counts any fill
tick as a break). So what it costs in air,
beyond WSP-off's, is what the valves' step and the safety timer cost any controller
that keeps the wheels below the peak; `safety_timer=False` measures it without the
timer.

What it is not: a bound on utilisation (it never goes past the peak, where the
falling branch of the creep curve is shallow and a real controller can gain a little
before it releases), nor a controller a board could run (a board has no pressure
sensor and no rail truth). Used by tools/truth_oracle_runs.py.
"""

from __future__ import annotations

from can_dbc import N_BOGIES, SYNC_PERIOD_S
from can_dbc.controller import pulse_max_ms, pulse_step_ms
from firmware.calibration import DEFAULT_PATH, load_calibration
from hil.offline import RunResult, run
from plant_sim.adhesion import PeakTable, peak_table
from plant_sim.encoder import EncoderBank
from plant_sim.params import WagonParams
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import Scenario

MARGIN = 0.97  # default fraction of p* held below (p* is the quasi-static balance)
FIRST_STEP_PA = 0.0  # before a fill tick has been seen: fill, and see its step
MIN_STEP_PA = 0.005 * BAR  # a smaller rise is not taken for a step


class TruthOracle:
    """One command per bogie per tick from the plant's truth (module doc)."""

    tick_period_s = SYNC_PERIOD_S

    def __init__(
        self, margin: float = MARGIN, safety_timer: bool = True, pulses: bool = False
    ) -> None:
        cal = load_calibration(DEFAULT_PATH)
        self.margin = margin
        tick_ms = round(self.tick_period_s * 1000)
        # Fill lengths to try, longest first (0: the whole tick), with their share of
        # a whole tick's step.
        self.fills: list[tuple[int, float]] = [(0, 1.0)]
        if pulses:
            step = pulse_step_ms()
            for ms in range(pulse_max_ms(), 0, -step):
                self.fills.append((ms, ms / tick_ms))
        self.pulse_ms = [0] * N_BOGIES
        self.cutoff_mps = cal.cutoff_speed_kmh / 3.6
        # Ticks out of fill after which the next tick must fill (the core's last
        # tick before the timer: firmware.adaptive, "a hold never reaches the timer").
        ticks = round(cal.safety_timer_s / SYNC_PERIOD_S)
        self.hold_limit = ticks - 1 if safety_timer else None
        self.plant: Plant | None = None
        self.peaks: dict[str, PeakTable] = {}
        self.out_run = [0] * N_BOGIES
        self.step_pa = [FIRST_STEP_PA] * N_BOGIES
        self.last_pa: list[float | None] = [None] * N_BOGIES
        self.filled = [True] * N_BOGIES

    def attach(self, plant: Plant) -> None:
        """The plant this controller reads (hil.offline.run calls it before the first
        step)."""
        self.plant = plant
        self.peaks = {c: peak_table(p, plant.patch) for c, p in plant.polach.items()}

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        p = self.plant
        if p is None:
            raise RuntimeError("TruthOracle.tick before attach: run it through hil.offline.run")
        for b in range(N_BOGIES):
            pc = p.p_cyl_g(b)
            last = self.last_pa[b]
            whole = self.filled[b] and self.pulse_ms[b] == 0
            if whole and last is not None and pc - last > MIN_STEP_PA:
                self.step_pa[b] = pc - last  # what one fill tick did at this pressure
            self.last_pa[b] = pc
            mode = "fill"
            pulse = 0
            if p.n >= p.n_brake and p.v >= self.cutoff_mps:
                p_star = float("inf")
                beyond = False
                for j in (2 * b, 2 * b + 1):
                    f_peak, s_peak = self.peaks[p.condition_at(j)].at(p.v)
                    p_star = min(p_star, 2.0 * f_peak * p.radius[j] / p.i_tot[j])
                    beyond = beyond or p.creep[j] > 2.0 * s_peak
                if beyond or pc > p_star:
                    mode = "release"
                else:
                    mode = "hold"
                    for ms, share in self.fills:
                        if pc + share * self.step_pa[b] <= self.margin * p_star:
                            mode, pulse = "fill", ms
                            break
                if (
                    mode != "fill"
                    and self.hold_limit is not None
                    and self.out_run[b] >= self.hold_limit
                ):
                    mode, pulse = "fill", self.fills[-1][0]
            self.filled[b] = mode == "fill"
            self.pulse_ms[b] = pulse
            self.out_run[b] = 0 if mode == "fill" else self.out_run[b] + 1
            no_cmd[b] = 0 if mode == "fill" else 1
            nc_cmd[b] = 1 if mode == "release" else 0


def run_oracle(
    params: WagonParams,
    sc: Scenario,
    margin: float = MARGIN,
    safety_timer: bool = True,
    pulses: bool = False,
) -> RunResult:
    """One stop under `TruthOracle`."""
    return run(params, sc, TruthOracle(margin, safety_timer, pulses))


def study_oracle() -> TruthOracle:
    """The study controller `oracle` of wsp sim and wsp matrix (hil.offline): the
    oracle with the valves' fill pulses, at MARGIN of the peak, with the safety timer."""
    return TruthOracle(MARGIN, safety_timer=True, pulses=True)
