"""HIL with the C firmware (``wsp hil --firmware c``) over a real SocketCAN vcan0.

One run of this file as a script (``python tests/test_hil_c.py OUT``), on the host's
vcan0 or inside one UML guest boot, makes every case: lockstep runs with the C and
the Python firmware in the same guest, a full-fidelity and an ``off`` run, a
realtime run, the C firmware alone under SIGTERM and on a bus that goes away, and
the reduced fault campaign with ``--firmware c``. The tests then judge the outputs
on the host. When no vcan0 can be had they FAIL: a HIL check that did not run is
not a pass.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LEAN = ["--tick-latches-only", "--truth-period", "0.1"]
ADAPTIVE = ["--scenario", "paper-degraded-loaded", "--controller", "adaptive", "--no-plots", *LEAN]
NVM_IN = "nvm_in.bin"  # the learned factors both firmwares power up with (written by drive)
NVM_FACTORS = (1.004, 0.997, 1.0, 1.0021, 0.9988, 1.0)
CASES = {
    "c_lockstep": ["--scenario", "paper-degraded-loaded", "--controller", "paper",
                   "--firmware", "c", *LEAN],
    "python_lockstep": ["--scenario", "paper-degraded-loaded", "--controller", "paper",
                        "--firmware", "python", *LEAN],
    "c_adaptive": [*ADAPTIVE, "--firmware", "c"],
    "python_adaptive": [*ADAPTIVE, "--firmware", "python"],
    "c_adaptive_nvm": [*ADAPTIVE, "--firmware", "c", "--nvm", "{out}/c_adaptive_nvm.bin"],
    "python_adaptive_nvm": [*ADAPTIVE, "--firmware", "python",
                            "--nvm", "{out}/python_adaptive_nvm.bin"],
    "c_full_lockstep": ["--scenario", "paper-degraded-loaded", "--controller", "paper",
                        "--firmware", "c", "--no-plots"],
    "c_off_lockstep": ["--scenario", "paper-degraded-loaded", "--firmware", "c",
                       "--controller", "off", "--no-plots", *LEAN],
    "c_realtime": ["--scenario", "dry-loaded-30", "--controller", "paper", "--firmware", "c",
                   "--mode", "realtime", "--no-plots"],
}  # fmt: skip


# --------------------------------------------------------------------------- the driver


def _sigterm_case(out: Path) -> dict:
    """The C firmware alone on vcan0: a few lockstep ticks, then SIGTERM."""
    import can

    from can_dbc import Codec
    from hil.firmwares import build_c

    exe = build_c("adaptive", 100)
    codec = Codec()
    bus = can.Bus(interface="socketcan", channel="vcan0")
    fw = subprocess.Popen(
        [str(exe), "--mode", "lockstep", "--channel", "vcan0", "--stats", str(out / "stats.json")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert fw.stdout is not None
        ready = fw.stdout.readline()
        answered = []
        for k in range(5):
            bus.send(codec.make_message("Sync", {"Tick": 100 + k, "SimTime": 100 * k}))
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                msg = bus.recv(0.5)
                if msg is not None and msg.arbitration_id == codec.frame_id("ValveCommand"):
                    answered.append(msg.data.hex())
                    break
        time.sleep(0.2)
        fw.send_signal(signal.SIGTERM)
        rc = fw.wait(10)
        last = None
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            msg = bus.recv(0.2)
            if msg is not None and msg.arbitration_id == codec.frame_id("ValveCommand"):
                last = msg.data.hex()
    finally:
        if fw.poll() is None:
            fw.kill()
            fw.wait()
        bus.shutdown()
    return {
        "ready": ready,
        "answered": answered,
        "rc": rc,
        "last": last,
        "stdout": fw.stdout.read() if fw.stdout else "",
        "stderr": fw.stderr.read() if fw.stderr else "",
    }


def _bus_gone_case() -> dict:
    """The C firmware on an interface that is then deleted."""
    from hil.firmwares import build_c

    exe = build_c("adaptive", 100)
    subprocess.run(["ip", "link", "add", "dev", "vcangone", "type", "vcan"], check=True)
    subprocess.run(["ip", "link", "set", "up", "vcangone"], check=True)
    fw = subprocess.Popen(
        [str(exe), "--mode", "lockstep", "--channel", "vcangone"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert fw.stdout is not None
        ready = fw.stdout.readline()
        subprocess.run(["ip", "link", "del", "vcangone"], check=True)
        rc = fw.wait(10)
    finally:
        if fw.poll() is None:
            fw.kill()
            fw.wait()
    return {"ready": ready, "rc": rc, "stderr": fw.stderr.read() if fw.stderr else ""}


def drive(out: Path) -> int:
    from firmware import nvm
    from firmware.fixed import WHEEL_FACTOR_ONE

    out.mkdir(parents=True, exist_ok=True)
    status: dict[str, object] = {}
    record = nvm.encode([round(f * WHEEL_FACTOR_ONE) for f in NVM_FACTORS])
    for fw in ("c", "python"):  # each firmware saves into its own copy
        (out / f"{fw}_adaptive_nvm.bin").write_bytes(record)

    def save() -> None:
        (out / "status.json").write_text(json.dumps(status) + "\n")

    for name, args in CASES.items():
        args = [a.replace("{out}", str(out)) for a in args]
        argv = [sys.executable, "-m", "hil.cli", "hil", *args, "--out", str(out / name)]
        status[name] = subprocess.run(argv, check=False).returncode
        save()
    (out / "sigterm").mkdir(exist_ok=True)
    status["sigterm"] = _sigterm_case(out / "sigterm")
    save()
    status["bus_gone"] = _bus_gone_case()
    save()
    argv = [sys.executable, "-m", "hil.cli", "faults", "--reduced", "--firmware", "c",
            "--out", str(out / "campaign")]  # fmt: skip
    status["campaign"] = subprocess.run(argv, check=False).returncode
    save()
    return 0


# --------------------------------------------------------------------------- the tests


@pytest.fixture(scope="module")
def c_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hil.firmwares import build_c
    from hil.vcan import host_has_vcan

    out = tmp_path_factory.mktemp("hil_c")
    for controller in ("paper", "adaptive"):  # on the host, before a guest boots
        build_c(controller, 100)
    argv = [sys.executable, str(Path(__file__).resolve()), str(out)]
    if host_has_vcan("vcan0") and host_has_vcan("vcan1"):
        rc = subprocess.run(argv, cwd=ROOT, check=False, timeout=1500).returncode
    else:
        from hil.uml import run_in_guest

        rc = run_in_guest(argv, cwd=str(ROOT), timeout_s=1500, log_path=str(out / "guest.log"))
    log = out / "guest.log"
    tail = log.read_text()[-3000:] if log.exists() else ""
    assert rc == 0, f"no vcan0 could be had, or the driver failed (status {rc}):\n{tail}"
    assert (out / "status.json").exists(), tail
    return out


def _status(out: Path) -> dict:
    return json.loads((out / "status.json").read_text())


def _metrics(out: Path, name: str) -> dict:
    return json.loads((out / name / "metrics.json").read_text())


def _frames(path: Path, name: str) -> list[tuple[float, bytes]]:
    import can

    from can_dbc import Codec

    fid = Codec().frame_id(name)
    return [
        (m.timestamp, bytes(m.data)) for m in can.LogReader(str(path)) if m.arbitration_id == fid
    ]


BOARD_FRAMES = ("ValveCommand", "WspStatus", "WspCreep", "WspDiag1", "WspDiag2")


@pytest.mark.parametrize("name", ["lockstep", "adaptive", "adaptive_nvm"])
def test_c_lockstep_equals_python_firmware_tick_by_tick(c_out: Path, name: str) -> None:
    """The same plant, the same guest: every frame the board sends (valves, tick, alive
    counter, CRC, v_est, modes, faults, creep, learned factors, NVM load result) and
    the plant's Stop frame are the same bytes with either firmware; with the adaptive
    logic the factors each saved at the end are the same record."""
    st = _status(c_out)
    assert st[f"c_{name}"] == 0 and st[f"python_{name}"] == 0
    c_log, py_log = c_out / f"c_{name}" / "trace.log", c_out / f"python_{name}" / "trace.log"
    for frame in (*BOARD_FRAMES, "PlantTruthStop"):
        c = [d for _, d in _frames(c_log, frame)]
        py = [d for _, d in _frames(py_log, frame)]
        first = next((k for k, (a, b) in enumerate(zip(c, py, strict=False)) if a != b), None)
        assert first is None, f"{frame} #{first}: C {c[first].hex()} != Python {py[first].hex()}"
        assert len(c) == len(py) > 0, frame
    m_c, m_py = _metrics(c_out, f"c_{name}"), _metrics(c_out, f"python_{name}")
    assert m_c["firmware"] == "c" and m_py["firmware"] == "python"
    assert m_c["stopped"] is True
    assert m_c["stopping_distance_m"] == m_py["stopping_distance_m"]
    assert m_c["firmware_exit"] == 0 and m_c["plant_exit"] == 0
    if name.startswith("adaptive"):
        c_nvm, py_nvm = Path(m_c["nvm_file"]), Path(m_py["nvm_file"])
        assert c_nvm != py_nvm and c_nvm.read_bytes() == py_nvm.read_bytes()
        stats = json.loads((c_out / f"c_{name}" / "firmware_stats.json").read_text())
        expected = "LOADED" if name == "adaptive_nvm" else "MISSING"
        assert stats["nvm"]["load"] == expected and stats["nvm"]["saves"] >= 1


def test_c_lockstep_equals_in_process_sim(c_out: Path) -> None:
    """Against `wsp sim`'s own controller (not through any firmware process)."""
    from hil.offline import run
    from hil.paper_controller import PaperController
    from hil.trace import read_trace
    from plant_sim.params import load_params
    from plant_sim.scenario import load_scenario

    sc = load_scenario("paper-degraded-loaded")
    ctl = PaperController.from_scenario(sc)
    ctl.log = []
    res = run(load_params(sc.wagon), sc, ctl)
    expected = [(row[25:28], row[28:31]) for row in ctl.log]
    for name in ("c_lockstep", "c_full_lockstep"):
        trace = read_trace(c_out / name / "trace.log")
        answered = trace.valve_commands[: len(expected)]
        assert [vc.tick for vc in answered] == list(range(len(expected))), name
        got = [(vc.no, vc.nc) for vc in answered]
        first = next(
            (k for k, (a, b) in enumerate(zip(got, expected, strict=True)) if a != b), None
        )
        assert first is None, f"{name} tick {first}: C {got[first]} != sim {expected[first]}"
        m = _metrics(c_out, name)
        assert abs(m["stopping_distance_m"] - res.series.stopping_distance_m) <= 0.0015
        last = trace.valve_commands[-1]  # the safe-state command at SIGTERM
        assert last.no == (0, 0, 0) and last.nc == (0, 0, 0)


