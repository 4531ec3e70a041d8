"""The in-process runner behind `wsp sim`: plant and controller in one loop.

The controller ticks on the encoders' latched readings (never on plant truth), once
every `tick_period_s` of plant time: the calibration's tick for `paper`, the Sync
period of the DBC (`can_dbc.SYNC_PERIOD_S`, 100 ms) for a controller that does not
say. Its valve command reaches the plant after the scenario's `valve_latency_s`.
Controllers are `off` (valves never energised), `ideal` (the physical limit: no
valves, every wheelset at min(demand, peak adhesion)), `paper` and `adaptive` (the
firmware core, through the same input conversion as the firmware process, with
firmware/calibration/paper.toml and with the default calibration), and `oracle`, a
study controller and the one exception to "never on plant truth": the truth oracle
of hil/truth_oracle.py (`study_oracle`), which reads the plant's rail, peak adhesion
and cylinder pressures and holds each bogie just below the pressure its peak takes,
with the valves' 10-30 ms fill pulses: what a WSP that knew the rail would reach with
these valves, the tick and the safety timer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from can_dbc import N_BOGIES, SYNC_PERIOD_S
from hil.metrics import compute_metrics
from hil.paper_controller import AdaptiveController, PaperController
from hil.series import Series, SeriesBuilder
from plant_sim.encoder import EncoderBank
from plant_sim.params import WagonParams
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import Scenario
from plant_sim.valve_driver import ValveDriver

CONTROLLERS = ("off", "paper", "adaptive", "ideal", "oracle")
CORE_CONTROLLERS = ("paper", "adaptive")
"""The controllers that run the firmware core (and take a calibration file)."""


class ValveController(Protocol):
    """What the loop asks of a controller once per tick.

    A controller may also have a `tick_period_s` attribute (seconds of plant time
    between two ticks, a whole number of plant time steps); without one it ticks at
    the Sync period, `SYNC_PERIOD_S`.  And a `pulse_ms` attribute: per bogie, the ms
    its last command's fill or release lasts before the bogie holds (ValveCommand
    PulseN, plant_sim.valve_driver); without one every command lasts the tick.  And an
    `attach(plant)` method, which `run` calls with the new plant before the first step:
    a study controller that reads the plant's truth (hil/truth_oracle.py, hil/tick_log.py)."""

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        """Read the latched encoder readings, write the valve command in place."""


class OffController:
    """No WSP: valves stay de-energised (fill)."""

    tick_period_s = SYNC_PERIOD_S

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        for b in range(N_BOGIES):
            no_cmd[b] = 0
            nc_cmd[b] = 0


@dataclass
class RunResult:
    series: Series
    plant: Plant
    ticks: int
    """controller ticks run (for `ideal`, the ticks a controller would have run)"""


def record(plant: Plant, rec: SeriesBuilder) -> None:
    rec.append(
        plant.t,
        plant.v,
        plant.distance_since_brake if plant.n > plant.n_brake else 0.0,
        plant.accel,
        [w * r for w, r in zip(plant.omega, plant.radius, strict=True)],
        [plant.p_cyl_g(b) / BAR for b in range(N_BOGIES)],
        [p / BAR for p in plant.p_wv_g],
        [plant.p_aux_g(d) / BAR for d in range(2)],
        plant.mbp_g / BAR,
        list(plant.w_no),
        list(plant.w_nc),
        plant.air_consumed_nl,
    )


def steps_per_tick(tick_period_s: float, scenario: Scenario) -> int:
    """Plant time steps in one controller tick; ValueError unless it is a whole number.

    The core's timers and limits are scaled by its calibrated tick (firmware.core.init),
    so the loop ticks at exactly that period or not at all."""
    h = scenario.run.time_step_s
    n = tick_period_s / h
    if round(n) < 1 or abs(n - round(n)) > 1e-6:
        raise ValueError(
            f"controller tick (calibration timing.tick_period_s) = {tick_period_s} s is not "
            f"a whole number of plant time steps (run.time_step_s = {h} s of scenario "
            f"{scenario.name}); choose a tick that the step divides, e.g. {SYNC_PERIOD_S}"
        )
    return int(round(n))


