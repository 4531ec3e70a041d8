"""The in-process loop (hil.offline): the controller ticks at its own calibrated
period, and `simulate` runs a controller beside the ideal reference.

The board's core scales its timers and limits by the calibration's tick_period_s
(firmware.core.init); the loop must call it at exactly that period of plant time,
or refuse a period that is not a whole number of plant time steps.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from firmware.board import Board
from hil.offline import OffController, make_controller, run, simulate
from hil.paper_controller import PaperController, calibration_for
from hil.series import Series
from plant_sim.encoder import EncoderBank
from plant_sim.params import load_params
from plant_sim.plant import Plant
from plant_sim.scenario import Scenario, load_scenario

SYNC_MS = 100  # the paper's 10 Hz board tick, Sync's cycle time in wsp.dbc


class StepLog:
    """Wraps a controller; records the plant step number at each of its ticks."""

    def __init__(self, inner: PaperController | None = None) -> None:
        self.inner = inner
        self.plant: Plant | None = None
        self.steps: list[int] = []
        if inner is not None:
            self.tick_period_s = inner.tick_period_s

    def hook(self, plant: Plant) -> None:
        self.plant = plant

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        assert self.plant is not None and k == len(self.steps)
        self.steps.append(self.plant.n)
        if self.inner is not None:
            self.inner.tick(k, encoders, no_cmd, nc_cmd)


def _paper(sc: Scenario, tick_period_s: float) -> PaperController:
    cal = dataclasses.replace(calibration_for(sc), tick_period_s=tick_period_s)
    return PaperController(Board(cal))


def _locks(s: Series) -> bool:
    """A wheelset turns slower than a tenth of the wagon's speed while above 1 m/s."""
    moving = s.v > 1.0
    return bool((s.wheel_speed[moving] < 0.1 * s.v[moving, None]).any())


def _ticks(sc: Scenario, ctl: StepLog) -> list[int]:
    res = run(load_params(sc.wagon), sc, ctl, plant_hook=ctl.hook)  # type: ignore[arg-type]
    assert res.ticks == len(ctl.steps) > 10
    return ctl.steps


def test_default_tick_is_the_sync_period() -> None:
    sc = load_scenario("paper-dry-loaded")
    assert PaperController.from_scenario(sc).tick_period_s == SYNC_MS / 1000
    assert OffController.tick_period_s == SYNC_MS / 1000


def test_controller_without_a_period_ticks_at_the_sync_period() -> None:
    sc = load_scenario("paper-dry-loaded", max_time_s=3.0, time_step_s=0.005)
    steps_per_tick = SYNC_MS // 5  # 5 ms steps
    steps = _ticks(sc, StepLog())
    assert steps == [k * steps_per_tick for k in range(len(steps))]


@pytest.mark.parametrize(("tick_ms", "step_ms"), [(50, 10), (200, 10), (15, 5)])
def test_loop_ticks_at_the_calibrated_period(tick_ms: int, step_ms: int) -> None:
    sc = load_scenario("paper-degraded-loaded", max_time_s=4.0, time_step_s=step_ms / 1000)
    pc = _paper(sc, tick_ms / 1000)
    assert pc.board.state.tick_us == tick_ms * 1000  # the core's own view of its tick
    steps = _ticks(sc, StepLog(pc))
    assert steps == [k * (tick_ms // step_ms) for k in range(len(steps))]
    assert len(steps) == math.ceil(4000 / tick_ms)  # ticks at 0, T, 2T, ... before 4 s


def test_paper_at_another_tick_still_protects() -> None:
    """At 20 Hz and at 5 Hz the calibrated core, ticked at its period, keeps every
    wheelset rolling on the paper's degraded rail, where `off` locks them."""
    sc = load_scenario("paper-degraded-loaded")
    params = load_params(sc.wagon)
    off = run(params, sc, None)
    assert _locks(off.series)
    for tick_s in (0.05, 0.2):
        res = run(params, sc, _paper(sc, tick_s))
        assert res.plant.stopped, tick_s
        assert not _locks(res.series), tick_s
        assert res.series.stopping_distance_m < off.series.stopping_distance_m, tick_s


def test_tick_that_is_not_a_whole_number_of_steps_is_rejected() -> None:
    sc = load_scenario("paper-dry-loaded")  # 10 ms steps
    pc = _paper(sc, 0.015)
    with pytest.raises(ValueError, match=r"timing\.tick_period_s.*run\.time_step_s") as exc:
        run(load_params(sc.wagon), sc, pc)
    assert "0.015" in str(exc.value) and "0.01 s" in str(exc.value)


def test_simulate_ideal_is_its_own_reference() -> None:
    sc = load_scenario("paper-dry-loaded")
    sim = simulate(sc, load_params(sc.wagon), "ideal")
    m = sim.metrics
    assert m["controller"] == "ideal" and m["scenario"] == "paper-dry-loaded"
    assert m["stopping_distance_m"] == m["ideal_stopping_distance_m"] > 0
    assert m["adhesion_utilisation"] == 1.0
    d_m = sim.result.series.stopping_distance_m
    assert d_m == pytest.approx(m["stopping_distance_m"], abs=5e-4)


def test_make_controller() -> None:
    sc = load_scenario("paper-dry-loaded")
    assert isinstance(make_controller("paper", sc), PaperController)
    assert make_controller("off", sc) is None and make_controller("ideal", sc) is None
    with pytest.raises(ValueError, match="'fuzzy' unknown"):
        make_controller("fuzzy", sc)


def test_sim_json_keys_are_the_metric_keys_then_the_run_description() -> None:
    """results.csv's columns are derived from these two lists: a metric added to
    compute_metrics without its key (or a description key dropped) fails here."""
    from hil.metrics import METRIC_KEYS
    from hil.offline import RUN_DESCRIPTION_KEYS, simulate
    from plant_sim.params import load_params
    from plant_sim.scenario import load_scenario

    sc = load_scenario("dry-loaded-30")
    metrics = simulate(sc, load_params(sc.wagon), "off").metrics
    assert tuple(metrics) == (*METRIC_KEYS, *RUN_DESCRIPTION_KEYS)
    assert metrics["controller"] == "off" and metrics["scenario"] == "dry-loaded-30"
