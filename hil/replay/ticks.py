"""One tick of the core on the replayed readings, and its comparison with the frames
the recorded board sent for that tick (ValveCommand, WspStatus, WspCreep, and on every
``diag_every_ticks``-th tick its diagnostics WspDiag1..N)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from can_dbc import N_BOGIES, N_WHEELSETS, DiagRaw, StatusRaw
from can_dbc.codec import COUNTER_MODULO
from firmware.board import Board
from firmware.diagnostics import learned_flags
from hil.replay.frames import EncoderEvent, Layout
from hil.replay.result import (
    Divergence,
    ReplayResult,
    TickInputs,
    valve_bogie_differs,
    valve_modes,
)
from hil.trace import RawFrame

_new = tuple.__new__
"""Builds a NamedTuple from a tuple without its Python-level ``__new__`` (3x faster)."""


class Encoding(NamedTuple):
    """How the recorded firmware put its core's outputs on the wire."""

    drives_valves: bool
    """False for ``--controller off``: valves never energised, every bogie OFF."""
    nvm_code: int
    """The NvmLoad code its diagnostics carry (the power-up result)."""
    logic_code: int
    """The Logic code its diagnostics carry."""
    sends_diag: bool = True
    """The recorded board sends diagnostics (a trace without any came from a board
    that had none: none are expected)."""

    def diagnostics(self, lay: Layout, board: Board, startup: int) -> DiagRaw:
        """The diagnostics the board sends in its present state."""
        st = board.state
        return lay.board.diag_raw(
            startup, self.nvm_code, self.logic_code, learned_flags(st), st.wheel_factor
        )


class TickOutcome(NamedTuple):
    """What the core gave on one tick, as the board would have put it on the wire."""

    tick: int
    """The core's tick number, as the Tick signals carry it."""
    bits: int
    """Packed valve solenoids (`can_dbc.BoardFrames.valve_bits`)."""
    inputs: TickInputs
    status: StatusRaw
    creep: tuple[int, ...]
    diag: DiagRaw | None
    """The diagnostics sent after this tick; None when none are due."""


class Recorded(NamedTuple):
    """What the recorded board sent for one tick, raw; None for a frame not recorded."""

    bits: int
    status: StatusRaw | None
    creep: tuple[int, ...] | None


def run_tick(board: Board, lay: Layout, enc: Encoding, fed: Sequence[EncoderEvent]) -> TickOutcome:
    """Tick `board` (its readings already fed: `fed`, for the report) and encode the
    result as the firmware process does (`enc`)."""
    out = board.tick()
    frames = lay.board
    if enc.drives_valves:
        bits = frames.valve_bits(out.no_cmd, out.nc_cmd, out.pulse_ms)
        modes: Sequence[int] = out.bogie_state
    else:
        bits = 0
        modes = (0,) * N_BOGIES
    inp = board.inputs
    where = [0] * N_WHEELSETS
    for ev in fed:
        where[ev.wheelset] = ev.where
    inputs = _new(
        TickInputs,
        (
            tuple(inp.pulse_count),
            tuple(inp.edge_time_us),
            tuple(inp.sample_time_us),
            tuple(inp.valid),
            tuple(where),
        ),
    )
    return _new(
        TickOutcome,
        (
            frames.tick_raw(out.tick),
            bits,
            inputs,
            frames.status_raw(out.v_est, modes, out.faults),
            frames.creep_raw(out.creep),
            enc.diagnostics(lay, board, 0)
            if enc.sends_diag and frames.diag_due(board.ticks)
            else None,
        ),
    )


def matches(got: TickOutcome, rec: Recorded) -> bool:
    """The tick reproduces every recorded frame of its tick."""
    if got.bits != rec.bits:
        return False
    if rec.status is not None and rec.status != got.status:
        return False
    return rec.creep is None or rec.creep == got.creep


def _status_dict(s: StatusRaw) -> dict[str, object]:
    return {"VEst_raw": s.v_est, "modes": s.modes, "faults": s.faults}


