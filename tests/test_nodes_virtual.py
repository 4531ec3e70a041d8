"""The firmware and plant nodes on python-can's in-process `virtual` bus.

The same nodes run as real processes over vcan0 in tests/test_hil.py; here they
run in threads of this process, which tests the bus-facing logic (checks, counters,
fallback, lockstep) without any kernel CAN.
"""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
from virtual_lockstep import lockstep

from can_dbc import Codec
from firmware.board import Board
from firmware.process import FirmwareNode
from hil.offline import run
from hil.paper_controller import PaperController, calibration_for, core_controller
from plant_sim.params import load_params
from plant_sim.plant import Plant
from plant_sim.process import PlantNode
from plant_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def buses(request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    channel = f"wsp-test-{request.node.name}"
    opened = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
    yield opened
    for b in opened:
        b.shutdown()


def test_lockstep_nodes_on_virtual_bus_match_in_process_sim(buses) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario("dry-loaded-30")
    params = load_params(sc.wagon)
    node, fw = lockstep(buses[0], buses[1], sc, Board(calibration_for(sc)), "paper")
    ref = run(params, sc, PaperController.from_scenario(sc))
    assert node.plant.stopped
    assert node.plant.distance_since_brake == ref.series.stopping_distance_m
    assert fw.ticks == ref.ticks


def test_valve_pulses_on_the_virtual_bus_match_in_process_sim(buses) -> None:  # type: ignore[no-untyped-def]
    """The adaptive logic with pulsed steps: ValveCommand carries each PulseN and the
    plant node's valve driver times it as the in-process loop does."""
    sc = load_scenario("degraded-loaded-40")
    params = load_params(sc.wagon)
    cal = dataclasses.replace(
        calibration_for(sc, controller="adaptive"),
        step_pulse_ms=30,
        quick_pulse_ms=20,
        break_pulse_ms=30,
        pulse_above_pct=0.0,
    )
    node, _ = lockstep(buses[0], buses[1], sc, Board(cal), "adaptive")
    ctl = core_controller("adaptive", sc, cal)
    pulses: list[int] = []
    tick = ctl.tick

    def counting(*args):  # type: ignore[no-untyped-def]
        tick(*args)
        pulses.extend(p for p in ctl.pulse_ms if p)

    ctl.tick = counting  # type: ignore[method-assign]
    ref = run(params, sc, ctl)
    assert set(pulses) >= {20, 30}  # the run pulses, both widths
    assert node.plant.stopped
    assert node.plant.distance_since_brake == ref.series.stopping_distance_m
    assert node.plant.valve_cycles == ref.plant.valve_cycles
    # The plant's own count out of fill, and what its last PlantTruthValves says of it
    longest = node.plant.longest_out_of_fill_s
    assert longest == ref.plant.longest_out_of_fill_s and max(longest) > 0.5
    codec, last = Codec(), None
    while (msg := buses[2].recv(timeout=0.2)) is not None:
        if msg.arbitration_id == codec.frame_id("PlantTruthValves"):
            last = msg
    assert last is not None
    _, sig = codec.decode_message(last)
    sent = [sig[f"LongestOutOfFill{b + 1}"] for b in range(3)]
    assert sent == pytest.approx(longest, abs=0.006)  # 0.01 s per count
    whole = dataclasses.replace(cal, step_pulse_ms=0, quick_pulse_ms=0, break_pulse_ms=0)
    unpulsed = run(params, sc, core_controller("adaptive", sc, whole))
    assert unpulsed.plant.valve_cycles != ref.plant.valve_cycles


def test_a_run_ending_on_a_tick_publishes_no_readings_after_its_last_sync(buses) -> None:  # type: ignore[no-untyped-def]
    """Sending only the latch each Sync reads, a run that ends on a tick's step (here
    its time limit, 3 ticks) sends the six readings of each tick before that tick's
    Sync and none after the last Sync: no tick is left to read them (a board counting
    its frames sees 7 per tick).  With every latch, each 10 ms sample is sent, the
    last one too."""
    sc = load_scenario("dry-loaded-30")
    fw = FirmwareNode(buses[0], Board(calibration_for(sc)), "paper")
    thread = threading.Thread(target=fw.run_lockstep, daemon=True)
    thread.start()
    plant = Plant(load_params(sc.wagon), sc)
    plant.n_max = 3 * round(0.1 / sc.run.time_step_s)
    node = PlantNode(buses[1], plant, all_latches=False)  # the latch each Sync reads
    node.run_lockstep()
    fw.stop = True
    thread.join(5)
    assert not thread.is_alive() and plant.done and not plant.stopped
    ids = []
    while (msg := buses[2].recv(timeout=0.2)) is not None:
        ids.append(msg.arbitration_id)
    syncs = [i for i, a in enumerate(ids) if a == 0x010]
    readings = [i for i, a in enumerate(ids) if 0x101 <= a <= 0x106]
    assert len(syncs) == 3 and len(readings) == 6 * 3
    assert max(readings) < syncs[-1]
    fw = FirmwareNode(buses[0], Board(calibration_for(sc)), "paper")
    thread = threading.Thread(target=fw.run_lockstep, daemon=True)
    thread.start()
    plant = Plant(load_params(sc.wagon), sc)
    plant.n_max = 3 * round(0.1 / sc.run.time_step_s)
    PlantNode(buses[1], plant).run_lockstep()
    fw.stop = True
    thread.join(5)
    assert not thread.is_alive()
    ids = []
    while (msg := buses[2].recv(timeout=0.2)) is not None:
        ids.append(msg.arbitration_id)
    # the power-up latch and one per 10 ms step, the run's last step included
    assert sum(1 for a in ids if 0x101 <= a <= 0x106) == 6 * (plant.n_max + 1)


def _encoder_frame(codec: Codec, counter: int, count: int = 10) -> can.Message:
    return codec.make_message(
        "EncoderReading1",
        {"PulseCount": count, "EdgeTime": 1000, "SampleTime": 2000},
        counter=counter,
        scaling=False,
    )


def test_firmware_counts_and_ignores_bad_frames(buses) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario("dry-loaded-30")
    fw = FirmwareNode(buses[0], Board(calibration_for(sc)), "paper")
    codec = Codec()
    good = _encoder_frame(codec, 0)
    fw.handle(good)
    assert fw.board.count[0] == 10 and fw.board.fresh[0] == 1
    fw.board.fresh[0] = 0
    bad_crc = _encoder_frame(codec, 1, count=99)
    bad_crc.data[0] ^= 0x01
    short = can.Message(
        arbitration_id=good.arbitration_id, data=good.data[:7], is_extended_id=False
    )
    extended = can.Message(arbitration_id=0x101, data=good.data, is_extended_id=True)
    remote = can.Message(arbitration_id=0x101, is_remote_frame=True, is_extended_id=False)
    error = can.Message(arbitration_id=0x101, is_error_frame=True, is_extended_id=False)
    unknown = can.Message(arbitration_id=0x7AB, data=bytes(8), is_extended_id=False)
    repeated = _encoder_frame(codec, 0, count=55)  # same alive counter as `good`
    for msg in (bad_crc, short, extended, remote, error, unknown, repeated):
        assert fw.handle(msg) is None
    assert fw.board.count[0] == 10 and fw.board.fresh[0] == 0  # none reached the board
    assert fw.rejected == {
        "CrcError": 1,
        "FrameLengthError": 1,
        "FrameFormatError": 3,
        "UnknownFrameError": 1,
        "counter_repeated": 1,
    }


def test_plant_valves_fall_back_to_fill_without_commands(buses) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario("paper-degraded-loaded")
    node = PlantNode(buses[1], Plant(load_params(sc.wagon), sc), fallback_s=0.2)
    node._accept([1, 1, 1], [1, 1, 1])  # one release command, then silence
    released_at = None
    for _ in range(100):
        node._advance()
        if released_at is None and all(node.plant.w_nc):
            released_at = node.plant.n
        if released_at is not None and not any(node.plant.w_no + node.plant.w_nc):
            break
    assert released_at is not None
    # de-energised within the fallback time (0.2 s = 20 steps) after the last command
    assert node.plant.n - released_at <= 20 + 1
    assert node.fallbacks == 1


def test_firmware_process_sigterm_sends_safe_state_and_exits_0() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware", "--interface", "virtual", "--channel", "solo"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert "ready" in proc.stdout.readline()
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "valves de-energised" in out
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["-m", "firmware", "--calibration", "/nonexistent.toml"], "nonexistent.toml"),
        (["-m", "plant_sim", "--scenario", "no-such-scenario"], "no-such-scenario"),
        (["-m", "firmware", "--interface", "no-such-interface"], "no-such-interface"),
    ],
)
def test_processes_reject_bad_arguments_cleanly(argv: list[str], needle: str) -> None:
    proc = subprocess.run(
        [sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert needle in proc.stderr and "error" in proc.stderr
    assert "Traceback" not in proc.stderr