def test_replay_of_the_c_trace_is_identical(c_out: Path) -> None:
    for name in ("c_lockstep", "c_full_lockstep", "c_adaptive", "c_adaptive_nvm", "c_realtime"):
        proc = subprocess.run(
            [sys.executable, "-m", "hil.cli", "replay", str(c_out / name), "--strict"],
            cwd=ROOT, capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "IDENTICAL" in proc.stdout


def test_c_off_never_energises_a_valve(c_out: Path) -> None:
    from hil.trace import read_trace

    assert _status(c_out)["c_off_lockstep"] == 0
    trace = read_trace(c_out / "c_off_lockstep" / "trace.log")
    assert len(trace.valve_commands) > 100
    assert all(vc.no == (0, 0, 0) and vc.nc == (0, 0, 0) for vc in trace.valve_commands)
    assert _metrics(c_out, "c_off_lockstep")["locked_time_s"] > 30.0  # the wheels lock


def test_c_realtime_run_keeps_its_deadlines(c_out: Path) -> None:
    assert _status(c_out)["c_realtime"] == 0
    m = _metrics(c_out, "c_realtime")
    assert m["stopped"] is True and m["locked_time_s"] == 0.0
    # dry rail: no bogie out of fill, but where the speed measurement reads the creep
    from realtime_checks import assert_no_release_above_edge_timing_speed

    assert_no_release_above_edge_timing_speed(c_out / "c_realtime" / "trace.log")
    fw = json.loads((c_out / "c_realtime" / "firmware_stats.json").read_text())
    plant = json.loads((c_out / "c_realtime" / "plant_stats.json").read_text())
    assert fw["firmware"] == "c" and fw["scheduling"] in ("fifo:50", "other")
    # 10 Hz through the whole run: ticks made plus deadlines skipped as overruns
    assert len(fw["jitter_us"]) + fw["overruns"] >= 10 * plant["sim_time_s"] - 2
    assert fw["ticks"] == len(fw["jitter_us"])
    from can_dbc.controller import BoardFrames

    last = _frames(c_out / "c_realtime" / "trace.log", "ValveCommand")[-1][1]
    assert BoardFrames(16).read_valves(last).bits == 0  # the safe state at SIGTERM


def test_c_firmware_ends_de_energised_on_sigterm(c_out: Path) -> None:
    from can_dbc import Codec
    from can_dbc.controller import BoardFrames

    r = _status(c_out)["sigterm"]
    assert r["ready"] == "firmware: ready\n"
    frames = BoardFrames(16)
    ticks = [frames.read_valves(bytes.fromhex(h)).tick for h in r["answered"]]
    assert ticks == [100, 101, 102, 103, 104]  # each Sync answered with its Tick
    assert r["rc"] == 0, r["stderr"]
    assert r["stdout"].strip() == "firmware: stopped after 5 ticks; valves de-energised"
    last = bytes.fromhex(r["last"])
    fields = frames.read_valves(last)
    assert fields.bits == 0 and frames.valve_crc_ok(last)
    # the safe-state frame continues the alive counter: five ticks used 0..4
    assert fields.counter == 5
    stats = json.loads((c_out / "sigterm" / "stats.json").read_text())
    assert stats["ticks"] == 5 and stats["last_error"] == ""
    assert Codec().frame_id("ValveCommand") == 0x020  # the id the test filtered on


def test_c_firmware_stops_when_the_bus_goes_away(c_out: Path) -> None:
    r = _status(c_out)["bus_gone"]
    assert r["ready"] == "firmware: ready\n"
    assert r["rc"] == 1
    lines = [ln for ln in r["stderr"].splitlines() if not ln.startswith("firmware: NVM ")]
    # as the Python process: the receive fails, then the safe-state frame finds no bus
    assert len(lines) == 1 and lines[0].startswith("firmware: stopped: "), lines
    assert "bus receive failed" in lines[0] or "the bus went away" in lines[0]
    assert lines[0].endswith("; valves de-energised")


def test_reduced_fault_campaign_with_the_c_firmware(c_out: Path) -> None:
    from can_dbc import SYNC_PERIOD_S
    from hil import campaign

    summary = json.loads((c_out / "campaign" / "faults.json").read_text())
    rows = summary["rows"]
    assert [r["fault"] for r in rows] == list(campaign.REDUCED_FAULTS)
    for r in rows:
        ctx = json.dumps(r)
        assert r["stopping_distance_m"] <= 1.05 * r["off_distance_m"], ctx
        assert max(r["longest_out_of_fill_s"]) <= summary["safety_timer_s"] + 0.1, ctx
        assert r["controller_stayed_up"] and r["safe_state_reached"], ctx
        assert r["failed"] == [] and r["passed"], ctx
    assert _status(c_out)["campaign"] == 0
    flood = next(r for r in rows if r["fault"].startswith("flood"))
    fw = json.loads((Path(flood["run_dir"]) / "firmware_stats.json").read_text())
    assert fw["firmware"] == "c" and sum(fw["rejected"].values()) > 100
    # The killed firmware stays away `restart` s of plant time: the lockstep plant sends
    # a Sync every SYNC_PERIOD_S of it, so at least that many go unanswered before the
    # restarted firmware answers. (A restart counted from the runner's Sync watch, which
    # trails the plant, came after 2: the C firmware starts again within a tick.)
    kill = next(r for r in rows if r["fault"].startswith("kill"))
    restart_s = float(kill["fault"].split("restart=")[1])
    plant = json.loads((Path(kill["run_dir"]) / "plant_stats.json").read_text())
    assert plant["missed_commands"] >= round(restart_s / SYNC_PERIOD_S), plant


def test_unknown_firmware_is_one_error_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "hil", "--scenario", "dry-loaded-30",
         "--firmware", "z80", "--out", str(tmp_path / "x")],
        cwd=ROOT, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--firmware" in proc.stderr and "'c'" in proc.stderr


def test_c_firmware_on_a_non_socketcan_bus_is_one_error_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "hil", "--scenario", "dry-loaded-30",
         "--firmware", "c", "--interface", "virtual", "--out", str(tmp_path / "x")],
        cwd=ROOT, capture_output=True, text=True, check=False,
    )  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: --firmware c runs on SocketCAN only")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(drive(Path(sys.argv[1])))
