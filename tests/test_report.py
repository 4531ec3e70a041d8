"""`wsp report`: the metrics and plots of `wsp hil` from a trace alone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from hil.cli import main as wsp
from hil.report import make_report
from hil.trace import read_raw

DATA = Path(__file__).resolve().parent / "data"
LOCKSTEP = DATA / "paper-degraded-loaded_lockstep.log.gz"
REALTIME = DATA / "degraded-loaded-40_realtime.log.gz"
HIL_KEYS = (
    "stopped",
    "stopping_distance_m",
    "stopping_time_s",
    "ideal_stopping_distance_m",
    "adhesion_utilisation",
    "locked_time_s",
    "first_lock_s",
    "max_creep",
    "valve_cycles",
    "time_out_of_fill_s",
    "air_consumed_nl",
    "min_aux_reservoir_bar",
    "max_cylinder_bar",
)


def test_report_with_scenario_equals_the_hil_run_metrics(tmp_path: Path) -> None:
    m, written = make_report(LOCKSTEP, scenario="paper-degraded-loaded", out=tmp_path)
    hil = json.loads((DATA / "paper-degraded-loaded_lockstep.json").read_text())
    assert {k: m[k] for k in HIL_KEYS} == {k: hil[k] for k in HIL_KEYS}
    assert (
        json.loads((tmp_path / "metrics.json").read_text())["scenario"] == "paper-degraded-loaded"
    )
    assert {p.name for p in written} == {
        "fig08_adhesion.png",
        "fig09_speeds.png",
        "fig11_pressures.png",
        "fig12_decel_distance.png",
    }
    assert all(p.stat().st_size > 10_000 for p in written)


def test_without_scenario_the_ideal_is_null_with_a_note(tmp_path: Path) -> None:
    m, _ = make_report(LOCKSTEP, out=tmp_path, plots=False)
    assert m["ideal_stopping_distance_m"] is None and m["adhesion_utilisation"] is None
    assert m["stopping_distance_m"] == 623.898
    assert any("--scenario" in n for n in m["notes"])
    json.loads((tmp_path / "metrics.json").read_text())  # strict JSON (no NaN)


def test_a_run_folder_gives_its_scenario(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    shutil.copyfile(DATA / "paper-degraded-loaded_lockstep.blf", run / "trace.blf")
    meta = json.loads((DATA / "paper-degraded-loaded_lockstep.json").read_text())
    (run / "metrics.json").write_text(json.dumps({"scenario": meta["scenario"]}))
    assert wsp(["report", str(run), "--no-plots", "--json", str(tmp_path / "m.json")]) == 0
    m = json.loads((run / "report" / "metrics.json").read_text())
    assert m["ideal_stopping_distance_m"] == meta["ideal_stopping_distance_m"]
    assert "stopping distance" in capsys.readouterr().out


def test_controller_frames_alone(tmp_path: Path) -> None:
    frames = [f for f in read_raw(REALTIME) if not 0x600 <= f[1] <= 0x605]
    path = tmp_path / "board.log"
    with open(path, "w") as f:
        for ts, aid, data, _fl, _ch, _w in frames:
            f.write(f"({ts:.6f}) can0 {aid:03X}#{data.hex().upper()}\n")
    m, written = make_report(path, out=tmp_path / "rep")
    hil = json.loads((DATA / "degraded-loaded-40_realtime.json").read_text())
    assert m["valve_cycles"] == hil["valve_cycles"]  # commanded = applied here
    assert m["stopping_distance_m"] is None and m["air_consumed_nl"] is None
    assert abs(m["estimated_distance_m"] - hil["stopping_distance_m"]) < 10.0
    assert any("no plant truth" in n for n in m["notes"])
    assert {p.name for p in written} == {"controller_speeds.png", "controller_valves.png"}


def test_bad_trace_is_a_clean_error(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "x.log"
    bad.write_text("(1.0) can0 101#00\nnonsense\n")
    assert wsp(["report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "x.log:2" in err and "Traceback" not in err
