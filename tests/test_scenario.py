"""Scenario files: every shipped scenario loads; bad files name the file and the field."""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from pathlib import Path

import pytest

from plant_sim.errors import ScenarioError
from plant_sim.params import load_params
from plant_sim.scenario import (
    SCENARIO_DIR,
    Adhesion,
    AdhesionStretch,
    BrakeCommand,
    list_scenarios,
    load_scenario,
)

DRY = SCENARIO_DIR / "paper-dry-loaded.toml"


def test_all_shipped_scenarios_load() -> None:
    names = list_scenarios()
    assert {"paper-degraded-loaded", "paper-dry-loaded", "degraded-empty"} <= set(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name  # the file's name field matches its file name
        assert sc.source_path == str(SCENARIO_DIR / f"{name}.toml")
        load_params(sc.wagon)  # its wagon exists
        assert sc.description


def test_paper_scenarios_are_the_papers() -> None:
    sc = load_scenario("paper-degraded-loaded")
    assert sc.wagon == "loaded"
    assert sc.initial_speed_kmh == 100.0
    assert sc.initial_speed_mps == pytest.approx(27.7778, rel=1e-5)
    assert sc.adhesion.stretches() == (AdhesionStretch(0.0, "degraded"),)
    assert (sc.brake.command, sc.brake.regime) == ("emergency", "P")
    assert load_scenario("paper-dry-loaded").adhesion.condition == "dry"
    drop = load_scenario("adhesion-drop-loaded").adhesion.stretches()
    assert [(s.from_m, s.condition) for s in drop] == [(0.0, "dry"), (200.0, "degraded")]


def test_run_overrides() -> None:
    sc = load_scenario("paper-dry-loaded", time_step_s=0.0025, max_time_s=12.0)
    assert sc.run.time_step_s == 0.0025
    assert sc.run.max_time_s == 12.0
    assert load_scenario("paper-dry-loaded").run.time_step_s == 0.01  # default
    with pytest.raises(ScenarioError, match=r"run\.time_step_s"):
        load_scenario("paper-dry-loaded", time_step_s="fast")
    with pytest.raises(ScenarioError, match="flow_model"):
        load_scenario("paper-dry-loaded", flow_model="magic")


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad-scenario.toml"
    p.write_text(text)
    return p


def _edit(pattern: str, repl: str) -> str:
    out, n = re.subn(pattern, repl, DRY.read_text(), count=1, flags=re.M)
    assert n == 1, pattern
    return out


@pytest.mark.parametrize(
    ("pattern", "repl", "must_contain"),
    [
        (r'^condition = "dry"$', 'condition = "icy"', ["adhesion", "icy", "dry", "degraded"]),
        (r"^wagon = .*$", "", ["wagon", "missing"]),
        (r"^initial_speed_kmh = .*$", 'initial_speed_kmh = "fast"', ["initial_speed_kmh"]),
        (r"^initial_speed_kmh = .*$", "initial_speed_kmh = -10.0", ["initial_speed_kmh"]),
        (r"^initial_speed_kmh = .*$", "initial_speed_kmh = 200.0", ["initial_speed_kmh"]),
        (r"^command = .*$", 'command = "panic"', ["brake", "panic"]),
        (r"^regime = .*$", 'regime = "R"', ["brake", "regime"]),
        (r"^\[brake\]$", "[brake]\nforce = 3", ["brake", "unknown", "force"]),
        (r"^\[adhesion\]$", "colour = 1\n[adhesion]", ["unknown", "colour"]),
        (r"^start_s = .*$", "start_s = -1.0", ["brake", "start_s"]),
        (r"^\[brake\]$", "[encoders]\npulses_per_rev = 0\n[brake]", ["encoders", "pulses_per_rev"]),
        (
            r"^\[brake\]$",
            "[encoders]\nwheel_radius_m = [0.46]\n[brake]",
            ["encoders.wheel_radius_m", "6"],
        ),
        (
            r"^\[brake\]$",
            '[encoders]\ncount_offset = [0, 1, 2, 3, 4, "5"]\n[brake]',
            ["encoders.count_offset[5]", "integer"],
        ),
        (
            r'^condition = "dry"$',
            'condition = "dry"\nprofile = [{ from_m = 0.0, condition = "dry" }]',
            ["adhesion", "exactly one"],
        ),
        (
            r'^condition = "dry"$',
            'profile = [{ from_m = 5.0, condition = "dry" }]',
            ["adhesion", "from_m = 0"],
        ),
        (
            r'^condition = "dry"$',
            'profile = [{ from_m = 0.0, condition = "wet" }]',
            ["adhesion.profile[0]", "wet"],
        ),
        (r'^command = "emergency"$', 'command = "profile"', ["brake", "profile"]),
    ],
)
def test_bad_scenario_names_file_and_field(tmp_path, pattern, repl, must_contain) -> None:
    path = _write(tmp_path, _edit(pattern, repl))
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    msg = str(info.value)
    assert str(path) in msg
    for word in must_contain:
        assert word in msg, (word, msg)
    assert "\n" not in msg


@pytest.mark.parametrize("step", [0.003, 0.004, 0.006, 0.0075])
def test_step_that_does_not_divide_the_sample_period_or_tick(tmp_path, step) -> None:
    path = _write(tmp_path, DRY.read_text() + f"\n[run]\ntime_step_s = {step}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    msg = str(info.value)
    assert str(path) in msg
    assert "run.time_step_s" in msg and "whole number of time steps" in msg


def test_record_period_and_latency_must_be_whole_steps(tmp_path) -> None:
    path = _write(tmp_path, DRY.read_text() + "\n[run]\nvalve_latency_s = 0.015\n")
    with pytest.raises(ScenarioError, match=r"run\.valve_latency_s = 0\.015"):
        load_scenario(str(path))
    path = _write(tmp_path, DRY.read_text() + "\n[run]\nrecord_period_s = 0.025\n")
    with pytest.raises(ScenarioError, match=r"run\.record_period_s"):
        load_scenario(str(path))


@pytest.mark.parametrize("step", [0.01, 0.005, 0.0025, 0.002, 0.001])
def test_steps_that_divide_are_accepted(tmp_path, step) -> None:
    path = _write(tmp_path, DRY.read_text() + f"\n[run]\ntime_step_s = {step}\n")
    assert load_scenario(str(path)).run.time_step_s == step


def test_run_settings_ranges(tmp_path) -> None:
    for bad, field in (("time_step_s = 0.02", "time_step_s"), ("max_time_s = 0.0", "max_time_s")):
        path = _write(tmp_path, DRY.read_text() + f"\n[run]\n{bad}\n")
        with pytest.raises(ScenarioError, match=field):
            load_scenario(str(path))


def test_invalid_toml_and_unknown_name(tmp_path) -> None:
    path = _write(tmp_path, DRY.read_text() + "[[[\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(path) in str(info.value) and "not valid TOML" in str(info.value)
    with pytest.raises(ScenarioError, match="no such scenario; known scenarios: .*paper-dry"):
        load_scenario("paper-wet-loaded")


def test_profile_brake_command(tmp_path) -> None:
    text = _edit(
        r'^command = "emergency"$',
        'command = "profile"\nprofile = [[0.0, 5.0], [2.0, 3.5], [10.0, 3.5]]',
    )
    sc = load_scenario(str(_write(tmp_path, text)))
    assert sc.brake.profile == ((0.0, 5.0), (2.0, 3.5), (10.0, 3.5))
    with pytest.raises(ValueError, match="increasing"):
        BrakeCommand(command="profile", profile=((1.0, 5.0), (0.0, 3.5)))
    with pytest.raises(ValueError, match="outside"):
        BrakeCommand(command="profile", profile=((0.0, 12.0),))


def test_dataclass_validation_on_replace() -> None:
    sc = load_scenario("paper-dry-loaded")
    assert dataclasses.replace(sc, initial_speed_kmh=0.5).initial_speed_kmh == 0.5
    with pytest.raises(ValueError, match="initial_speed_kmh"):
        dataclasses.replace(sc, initial_speed_kmh=0.0)
    with pytest.raises(ValueError, match="increasing"):
        Adhesion(profile=(AdhesionStretch(0.0, "dry"), AdhesionStretch(0.0, "degraded")))


def test_reference_traces_name_their_files_relative_to_the_repository() -> None:
    """The committed traces' metrics name the scenario and wagon files they were run
    with by repository-relative paths that exist (no machine path)."""
    root = SCENARIO_DIR.parents[1]
    metrics = sorted((root / "tests" / "data").glob("*.json"))
    assert metrics
    for path in metrics:
        m = json.loads(path.read_text())
        for key in ("scenario_file", "parameter_file"):
            ref = Path(m[key])
            assert not ref.is_absolute(), (path.name, key, m[key])
            assert (root / ref).is_file(), (path.name, key, m[key])
        assert load_scenario(str(root / m["scenario_file"])).name == m["scenario"]


def test_every_shipped_scenario_and_wagon_writes_back_exactly() -> None:
    """to_toml is from_table's inverse: numbers, strings, sub-tables and arrays of
    inline tables read back to equal values."""
    from plant_sim.errors import ParameterError
    from plant_sim.params import WagonParams, load_params
    from plant_sim.scenario import Scenario
    from plant_sim.tomlfields import from_table, to_toml

    for name in list_scenarios():
        sc = load_scenario(name)
        text = to_toml(sc, header="a header\nof two lines")
        assert text.startswith("# a header\n# of two lines\n")
        back = from_table(Scenario, tomllib.loads(text), "", ScenarioError)
        assert dataclasses.replace(back, source_path=sc.source_path) == sc, name
    for name in ("empty", "loaded"):
        p = load_params(name)
        back_p = from_table(WagonParams, tomllib.loads(to_toml(p)), "", ParameterError)
        assert dataclasses.replace(back_p, source_path=p.source_path) == p, name
    tricky = dataclasses.replace(
        load_scenario(list_scenarios()[0]), description='a "q" \\ é 😀 \x7f\n'
    )
    back = from_table(Scenario, tomllib.loads(to_toml(tricky)), "", ScenarioError)
    assert back.description == tricky.description
