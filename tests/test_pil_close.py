"""The PIL adapter's closing sequence (hil.pil.process._BoardClose) is bounded in time:
a board that answers nothing is noted, a serial line that takes no byte is reported
by the step it stalled in, and neither holds the process past its grace."""

from __future__ import annotations

import threading
import time

import can
import pytest

from hil.pil import process
from hil.pil.bridge import Bridge


class _Board(can.BusABC):
    """A board's slcan bus that answers nothing; with `stalled`, its writes never
    return (a serial line whose output does not drain) until shutdown."""

    def __init__(self, stalled: bool) -> None:
        super().__init__(channel="board")
        self.stalled = stalled
        self.written: list[can.Message] = []
        self.closes = 0
        self._release = threading.Event()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.stalled:
            self._release.wait()
        self.written.append(msg)

    def close(self) -> None:  # slcan C
        if self.stalled:
            self._release.wait()
        self.closes += 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        time.sleep(min(timeout or 0.0, 0.01))
        return None, False

    def shutdown(self) -> None:
        self._release.set()
        super().shutdown()


@pytest.fixture
def bus():  # type: ignore[no-untyped-def]
    b = can.Bus(interface="virtual", channel="pil-close")
    yield b
    b.shutdown()


def test_a_silent_board_is_noted_and_closed_within_the_budget(
    bus: can.BusABC, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(process, "COUNTERS_TIMEOUT_S", 0.1)
    monkeypatch.setattr(process, "CLOSE_ANSWER_S", 0.1)
    board = _Board(stalled=False)
    closing = process._BoardClose(Bridge(board, bus), board, talk=True)
    assert closing.run(2.0)
    assert closing.stage == "done" and closing.error == ""
    # two counters requests (the second after an incomplete answer), then slcan C
    assert len(board.written) == 2 and board.closes == 1
    assert [n.split(" after")[0] for n in closing.notes[:2]] == ["counters incomplete"] * 2
    assert closing.notes[2].startswith("no ValveCommand")
    assert not closing.counters.complete


def test_a_stalled_serial_line_is_reported_by_its_step(bus: can.BusABC) -> None:
    board = _Board(stalled=True)
    closing = process._BoardClose(Bridge(board, bus), board, talk=True)
    t0 = time.monotonic()
    assert not closing.run(0.3)
    assert time.monotonic() - t0 < 2.0
    assert closing.stage == "asking the board for its counters (attempt 1)"
    board.shutdown()  # releases the stalled write: the worker ends


def test_without_talk_only_the_line_is_closed(bus: can.BusABC) -> None:
    board = _Board(stalled=False)
    closing = process._BoardClose(Bridge(board, bus), board, talk=False)
    assert closing.run(1.0)
    assert board.written == [] and board.closes == 0 and closing.notes == []
