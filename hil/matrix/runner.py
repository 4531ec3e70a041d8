"""The work of one run, as a worker process does it: build the case, run, measure.

Everything a task needs travels in it (the case's axis values, the calibration as a
value), and a worker keeps nothing between tasks but the loaded wagon parameters,
so a run's result depends on its task alone, never on the worker, the executor or
the order of completion. The metrics are those of `wsp sim --json`: the same
compute_metrics on the same Series, with the same run description keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from firmware.calibration import Calibration
from hil.matrix.build import build_case, radii_text
from hil.matrix.cases import Case
from hil.metrics import compute_metrics
from hil.offline import (
    CORE_CONTROLLERS,
    RunResult,
    ValveController,
    make_controller,
    run,
    run_description,
)
from hil.paper_controller import core_controller
from plant_sim.params import WagonParams
from plant_sim.scenario import Scenario


@dataclass(frozen=True, slots=True)
class ControllerRun:
    """One controller of the matrix: `name` from hil.offline.CONTROLLERS, and for
    `paper` the calibration as a value (None: the default file) with its label as
    results.csv shows it (a file path, or a sweep's KEY=VALUE list)."""

    name: str
    calibration_label: str = ""
    calibration: Calibration | None = None


@dataclass(frozen=True, slots=True)
class IdealTask:
    case: Case
    matrix_name: str


@dataclass(frozen=True, slots=True)
class RunTask:
    case: Case
    matrix_name: str
    controller: ControllerRun
    ideal_stopping_distance_m: float


@dataclass(frozen=True, slots=True)
class RunRecord:
    """One finished run: its key (case, controller, calibration) and its metrics."""

    case_id: str
    controller: str
    calibration: str
    wheel_radius_mm: str
    metrics: dict[str, Any]


@dataclass(frozen=True, slots=True)
class IdealOutcome:
    """The ideal reference of one case: its exact distance (passed on, unrounded, to
    every controller's run of the case) and its own run's record."""

    case_id: str
    stopping_distance_m: float
    record: RunRecord


def _metrics(
    res: RunResult, ideal_m: float, sc: Scenario, params: WagonParams, controller: str
) -> dict[str, Any]:
    metrics = compute_metrics(res.series, ideal_m)
    metrics.update(run_description(sc, params, controller))
    return metrics


def _controller(ctl: ControllerRun, sc: Scenario) -> ValveController | None:
    if ctl.name in CORE_CONTROLLERS:
        return core_controller(ctl.name, sc, ctl.calibration)
    if ctl.name == "ideal":
        raise ValueError("the ideal reference runs once per case (run_ideal), not as a controller")
    return make_controller(ctl.name, sc)


def run_ideal(task: IdealTask) -> IdealOutcome:
    sc, params = build_case(task.case, task.matrix_name)
    res = run(params, sc, None, ideal=True)
    dist = res.series.stopping_distance_m
    record = RunRecord(
        task.case.id,
        "ideal",
        "",
        radii_text(sc.encoders.wheel_radius_m),
        _metrics(res, dist, sc, params, "ideal"),
    )
    return IdealOutcome(task.case.id, dist, record)


def run_controller(task: RunTask) -> RunRecord:
    sc, params = build_case(task.case, task.matrix_name)
    res = run(params, sc, _controller(task.controller, sc))
    return RunRecord(
        task.case.id,
        task.controller.name,
        task.controller.calibration_label,
        radii_text(sc.encoders.wheel_radius_m),
        _metrics(res, task.ideal_stopping_distance_m, sc, params, task.controller.name),
    )
