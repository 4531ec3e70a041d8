"""HIL over a real SocketCAN vcan0: firmware and plant as separate processes.

Uses the host's vcan0 when it has one; otherwise boots the User-Mode Linux guest
(hil/uml/), which has a real vcan0. When neither can be had these tests FAIL:
a HIL check that did not run is not a pass.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zlib
from fractions import Fraction
from pathlib import Path

import can
import pytest
from realtime_checks import assert_no_release_above_edge_timing_speed

from can_dbc import Codec
from firmware import core, nvm
from firmware.fixed import WHEEL_FACTOR_ONE, WHEEL_FACTOR_SHIFT
from hil.matrix.build import scenario_and_wagon
from hil.offline import make_controller, run, simulate
from hil.replay import replay_file
from hil.trace import read_trace
from hil.vcan import host_has_vcan
from plant_sim.params import load_params
from plant_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
DRIVER = ROOT / "tests" / "hil_driver.py"
MATRIX_CASE = "smoke:4358024e60f8"
"""A matrix case run as `wsp hil --scenario MATRIX:CASE` (tests/hil_driver.py): the
smoke matrix's adhesion drop under a loaded wagon at 25 km/h."""
NVM_FACTORS = (1.006, 0.994, 1.0, 1.012, 0.9885, 1.003)
"""What the NVM-loaded HIL run powers up with (within the default calibration's band)."""


def nvm_record(factors: tuple[float, ...]) -> bytes:
    """The NVM record of firmware/nvm.py's layout, built here: magic, version 1, count,
    int32 Q8.24 factors, CRC-32 of all that."""
    q = [round(x * WHEEL_FACTOR_ONE) for x in factors]
    body = b"WSPF" + struct.pack("<HH", 1, len(q)) + struct.pack(f"<{len(q)}i", *q)
    return body + struct.pack("<I", zlib.crc32(body))


