"""`wsp sim` end to end, as a user runs it (a subprocess of the installed entry point)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from plant_sim.scenario import SCENARIO_DIR

ROOT = Path(__file__).resolve().parent.parent
WSP_SCRIPT = Path(sys.executable).parent / "wsp"

KEYS = (
    "stopping_distance_m",
    "stopping_time_s",
    "ideal_stopping_distance_m",
    "adhesion_utilisation",
    "locked_time_s",
    "first_lock_s",
    "max_creep",
    "valve_cycles",
    "air_consumed_nl",
    "min_aux_reservoir_bar",
    "scenario",
    "parameter_file",
)
PLOTS = (
    "fig08_adhesion.png",
    "fig09_speeds.png",
    "fig11_pressures.png",
    "fig12_decel_distance.png",
)


def _wsp(*args: str) -> subprocess.CompletedProcess[str]:
    if WSP_SCRIPT.exists():
        cmd = [str(WSP_SCRIPT), *args]
    else:  # not installed: the same entry point
        cmd = [
            sys.executable,
            "-c",
            "import sys; from hil.cli import main; sys.exit(main())",
            *args,
        ]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_sim_writes_json_and_plots(tmp_path) -> None:
    out = tmp_path / "out" / "m.json"
    plots = tmp_path / "plots"
    res = _wsp(
        "sim", "--scenario", "paper-dry-loaded", "--controller", "off",
        "--json", str(out), "--plots", str(plots),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    m = json.loads(out.read_text())
    for key in KEYS:
        assert key in m, key
    assert m["scenario"] == "paper-dry-loaded"
    assert m["parameter_file"].endswith("loaded.toml")
    assert len(m["max_creep"]) == 6
    assert len(m["valve_cycles"]) == 3
    assert m["valve_cycles"] == [0, 0, 0]  # controller off
    assert m["locked_time_s"] == 0.0 and m["first_lock_s"] is None
    assert 0.95 < m["adhesion_utilisation"] <= 1.0
    assert m["ideal_stopping_distance_m"] <= m["stopping_distance_m"]
    assert m["stopping_time_s"] > 0 and m["air_consumed_nl"] > 0
    assert 0.0 < m["min_aux_reservoir_bar"] < 5.0
    for name in PLOTS:
        png = plots / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert png.stat().st_size > 5000
    # The summary table went to stdout.
    assert "stopping distance [m]" in res.stdout


def _assert_user_error(res: subprocess.CompletedProcess[str], *words: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_unknown_scenario_is_a_one_line_error() -> None:
    res = _wsp("sim", "--scenario", "no-such-scenario", "--controller", "off")
    _assert_user_error(res, "no-such-scenario", "known scenarios")


@pytest.mark.parametrize(
    ("old", "new", "word"),
    [
        ('condition = "dry"', 'condition = "icy"', "icy"),
        ('command = "emergency"', 'command = "emergency', "not valid TOML"),
        ('wagon = "loaded"', 'wagon = "half-loaded"', "half-loaded"),
    ],
)
def test_malformed_scenario_file_is_a_one_line_error(tmp_path, old, new, word) -> None:
    text = (SCENARIO_DIR / "paper-dry-loaded.toml").read_text()
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new))
    res = _wsp("sim", "--scenario", str(bad), "--controller", "off")
    _assert_user_error(res, word)
    if word != "half-loaded":
        assert str(bad) in res.stderr


def test_bad_time_step_override_is_a_one_line_error() -> None:
    res = _wsp(
        "sim", "--scenario", "paper-dry-loaded", "--controller", "off", "--time-step", "0.003"
    )
    _assert_user_error(res, "time_step_s")