def run(
    params: WagonParams,
    scenario: Scenario,
    controller: ValveController | None,
    ideal: bool = False,
    plant_hook: Callable[[Plant], None] | None = None,
) -> RunResult:
    """Run one scenario to standstill (or max time). `controller` None means `off`.

    `plant_hook` is called with the new plant before the first step (e.g. to attach a
    plant_sim.process.EncoderFault, as the HIL plant process does)."""
    plant = Plant(params, scenario, ideal=ideal)
    if plant_hook is not None:
        plant_hook(plant)
    ctl = controller or OffController()
    attach = getattr(ctl, "attach", None)
    if attach is not None:
        attach(plant)
    h = scenario.run.time_step_s
    n_tick = steps_per_tick(getattr(ctl, "tick_period_s", SYNC_PERIOD_S), scenario)
    driver = ValveDriver(h, scenario.run.valve_latency_s)
    n_record = int(round(scenario.run.record_period_s / h))
    rec = SeriesBuilder()
    no_cmd = [0] * N_BOGIES
    nc_cmd = [0] * N_BOGIES
    k = 0
    record(plant, rec)
    while not plant.done:
        n = plant.n
        if n % n_tick == 0:
            if not ideal:
                ctl.tick(k, plant.encoders, no_cmd, nc_cmd)
                driver.command(n, no_cmd, nc_cmd, getattr(ctl, "pulse_ms", None))
            k += 1
        driver.apply_due(plant)
        plant.step()
        if plant.n % n_record == 0 or plant.done:
            record(plant, rec)
    series = Series.from_rows(
        rec.rows,
        t_brake=plant.n_brake * h,
        stopped=plant.stopped,
        t_stop=plant.t_stop,
        stopping_distance_m=plant.distance_since_brake,
    )
    return RunResult(series=series, plant=plant, ticks=k)


def make_controller(
    name: str, sc: Scenario, calibration: str | None = None
) -> ValveController | None:
    """The valve controller called `name` (one of CONTROLLERS) for scenario `sc`, or
    None for `off` and `ideal` (which `run` plays without one). `calibration` is the
    calibration file of `paper` or `adaptive` (default: firmware/calibration/paper.toml
    and firmware/calibration/default.toml)."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller {name!r} unknown; use one of {', '.join(CONTROLLERS)}")
    if name == "paper":
        return PaperController.from_scenario(sc, calibration)
    if name == "adaptive":
        return AdaptiveController.from_scenario(sc, calibration)
    if name == "oracle":
        from hil.truth_oracle import study_oracle  # it runs its stops through run()

        return study_oracle()
    return None


class Simulation(NamedTuple):
    """One `wsp sim` run: the run itself and its metrics (compute_metrics, plus the
    controller, the scenario and parameter files and the run settings)."""

    result: RunResult
    metrics: dict[str, Any]


def simulate(
    sc: Scenario,
    params: WagonParams,
    controller: str,
    calibration: str | None = None,
    instance: ValveController | None = None,
) -> Simulation:
    """Run `controller` and the ideal reference; return the run and its metrics.

    `instance` is the object to run as `controller` (e.g. a hil.tick_log.TickLog around
    it); without one, make_controller builds it."""
    ideal = run(params, sc, None, ideal=True)
    if controller == "ideal":
        res = ideal
    else:
        ctl = instance if instance is not None else make_controller(controller, sc, calibration)
        res = run(params, sc, ctl)
    metrics = compute_metrics(res.series, ideal.series.stopping_distance_m)
    metrics.update(run_description(sc, params, controller))
    return Simulation(res, metrics)


RUN_DESCRIPTION_KEYS = (
    "controller",
    "scenario",
    "scenario_file",
    "parameter_file",
    "time_step_s",
    "flow_model",
    "valve_latency_s",
)
"""The keys `run_description` adds to a run's metrics in `wsp sim --json`, in order."""


def run_description(sc: Scenario, params: WagonParams, controller: str) -> dict[str, Any]:
    """What a run was: controller, scenario and parameter files, integration settings."""
    values = (
        controller,
        sc.name,
        sc.source_path,
        params.source_path,
        sc.run.time_step_s,
        sc.run.flow_model,
        sc.run.valve_latency_s,
    )
    return dict(zip(RUN_DESCRIPTION_KEYS, values, strict=True))