def on_wire(x: float) -> tuple[int, int]:
    """A factor's WheelFactorN raw value (2**-16 from 0.5) and that value in Q8.24."""
    raw = round(Fraction(round(x * WHEEL_FACTOR_ONE) - WHEEL_FACTOR_ONE // 2, 1 << 8))
    return raw, raw * (1 << 8) + WHEEL_FACTOR_ONE // 2


@pytest.fixture(scope="module")
def hil_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Run every HIL case once (one guest boot) and return the output folder."""
    out = tmp_path_factory.mktemp("hil")
    (out / "nvm_in.bin").write_bytes(nvm_record(NVM_FACTORS))
    argv = [sys.executable, str(DRIVER), str(out)]
    if host_has_vcan("vcan0"):
        rc = subprocess.run(argv, cwd=ROOT, check=False, timeout=900).returncode
    else:
        from hil.uml import run_in_guest

        rc = run_in_guest(argv, cwd=str(ROOT), timeout_s=900, log_path=str(out / "guest.log"))
    guest_log = out / "guest.log"
    tail = guest_log.read_text()[-3000:] if guest_log.exists() else ""
    assert rc == 0, f"no vcan0 could be had, or the HIL driver failed (status {rc}):\n{tail}"
    status = json.loads((out / "status.json").read_text())
    assert set(status) == {
        "busio",
        "paper_lockstep",
        "degraded_full_lockstep",
        "off_lockstep",
        "dry_full_lockstep",
        "dry_realtime",
        "adaptive_lockstep",
        "adaptive_nvm_lockstep",
        "matrix_case_lockstep",
    }
    return out


def _status(out: Path, name: str) -> int:
    return int(json.loads((out / "status.json").read_text())[name])


def _metrics(out: Path, name: str) -> dict:
    return json.loads((out / name / "metrics.json").read_text())


def _offline_ticks(
    scenario: str, controller: str, factors: list[int] | None = None
) -> tuple[list[tuple], float]:
    """The in-process run's valve command per tick, and its stopping distance; the
    board first given ``factors`` (core.load_factors) when named, as the firmware
    process does with its NVM."""
    sc, params = scenario_and_wagon(scenario)
    ctl = make_controller(controller, sc)
    if ctl is not None:
        if factors is not None:
            assert core.load_factors(ctl.board.state, factors) == 0
        ctl.log = []
        res = run(params, sc, ctl)
        ticks = [(row[25:28], row[28:31]) for row in ctl.log]  # k, 4 x 6 inputs, no[3], nc[3]
        return ticks, res.series.stopping_distance_m
    res = run(params, sc, None)
    return [((0, 0, 0), (0, 0, 0))] * res.ticks, res.series.stopping_distance_m


@pytest.mark.parametrize(
    "name,controller",
    [
        ("paper_lockstep", "paper"),
        ("off_lockstep", "off"),
        ("degraded_full_lockstep", "paper"),
        ("adaptive_lockstep", "adaptive"),
        ("adaptive_nvm_lockstep", "adaptive"),
        ("matrix_case_lockstep", "adaptive"),
    ],
)
def test_lockstep_hil_equals_in_process_sim(hil_out: Path, name: str, controller: str) -> None:
    """Lean (only the latch read at each Sync) and full-fidelity lockstep alike: the
    board keeps the latest reading, so both give the in-process valve commands, tick
    by tick and to the Stop frame; with factors loaded from the NVM too (the in-process
    board loaded with them as the diagnostics carry them)."""
    assert _status(hil_out, name) == 0
    trace = read_trace(hil_out / name / "trace.log")
    loaded = [on_wire(x)[1] for x in NVM_FACTORS] if "nvm" in name else None
    scenario = MATRIX_CASE if name == "matrix_case_lockstep" else "paper-degraded-loaded"
    expected, distance = _offline_ticks(scenario, controller, loaded)
    answered = [vc for vc in trace.valve_commands][: len(expected)]
    got = [(vc.no, vc.nc) for vc in answered]
    assert [vc.tick for vc in answered] == list(range(len(expected)))
    pairs = zip(got, expected, strict=False)
    first_diff = next((k for k, (a, b) in enumerate(pairs) if a != b), None)
    assert first_diff is None, (
        f"tick {first_diff}: HIL {got[first_diff]} != sim {expected[first_diff]}"
    )
    assert len(got) == len(expected)
    m = _metrics(hil_out, name)
    assert m["stopped"] is True
    assert abs(m["stopping_distance_m"] - distance) <= 0.0015  # the Stop frame's 1 mm LSB
    assert m["firmware_exit"] == 0 and m["plant_exit"] == 0


@pytest.mark.parametrize(
    "name", ["adaptive_lockstep", "adaptive_nvm_lockstep", "paper_lockstep", "dry_realtime"]
)
def test_new_traces_replay_identically_with_their_diagnostics(hil_out: Path, name: str) -> None:
    """Every frame the board sent, its diagnostics included, is reproduced by the
    replay (strict), from the factors and NVM result the board powered up with."""
    res = replay_file(hil_out / name / "trace.log", strict=True)
    assert res.identical, (res.first_divergence, res.first_status_mismatch)
    assert res.logic == ("paper" if name.startswith(("paper", "dry")) else "adaptive")
    assert res.compared == res.valve_commands > 100
    # the power-up pair and then one pair per 10 ticks, each compared
    assert res.diag_compared == 2 + 2 * (res.ticks // 10) and res.diag_mismatches == 0
    assert res.power_up is not None
    assert res.power_up["nvm_load"] == ("LOADED" if "nvm" in name else "MISSING")


def test_a_matrix_case_runs_from_the_files_it_is_written_to(hil_out: Path) -> None:
    """`wsp hil --scenario MATRIX:CASE` writes the case and its wagon into --out and runs
    them; the run is named as results.csv names it."""
    run_dir = hil_out / "matrix_case_lockstep"
    case = MATRIX_CASE.rpartition(":")[2]
    scenario_file = run_dir / f"case-{case}.toml"
    assert load_scenario(str(scenario_file)).wagon == str(run_dir / f"case-{case}-wagon.toml")
    m = _metrics(hil_out, "matrix_case_lockstep")
    assert m["scenario"] == MATRIX_CASE
    assert m["scenario_file"] == str(scenario_file)


def test_the_board_reports_and_saves_its_factors(hil_out: Path) -> None:
    """The power-up diagnostics carry the NVM's factors at 2**-16; the factors are
    saved at the end in a record that reads back; a fresh run folder's NVM was missing."""
    trace = read_trace(hil_out / "adaptive_nvm_lockstep" / "trace.log")
    first, last = trace.diagnostics[0], trace.diagnostics[-1]
    assert first.startup and first.nvm_load == "LOADED" and first.logic == "adaptive"
    assert first.factors == tuple(on_wire(x)[0] * 2**-16 + 0.5 for x in NVM_FACTORS)
    assert all(first.learned)  # loaded factors count as learned
    saved = nvm.read(hil_out / "nvm_in.bin")
    assert saved.status == "LOADED" and saved.factors is not None
    assert [round(f / 2 ** (WHEEL_FACTOR_SHIFT - 16)) / 65536 for f in saved.factors] == (
        pytest.approx(list(last.factors), abs=2**-17)
    )
    fresh = read_trace(hil_out / "adaptive_lockstep" / "trace.log").diagnostics
    assert fresh[0].startup and fresh[0].nvm_load == "MISSING"
    assert fresh[0].factors == (1.0,) * 6 and not any(fresh[0].learned)
    assert nvm.read(hil_out / "adaptive_lockstep" / "nvm.bin").status == "LOADED"
    m = _metrics(hil_out, "adaptive_lockstep")
    assert m["diagnostics"]["nvm_load"] == "MISSING" and m["diagnostics"]["logic"] == "adaptive"


def test_paper_hil_does_not_lock_and_releases(hil_out: Path) -> None:
    m = _metrics(hil_out, "paper_lockstep")
    off = _metrics(hil_out, "off_lockstep")
    assert m["locked_time_s"] == 0.0
    assert off["locked_time_s"] > 30.0
    assert all(c > 0 for c in m["valve_cycles"])
    assert m["stopping_distance_m"] < off["stopping_distance_m"]
    for png in ("fig08_adhesion.png", "fig09_speeds.png", "fig11_pressures.png"):
        assert (hil_out / "paper_lockstep" / "plots" / png).stat().st_size > 10_000


def test_every_frame_is_recorded_in_both_formats(hil_out: Path) -> None:
    run_dir = hil_out / "dry_full_lockstep"
    assert _status(hil_out, "dry_full_lockstep") == 0
    log = list(can.LogReader(str(run_dir / "trace.log")))
    blf = list(can.LogReader(str(run_dir / "trace.blf")))
    assert len(log) == len(blf) > 1000
    assert [(m.arbitration_id, bytes(m.data)) for m in log] == [
        (m.arbitration_id, bytes(m.data)) for m in blf
    ]
    codec = Codec()
    ids = [m.arbitration_id for m in log]
    syncs = ids.count(codec.frame_id("Sync"))
    stats = json.loads((run_dir / "plant_stats.json").read_text())
    ticks = round(stats["sim_time_s"] / 0.1 + 0.4999)
    assert syncs == ticks
    # every encoder sample (10 ms) of every wheelset, plus the power-up latch
    steps = round(stats["sim_time_s"] / 0.01)
    for j in range(6):
        assert ids.count(codec.frame_id(f"EncoderReading{j + 1}")) == steps + 1
    # one answer per Sync plus the safe-state command sent at SIGTERM
    assert ids.count(codec.frame_id("ValveCommand")) == syncs + 1
    assert ids.count(codec.frame_id("PlantTruthStop")) == 1


def test_firmware_ends_with_valves_de_energised(hil_out: Path) -> None:
    for name in ("paper_lockstep", "dry_realtime"):
        trace = read_trace(hil_out / name / "trace.log")
        last = trace.valve_commands[-1]
        assert last.no == (0, 0, 0) and last.nc == (0, 0, 0)
        assert _metrics(hil_out, name)["firmware_exit"] == 0


def test_realtime_run_keeps_its_deadlines(hil_out: Path) -> None:
    assert _status(hil_out, "dry_realtime") == 0
    m = _metrics(hil_out, "dry_realtime")
    assert m["stopped"] is True and m["locked_time_s"] == 0.0
    # dry rail: no bogie out of fill, but where the speed measurement reads the creep
    assert_no_release_above_edge_timing_speed(hil_out / "dry_realtime" / "trace.log")
    fw = json.loads((hil_out / "dry_realtime" / "firmware_stats.json").read_text())
    jitter = sorted(fw["jitter_us"])
    plant_stats = json.loads((hil_out / "dry_realtime" / "plant_stats.json").read_text())
    # ticked at 10 Hz through the whole run (absolute deadlines: ticks skipped as
    # overruns still count in the schedule); jitter figures belong to bench/bench_hil.py
    assert len(jitter) + fw["overruns"] >= 10 * plant_stats["sim_time_s"] - 2
    plant = json.loads((hil_out / "dry_realtime" / "plant_stats.json").read_text())
    assert plant["wall_time_s"] >= 0.9 * plant["sim_time_s"]  # paced to the wall clock
    # against the in-process simulation: same stop within the real-time slack
    sc = load_scenario("dry-loaded-30")
    _, sim = simulate(sc, load_params(sc.wagon), "paper")
    assert (
        abs(m["stopping_distance_m"] - sim["stopping_distance_m"])
        < 0.02 * sim["stopping_distance_m"]
    )


def test_busio_reads_and_writes_vcan0_as_python_can_does(hil_out: Path) -> None:
    """BusIO's one-syscall send and non-blocking drain on a real SocketCAN socket:
    the same frames as python-can's own recv, filters applied, empty means None."""
    assert _status(hil_out, "busio") == 0
    r = json.loads((hil_out / "busio.json").read_text())
    assert r["fast_path"] is True
    assert r["empty_nowait"] is None and r["empty_nowait_s"] < 0.05
    strip = [{k: f[k] for k in ("id", "data", "ext", "rtr", "dlc")} for f in r["fast"]]
    assert strip == r["sent"]  # every frame, in order; the filtered-out 0x555 is not there
    assert all(f["channel"] == "vcan0" for f in r["fast"])
    for fast, plain in zip(r["fast"], r["plain"], strict=True):
        assert {k: v for k, v in fast.items() if k != "timestamp_age_s"} == {
            k: v for k, v in plain.items() if k != "timestamp_age_s"
        }
        assert 0 <= fast["timestamp_age_s"] < 5  # kernel receive time stamps, wall clock


def test_the_kernel_counts_the_frames_a_full_receive_queue_dropped(hil_out: Path) -> None:
    """receive_drops reads SO_MEMINFO's drop counter: a reader that never reads with the
    smallest queue loses most of 200 frames, one with the recorder's queue none, and a
    full-latch lockstep run's recorder none."""
    r = json.loads((hil_out / "busio.json").read_text())
    assert r["drops_small"] is not None and r["drops_small"] > 100
    assert r["drops_large"] == 0
    assert _metrics(hil_out, "degraded_full_lockstep")["recorder_dropped_frames"] == {
        "trace.log": 0
    }


def test_a_recorder_receive_buffer_is_not_capped_at_rmem_max(hil_out: Path) -> None:
    """As root, enlarge_receive_buffer sets 64 MiB (the kernel doubles it) past
    net.core.rmem_max: capped there (8 MiB in the UML guest), a full-latch lockstep
    run's recorder drops frames late in the stop."""
    r = json.loads((hil_out / "busio.json").read_text())
    assert r["rcvbuf"] == 2 * (64 << 20), r["rmem_max"]


def test_wsp_hil_without_vcan_says_how_to_get_one(tmp_path: Path) -> None:
    if host_has_vcan("vcan0"):
        channel = "vcan-none-such"
    else:
        channel = "vcan0"
    env = dict(os.environ)
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "hil", "--scenario", "dry-loaded-30",
         "--channel", channel, "--out", str(tmp_path / "x")],
        cwd=ROOT, capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "--uml" in proc.stderr and channel in proc.stderr
