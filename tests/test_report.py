"""`wsp report`: the metrics and plots of `wsp hil` from a trace alone.

Two kinds of check. The figures themselves are pinned independently: the recorded
trace decoded frame by frame with cantools straight from the DBC (not the project's
codec, trace reader or metrics), each figure computed here from its definition
(README, hil/metrics.py docstring). The equality with the metrics `wsp hil` wrote
for the same run is a regression snapshot: both come from the same trace through the
same metrics code, so it shows that `wsp report` reproduces `wsp hil`, not that the
figures are right.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from hil.cli import main as wsp
from hil.report import make_report
from hil.trace import read_raw

DATA = Path(__file__).resolve().parent / "data"
DBC = Path(__file__).resolve().parent.parent / "can_dbc" / "wsp.dbc"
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


def _figures_by_hand(trace: Path) -> dict[str, Any]:
    """The run's figures from the truth and stop frames, decoded with cantools."""
    db = cantools.database.load_file(str(DBC))
    names = ("PlantTruthMotion", "PlantTruthPressure", "PlantTruthReservoir", "PlantTruthStop")
    ids = {db.get_message_by_name(n).frame_id: n for n in names}
    cyl_max = [0.0, 0.0, 0.0]
    aux_min = float("inf")
    air_last = 0.0
    in_fill_prev = [True, True, True]
    cycles = [0, 0, 0]
    out_samples = [0, 0, 0]
    stop: dict[str, float] = {}
    sim_ms: list[int] = []
    for msg in can.LogReader(str(trace)):
        name = ids.get(msg.arbitration_id)
        if name is None:
            continue
        sig = db.decode_message(msg.arbitration_id, msg.data)
        if name == "PlantTruthMotion":
            sim_ms.append(int(sig["SimTime"]))
        elif name == "PlantTruthPressure":
            cyl_max = [max(c, float(sig[f"BcPressure{b + 1}"])) for b, c in enumerate(cyl_max)]
        elif name == "PlantTruthReservoir":
            aux_min = min(aux_min, float(sig["AuxResPressure1"]), float(sig["AuxResPressure2"]))
            air_last = float(sig["AirConsumed"])
            for b in range(3):
                in_fill = sig[f"AppliedNO{b + 1}"] == 0 and sig[f"AppliedNC{b + 1}"] == 0
                # a cycle: the valve pair leaves fill (or starts out of it)
                cycles[b] += int(in_fill_prev[b] and not in_fill)
                out_samples[b] += int(not in_fill)
                in_fill_prev[b] = in_fill
        else:
            stop = {k: float(v) for k, v in sig.items()}
    steps_ms = sorted(b - a for a, b in zip(sim_ms, sim_ms[1:], strict=False))
    return {
        "stopping_distance_m": stop["StopDistance"],
        "stopping_time_s": stop["StopTime"] - stop["BrakeTime"],
        "max_cylinder_bar": cyl_max,
        "min_aux_reservoir_bar": aux_min,
        "air_consumed_nl": air_last,
        "valve_cycles": cycles,
        "out_of_fill_samples": out_samples,
        "sample_period_s": steps_ms[len(steps_ms) // 2] / 1000,  # median
    }


def test_report_figures_equal_the_trace_decoded_by_hand(tmp_path: Path) -> None:
    m, _ = make_report(LOCKSTEP, scenario="paper-degraded-loaded", out=tmp_path, plots=False)
    hand = _figures_by_hand(LOCKSTEP)
    assert m["stopping_distance_m"] == pytest.approx(hand["stopping_distance_m"], abs=5e-4)
    assert m["stopping_time_s"] == pytest.approx(hand["stopping_time_s"], abs=5e-4)
    assert m["max_cylinder_bar"] == pytest.approx(hand["max_cylinder_bar"], abs=5e-5)
    assert m["min_aux_reservoir_bar"] == pytest.approx(hand["min_aux_reservoir_bar"], abs=5e-5)
    assert m["air_consumed_nl"] == pytest.approx(hand["air_consumed_nl"], abs=5e-3)
    assert m["valve_cycles"] == hand["valve_cycles"]
    assert min(hand["valve_cycles"]) > 0  # the WSP did cycle on every bogie
    # time out of fill: samples out of fill times the truth frames' period
    period = hand["sample_period_s"]
    assert m["time_out_of_fill_s"] == pytest.approx(
        [n * period for n in hand["out_of_fill_samples"]], abs=5e-4
    )


def test_report_with_scenario_equals_the_hil_run_metrics(tmp_path: Path) -> None:
    """Regression snapshot: `wsp report` gives what `wsp hil` wrote for this run."""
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
    stop_m = _figures_by_hand(LOCKSTEP)["stopping_distance_m"]
    assert m["stopping_distance_m"] == pytest.approx(stop_m, abs=5e-4)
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
    frames = [f for f in read_raw(REALTIME) if not 0x600 <= f[1] <= 0x606]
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


def test_pulsed_fills_count_as_cycles_and_time_out_of_fill() -> None:
    """A fill with a pulse holds after it: 100 ms less the pulse out of fill, and one
    fill -> not-fill transition in the tick (worked out by hand per bogie below)."""
    from hil.report import controller_metrics
    from hil.trace import TraceRun, ValveFrame

    run = TraceRun(path="hand-made")
    # bogie 1: fill, fill+30 ms, hold, fill          -> cycles 1 (the pulse ends in the
    #          hold that lasts on), out 0.07 + 0.1 = 0.17 s
    # bogie 2: fill+20 ms, fill+20 ms, fill, release -> cycles 3, out 0.08 + 0.08 + 0.1
    # bogie 3: fill every tick                       -> cycles 0, out 0
    cmds = [
        ((0, 0, 0), (0, 0, 0), (0, 20, 0)),
        ((0, 0, 0), (0, 0, 0), (30, 20, 0)),
        ((1, 0, 0), (0, 0, 0), (0, 0, 0)),
        ((0, 1, 0), (0, 1, 0), (0, 0, 0)),
    ]
    for k, (no, nc, pulse) in enumerate(cmds):
        run.valve_commands.append(ValveFrame(0.1 * k, k, no, nc, pulse))
    m, _ = controller_metrics(run, [])
    assert m["valve_cycles"] == [1, 3, 0]
    assert m["time_out_of_fill_s"] == [0.17, 0.26, 0.0]


def _pulsed_trace(tmp_path: Path, truth_period_s: float) -> Path:
    """A lockstep run of the adaptive firmware with 30 ms fill pulses against the plant
    node on python-can's virtual bus, the bus recorded as a candump -L log."""
    import dataclasses

    from virtual_lockstep import lockstep

    from firmware.board import Board
    from hil.paper_controller import calibration_for
    from plant_sim.scenario import load_scenario

    sc = load_scenario("degraded-loaded-40")
    cal = dataclasses.replace(
        calibration_for(sc, controller="adaptive"),
        step_pulse_ms=30,
        break_pulse_ms=30,
        pulse_above_pct=0.0,  # every step pulsed
    )
    channel = f"wsp-report-{truth_period_s}"
    fw_bus, plant_bus, rec = (can.Bus(interface="virtual", channel=channel) for _ in range(3))
    try:
        node, _ = lockstep(fw_bus, plant_bus, sc, Board(cal), "adaptive", truth_period_s)
        assert node.plant.stopped
        path = tmp_path / f"pulsed-{truth_period_s}.log"
        with open(path, "w") as f:
            while (msg := rec.recv(timeout=0.2)) is not None:
                f.write(f"({msg.timestamp:.6f}) vcan0 {msg.arbitration_id:03X}#{msg.data.hex()}\n")
    finally:
        for b in (fw_bus, plant_bus, rec):
            b.shutdown()
    return path


def test_a_report_says_when_its_truth_frames_are_too_far_apart_for_the_pulses(
    tmp_path: Path,
) -> None:
    # 10 Hz truth against 30 ms pulses: the note; truth at every 10 ms step: none.
    thin, _ = make_report(_pulsed_trace(tmp_path, 0.1), out=tmp_path / "thin", plots=False)
    full, _ = make_report(_pulsed_trace(tmp_path, 0.01), out=tmp_path / "full", plots=False)
    assert [n for n in thin["notes"] if "truth frames every 100 ms" in n and "30 ms" in n]
    assert not [n for n in full["notes"] if "truth frames every" in n]
    # what the thinned truth misses: fills between two frames
    assert sum(thin["valve_cycles"]) < sum(full["valve_cycles"])
