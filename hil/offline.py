"""The in-process runner behind `wsp sim`: plant and controller in one loop.

The controller ticks every 100 ms of plant time on the encoders' latched readings
(never on plant truth); its valve command reaches the plant after the scenario's
`valve_latency_s`. Controllers are `off` (valves never energised), `ideal` (the
physical limit: no valves, every wheelset at min(demand, peak adhesion)) and
`paper` (the firmware core, through the same input conversion as the firmware
process).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hil.series import Series, SeriesBuilder
from plant_sim.encoder import EncoderBank
from plant_sim.params import N_BOGIES, WagonParams
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import Scenario

CONTROLLERS = ("off", "paper", "ideal")
TICK_S = 0.1


class ValveController(Protocol):
    """What the loop asks of a controller once per tick."""

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        """Read the latched encoder readings, write the valve command in place."""


class OffController:
    """No WSP: valves stay de-energised (fill)."""

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        for b in range(N_BOGIES):
            no_cmd[b] = 0
            nc_cmd[b] = 0


@dataclass
class RunResult:
    series: Series
    plant: Plant
    ticks: int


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
    h = scenario.run.time_step_s
    n_tick = int(round(TICK_S / h))
    n_latency = int(round(scenario.run.valve_latency_s / h))
    n_record = int(round(scenario.run.record_period_s / h))
    pending: deque[tuple[int, list[int], list[int]]] = deque()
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
                pending.append((n + n_latency, list(no_cmd), list(nc_cmd)))
            k += 1
        while pending and pending[0][0] <= n:
            _, no, nc = pending.popleft()
            plant.set_valves(no, nc)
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
