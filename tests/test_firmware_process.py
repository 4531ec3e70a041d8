"""The firmware process's own guards: a lockstep tick that is not Sync's, a flood at stop."""

from __future__ import annotations

import time
from pathlib import Path

import can
import pytest

from can_dbc import Codec
from firmware.board import Board
from firmware.calibration import DEFAULT_PATH, load_calibration
from firmware.process import FirmwareNode, main


def test_lockstep_refuses_a_calibrated_tick_other_than_syncs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Lockstep runs one core step per Sync (100 ms); a core told dt = 50 ms would
    integrate every estimate at half the true rate, so the process refuses to start."""
    text = DEFAULT_PATH.read_text()
    lines = [
        "tick_period_s = 0.05" if ln.startswith("tick_period_s") else ln for ln in text.splitlines()
    ]
    assert lines != text.splitlines(), "the default calibration has a tick_period_s line"
    cal = tmp_path / "cal50.toml"
    cal.write_text("\n".join(lines) + "\n")
    rc = main(["--calibration", str(cal), "--interface", "virtual", "--channel", "fw-tick"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("firmware: error: ")
    assert "timing.tick_period_s" in err[0] and str(cal) in err[0]


def test_a_stop_request_ends_the_lockstep_drain_under_a_flood() -> None:
    """A flood faster than the node drains must not keep it from honouring SIGTERM:
    the drain loop checks the stop flag between frames."""
    codec = Codec()
    sync_id = codec.frame_id("Sync")
    with (
        can.Bus(interface="virtual", channel="fw-flood") as node_bus,
        can.Bus(interface="virtual", channel="fw-flood") as sender,
    ):
        node = FirmwareNode(node_bus, Board(load_calibration()))
        for _ in range(500):  # queued before the node runs: more than one drain
            sender.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
        sender.send(can.Message(arbitration_id=sync_id, data=bytes(6), is_extended_id=False))
        seen = 0
        real_handle = node.handle

        def handle_then_stop(msg: can.Message) -> int | None:
            nonlocal seen
            seen += 1
            if seen == 10:
                node.stop = True  # what the SIGTERM handler does
            return real_handle(msg)

        node.handle = handle_then_stop  # type: ignore[method-assign]
        node.run_lockstep()
        assert seen == 10, f"the node went on draining {seen - 10} frames after the stop"
        assert node.ticks == 0


def test_a_late_realtime_tick_takes_the_frames_received_before_its_deadline() -> None:
    """A tick woken late finds frames queued from before and after its deadline: it
    folds in exactly those received up to the deadline (by their receive time stamps),
    as a board's receive interrupt and on-time timer would, and the first later frame
    waits for the next tick."""
    codec = Codec()
    with (
        can.Bus(interface="virtual", channel="fw-late") as node_bus,
        can.Bus(interface="virtual", channel="fw-late") as sender,
    ):
        node = FirmwareNode(node_bus, Board(load_calibration()))

        def sample(sample_us: int) -> None:
            for j in range(6):
                raw = {"PulseCount": 100 + j, "EdgeTime": sample_us - 50, "SampleTime": sample_us}
                sender.send(codec.make_message(f"EncoderReading{j + 1}", raw, scaling=False))

        sample(10_000)
        time.sleep(0.02)
        deadline_wall_s = time.time()
        time.sleep(0.02)
        sample(20_000)
        time.sleep(0.02)  # both samples queued before the late wake-up
        node.drain(deadline_wall_s)
        assert node.board.sample_us == [10_000] * 6  # none of the later sample
        node.drain(time.time())
        assert node.board.sample_us == [20_000] * 6
        assert node.rejected == {}
