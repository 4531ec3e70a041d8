"""Frames dropped before a recorder read them (can_dbc.bus.receive_drops) and the error
that names them (hil.hil_run.dropped_frames_error). The kernel's count itself is
checked on a real vcan0 in tests/test_hil.py."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from can_dbc.bus import receive_drops
from hil.hil_run import dropped_frames_error


def test_a_bus_without_a_socket_counts_no_drops() -> None:
    bus = can.Bus(interface="virtual", channel="drops-test", receive_own_messages=False)
    try:
        assert receive_drops(bus) is None
    finally:
        bus.shutdown()


def test_dropped_frames_name_the_trace_and_the_remedy(tmp_path: Path) -> None:
    assert dropped_frames_error(tmp_path, {"trace.log": 0, "trace_fw.log": None}) == ""
    msg = dropped_frames_error(tmp_path, {"trace.log": 0, "trace_fw.log": 17})
    assert str(tmp_path / "trace_fw.log") in msg and "17 frames" in msg
    assert "trace.log:" not in msg.replace("trace_fw.log", "")
    assert "incomplete" in msg and "--tick-latches-only" in msg


def test_wsp_hil_prints_the_recorders_dropped_frames(capsys: pytest.CaptureFixture[str]) -> None:
    from hil.cli.hil import _print_summary

    base = {"mode": "lockstep", "frames_recorded": 100, "wall_time_s": 1.0}
    _print_summary({**base, "recorder_dropped_frames": {"trace.log": 3, "trace_fw.log": 4}})
    _print_summary({**base, "recorder_dropped_frames": {"trace.log": None}})
    out = capsys.readouterr().out
    assert "frames recorded 100 (dropped 7)" in out
    assert "frames recorded 100 (drops not counted)" in out