class Comparison:
    """Compares produced ticks with recorded frames, into one `ReplayResult`; follows
    the recorded ValveCommand alive counter across the run."""

    def __init__(self, lay: Layout, res: ReplayResult) -> None:
        self.lay = lay
        self.res = res
        self.prev_counter = -1

    def read_status(self, fr: RawFrame | None) -> StatusRaw | None:
        lay = self.lay
        if fr is None or fr[3] or len(fr[2]) != lay.status_len:
            return None
        return lay.board.read_status(fr[2])

    def read_creep(self, fr: RawFrame | None) -> tuple[int, ...] | None:
        lay = self.lay
        if fr is None or fr[3] or len(fr[2]) != lay.creep_len:
            return None
        return lay.board.read_creep(fr[2])

    def valves(self, tick: int, got: TickOutcome, data: bytes, where: int, when: float) -> None:
        """Compare one recorded ValveCommand with the tick it answers, field by field."""
        res = self.res
        rec = self.lay.board.read_valves(data)
        res.compared += 1
        if rec.bits != got.bits:
            diff = [b + 1 for b in range(N_BOGIES) if valve_bogie_differs(rec.bits, got.bits, b)]
            res.diverge(
                Divergence(
                    "valves",
                    tick,
                    when,
                    where,
                    f"valve command differs on bogie(s) {', '.join(map(str, diff))}",
                    diff,
                    valve_modes(rec.bits),
                    valve_modes(got.bits),
                    got.inputs.to_dict(),
                )
            )
        if rec.tick != tick:
            res.diverge(
                Divergence(
                    "tick",
                    tick,
                    when,
                    where,
                    f"recorded Tick {rec.tick}, the core's tick is {tick}",
                    inputs=got.inputs.to_dict(),
                )
            )
        self.counter(tick, rec.counter, where, when)
        if not self.lay.board.valve_crc_ok(data):
            res.diverge(Divergence("crc", tick, when, where, "recorded ValveCommand fails its CRC"))

    def counter(self, tick: int, counter: int, where: int, when: float) -> None:
        """The recorded ValveCommand alive counter advanced by one."""
        prev = self.prev_counter
        if prev >= 0 and counter != (prev + 1) % COUNTER_MODULO:
            self.res.diverge(
                Divergence(
                    "alive_counter",
                    tick,
                    when,
                    where,
                    f"ValveCommand alive counter {prev} -> {counter}: a command is missing "
                    "or repeated",
                )
            )
        self.prev_counter = counter

    def missing(self, tick: int, got: TickOutcome, where: int, when: float, why: str) -> None:
        """A tick (a Sync) no recorded ValveCommand answers."""
        self.res.unanswered_syncs += 1
        self.res.diverge(
            Divergence(
                "missing",
                tick,
                when,
                where,
                f"no recorded ValveCommand answers this Sync{why}",
                got=valve_modes(got.bits),
                inputs=got.inputs.to_dict(),
            )
        )

    def safe_state(self, data: bytes, where: int, when: float, board: Board) -> None:
        """The final ValveCommand, sent at SIGTERM: all zero, Tick = the core's next tick."""
        res = self.res
        rec = self.lay.board.read_valves(data)
        self.counter(rec.tick, rec.counter, where, when)
        expected_tick = self.lay.board.tick_raw(board.state.tick)
        ok = rec.bits == 0 and rec.tick == expected_tick
        all_zero = rec.bits == 0
        res.safe_state = {"where": where, "time_s": when, "tick": rec.tick, "all_zero": all_zero}
        res.compared += 1
        if not ok:
            res.diverge(
                Divergence(
                    "safe_state",
                    rec.tick,
                    when,
                    where,
                    f"the final ValveCommand (safe state) should be all zero with Tick "
                    f"{expected_tick}; recorded Tick {rec.tick}",
                    expected=valve_modes(rec.bits),
                    got=valve_modes(0),
                )
            )

    def status(self, fr: RawFrame, tick: int, got: TickOutcome) -> None:
        """Compare one recorded WspStatus (VEst, modes, faults)."""
        rec = self.read_status(fr)
        if rec is None:
            return
        res = self.res
        res.status_compared += 1
        if rec != got.status:
            res.status_mismatches += 1
            if res.first_status_mismatch is None:
                mine = got.status
                res.first_status_mismatch = {
                    "frame": "WspStatus",
                    "tick": tick,
                    "where": fr[5],
                    "recorded": _status_dict(rec),
                    "replayed": _status_dict(mine),
                }

    def diag(self, fr: RawFrame, tick: int, expected: DiagRaw | None) -> None:
        """Compare one recorded WspDiagN with the diagnostics due (None: none due)."""
        lay, res = self.lay, self.res
        name = lay.diag_of[fr[1]]
        res.diag_compared += 1
        rec: dict[str, int] | None = None
        if not fr[3] and len(fr[2]) == lay.board.diag_lengths[name]:
            rec = lay.board.read_diag_signals(name, fr[2])
        mine = None if expected is None else lay.board.diag_signals(expected)[name]
        if rec != mine:
            self.diag_mismatch(name, tick, fr[5], rec, mine)

    def diag_mismatch(
        self,
        name: str,
        tick: int,
        where: int | None,
        rec: dict[str, int] | None,
        mine: dict[str, int] | None,
    ) -> None:
        """Count a diagnostic frame that differs, is not due, or is missing."""
        res = self.res
        res.diag_mismatches += 1
        if res.first_status_mismatch is None:
            res.first_status_mismatch = {
                "frame": name,
                "tick": tick,
                "where": where,
                "recorded_raw": rec,
                "replayed_raw": mine,
            }

    def creep(self, fr: RawFrame, tick: int, got: TickOutcome) -> None:
        """Compare one recorded WspCreep."""
        rec = self.read_creep(fr)
        if rec is None:
            return
        res = self.res
        if rec != got.creep:
            res.creep_mismatches += 1
            if res.first_status_mismatch is None:
                res.first_status_mismatch = {
                    "frame": "WspCreep",
                    "tick": tick,
                    "where": fr[5],
                    "recorded_raw": list(rec),
                    "replayed_raw": list(got.creep),
                }
