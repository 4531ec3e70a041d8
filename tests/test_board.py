"""firmware.board.Board: snapshot and restore put back everything a tick changes, and
the core's constants are not part of the changing state."""

from __future__ import annotations

from firmware.board import Board
from firmware.calibration import load_calibration
from firmware.state import CoreState, CoreVars

PULSES_PER_TICK = 40


def feed(board: Board, k: int) -> None:
    """Readings of six encoders rolling at a steady speed, tick k."""
    for j in range(6):
        count = (k * PULSES_PER_TICK + j) & 0xFFF
        sample = (k * 100_000 + 1000 * j) % (1 << 20)
        board.on_encoder(j, count, (sample - 500) % (1 << 20), sample)


def outputs(board: Board) -> tuple[object, ...]:
    o = board.outputs
    return (tuple(o.no_cmd), tuple(o.nc_cmd), o.v_est, tuple(o.creep), o.faults, o.tick)


def test_restore_replays_the_same_ticks() -> None:
    board = Board(load_calibration())
    for k in range(5):
        feed(board, k)
        board.tick()
    feed(board, 5)  # a pending reading is part of the state too
    snap = board.snapshot()
    first = []
    for k in range(6, 12):
        board.tick()
        first.append(outputs(board))
        feed(board, k)
    assert board.state.tick == 11 and board.ticks == 11
    board.restore(snap)
    assert board.state.tick == 5 and board.ticks == 5 and board.fresh == [1] * 6
    again = []
    for k in range(6, 12):
        board.tick()
        again.append(outputs(board))
        feed(board, k)
    assert again == first
    assert first[-1][2] > 0  # the core did measure a speed: the comparison means something


def test_the_snapshot_is_a_copy_not_a_view() -> None:
    board = Board(load_calibration())
    feed(board, 0)
    board.tick()
    snap = board.snapshot()
    speed_list = board.state.speed
    for k in range(1, 4):
        feed(board, k)
        board.tick()
    assert snap.core.tick == 1 and board.state.tick == 4
    board.restore(snap)
    assert board.state.speed is speed_list  # restored in place


def test_state_splits_into_constants_and_changing_part() -> None:
    names_vars = set(CoreVars.__slots__)
    names_consts = set(CoreState.__slots__)
    assert not names_vars & names_consts
    st = CoreState()
    assert {n for n in dir(st) if not n.startswith("_") and not callable(getattr(st, n))} == (
        names_vars | names_consts
    )
    # copy_from copies the changing part only
    a = Board(load_calibration()).state
    b = CoreState()
    b.tick_us = -1
    b.tick = 7
    b.speed[2] = 99
    a.copy_from(b)
    assert a.tick == 7 and a.speed[2] == 99 and a.tick_us == 100_000
