"""The truth oracle (hil/truth_oracle.py) keeps to the valves' limits it is meant to
measure: one command per tick, no hold or release reaching the safety timer, and its
wheels below the peak (never locked), and it stops shorter than WSP-off on degraded
rail; with valve pulses below the tick it fills in pulses only and holds nearer the
peak."""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

from hil.campaign import longest_out_of_fill_s
from hil.matrix.build import build_case
from hil.matrix.controllers import parse_controllers
from hil.matrix.errors import MatrixError
from hil.matrix.executors import PoolExecutor
from hil.matrix.programme import run_programme
from hil.matrix.spec import load_matrix
from hil.metrics import compute_metrics
from hil.offline import RunResult, run
from hil.truth_oracle import TruthOracle, run_oracle
from plant_sim.params import load_params
from plant_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = "paper-degraded-loaded"


@cache
def _runs(timer: bool) -> tuple[RunResult, RunResult, float]:
    sc = load_scenario(SCENARIO)
    params = load_params(sc.wagon)
    ideal = run(params, sc, None, ideal=True).series.stopping_distance_m
    return run_oracle(params, sc, safety_timer=timer), run(params, sc, None), ideal


def _longest_out_of_fill_s(res: RunResult) -> float:
    s = res.series
    return max(longest_out_of_fill_s(s.no_cmd, s.nc_cmd, s.t))


def test_the_oracle_keeps_the_wheels_rolling_within_the_safety_timer() -> None:
    oracle, off, ideal = _runs(True)
    m = compute_metrics(oracle.series, ideal)
    off_m = compute_metrics(off.series, ideal)
    assert m["stopped"] and m["locked_time_s"] == 0.0
    assert off_m["locked_time_s"] > 0.0  # the rail is one WSP-off locks on
    assert m["stopping_distance_m"] < 0.7 * off_m["stopping_distance_m"]
    assert m["adhesion_utilisation"] > 0.85
    assert max(m["valve_cycles"]) > 5  # it does modulate
    # 49 ticks out of fill at the most, then a fill tick: 4.9 s (+ one record step).
    assert 3.0 < _longest_out_of_fill_s(oracle) <= 4.9 + 0.011


def test_without_the_safety_timer_it_holds_longer_and_draws_less_air() -> None:
    timed, _, _ = _runs(True)
    free, _, _ = _runs(False)
    assert _longest_out_of_fill_s(free) > 10.0
    assert free.series.air_nl[-1] < timed.series.air_nl[-1]


def test_with_pulses_it_fills_in_pulses_and_holds_nearer_the_peak() -> None:
    sc = load_scenario(SCENARIO)
    params = load_params(sc.wagon)
    whole, _, ideal = _runs(True)
    oracle = TruthOracle(pulses=True)
    commands: set[tuple[int, int, int]] = set()
    tick = oracle.tick

    def logged_tick(k: int, encoders: object, no_cmd: list[int], nc_cmd: list[int]) -> None:
        tick(k, encoders, no_cmd, nc_cmd)  # type: ignore[arg-type]
        commands.update(zip(no_cmd, nc_cmd, oracle.pulse_ms, strict=True))

    oracle.tick = logged_tick  # type: ignore[method-assign]
    pulsed = run(params, sc, oracle)
    pulses = {ms for no, nc, ms in commands if ms != 0}
    assert pulses and pulses <= {10, 20, 30}  # ValveCommand PulseN: 10-30 ms
    assert all(no == 0 and nc == 0 for no, nc, ms in commands if ms != 0)  # fills only
    # Filled in pulses, this rail's peak is never passed: no release at all.
    assert not any(nc for _, nc, _ in commands)
    m = compute_metrics(pulsed.series, ideal)
    m_whole = compute_metrics(whole.series, ideal)
    assert m["locked_time_s"] == 0.0
    assert m["adhesion_utilisation"] > m_whole["adhesion_utilisation"]
    assert m["air_consumed_nl"] < m_whole["air_consumed_nl"]
    # 49 ticks out of fill, then a break of one 10 ms pulse: the 90 ms after it count
    # as out of fill too (+ one record step).
    assert 4.9 < _longest_out_of_fill_s(pulsed) <= 4.9 + 0.09 + 0.011


def test_the_tool_names_an_unknown_case() -> None:
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "truth_oracle_runs.py"), "--case", "nope"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0
    assert "--case nope: not in matrix en15595-like" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("margin", ["0.2", "1.5"])
def test_the_tool_refuses_a_margin_out_of_range(margin: str) -> None:
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "truth_oracle_runs.py"), "--margin", margin],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0 and f"--margin {margin}" in r.stderr


def test_wsp_sim_runs_it_as_the_oracle_controller(tmp_path: Path) -> None:
    """`wsp sim --controller oracle` is the oracle with valve pulses, 0.97 of the peak."""
    sc = load_scenario(SCENARIO)
    params = load_params(sc.wagon)
    direct = run_oracle(params, sc, 0.97, True, True).series
    out = tmp_path / "m.json"
    r = subprocess.run(
        [sys.executable, "-m", "hil.cli", "sim", "--scenario", SCENARIO]
        + ["--controller", "oracle", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    assert m["controller"] == "oracle"
    assert m["stopping_distance_m"] == round(direct.stopping_distance_m, 3)
    assert m["air_consumed_nl"] == round(direct.air_nl[-1], 2)


@pytest.mark.parametrize("option", [["--ticks", "t.csv"], ["--calibration", "x.toml"]])
def test_wsp_sim_refuses_the_cores_options_for_the_oracle(option: list[str]) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "hil.cli", "sim", "--scenario", SCENARIO]
        + ["--controller", "oracle", *option],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert r.returncode == 2
    assert f"error: {option[0]} is the firmware core's; controller 'oracle' has none" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_matrix_runs_it_beside_the_others(tmp_path: Path) -> None:
    """`wsp matrix --controller off,oracle`: one oracle row per case, the oracle's own
    figures; it takes no calibration file."""
    spec = load_matrix("smoke")
    case = next(c for c in spec.cases() if c.adhesion == "degraded")  # the oracle acts
    result = run_programme(
        spec,
        [case],
        parse_controllers("off,oracle"),
        tmp_path,
        lambda: PoolExecutor(1),
        identity={"matrix": "smoke", "sample": None},
    )
    row = next(r for r in result.rows if r["controller"] == "oracle")
    sc, params = build_case(case, "smoke")
    direct = run_oracle(params, sc, 0.97, True, True).series
    assert row["stopping_distance_m"] == round(direct.stopping_distance_m, 3)
    with pytest.raises(MatrixError, match="oracle has no calibration"):
        parse_controllers("off,oracle:x.toml")
