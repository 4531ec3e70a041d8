"""Replay a recorded trace through the firmware core and compare its valve commands.

The recorded encoder frames go into a `firmware.board.Board` exactly as
`python -m firmware` feeds it (same checks: classic frame, DLC, E2E CRC, alive
counter with max_delta 1; a frame failing them is counted and not fed), and the
board ticks where the recorded firmware ticked:

* lockstep traces (they have Sync frames): on each Sync, after the encoder frames
  recorded before it. Sync k is answered by the ValveCommand with Tick k.
* realtime traces (the commands do not answer Syncs, or `mode="realtime"`): on each
  recorded ValveCommand, which marks when the board ticked (its 10 Hz timer), after
  the encoder frames recorded before it. A board short of CPU (a process in an
  emulated guest) can tick while the last of those frames still wait unread in its
  socket; where the plain cut does not reproduce the tick's ValveCommand, WspStatus
  and WspCreep, the last frames are moved to the next tick (smallest move that
  reproduces all three, with a bounded backtrack), and the tick is counted in
  `realigned_ticks`. A tick nothing reproduces keeps the plain cut and diverges.

The last ValveCommand of a run is the firmware's safe state (all valves
de-energised) sent at SIGTERM; it answers no Sync and is checked as such: all zero,
Tick = the core's next tick number. Every recorded ValveCommand is compared in full
(valves, Tick, alive counter continuity, E2E CRC). WspStatus and WspCreep are
compared too and reported, but only the valve command frames decide the result
(`strict=True` makes status and creep count as well).

For speed (100 000 frames/s and more) the frames are raw tuples (`hil.trace`), the
few signals replay needs are taken out with shifts and masks at positions read from
the DBC (`hil.raw_layout`), and frames replay does not need (the plant truth) are
skipped by id without decoding.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crccheck.crc import Crc8Autosar

from can_dbc import Codec
from firmware.board import Board
from firmware.calibration import Calibration, load_calibration
from hil.raw_layout import message_length, signal_field
from hil.trace import RawFrame, TraceError, read_raw

N_WHEELSETS = 6
N_BOGIES = 3
Q16 = 65536.0
MODE_NAMES = {(0, 0): "fill", (1, 0): "hold", (1, 1): "release", (0, 1): "vent (both open)"}

_CRC_XOR = Crc8Autosar.xor_output()
_CRC_INIT = Crc8Autosar.initvalue()
CRC_TABLE = tuple(Crc8Autosar.calc(bytes([i]), initvalue=0) ^ _CRC_XOR for i in range(256))


def crc8_frame(data: bytes, data_id: int) -> int:
    """E2E Profile 2 CRC (equal to can_dbc.e2e_crc; pinned by the tests)."""
    t = CRC_TABLE
    crc = _CRC_INIT
    for b in data[1:]:
        crc = t[crc ^ b]
    return t[crc ^ data_id] ^ _CRC_XOR


REALIGN_MAX_FRAMES = 120
"""Realtime: at most this many encoder frames before a ValveCommand may have been still
unread by the board when its timer fired (a board starved of CPU reads late)."""
REALIGN_BACKTRACK = 8
REALIGN_BUDGET_PER_TICK = 60
_Event = tuple[int, int, int, int, int, float]  # wheelset, count, edge, sample, where, ts


def _snapshot(board: Board) -> tuple[list[Any], dict[str, Any]]:
    """The board's whole mutable state (core state and buffers), to try a tick twice."""
    st = board.state
    core_vals = [
        (v[:] if isinstance(v, list) else v)
        for v in (getattr(st, name) for name in type(st).__slots__)
    ]
    extra = {
        k: (v[:] if isinstance(v, list) else v)
        for k, v in vars(board).items()
        if k not in ("state", "inputs", "outputs", "calibration")
    }
    return core_vals, extra


def _restore(board: Board, snap: tuple[list[Any], dict[str, Any]]) -> None:
    st = board.state
    core_vals, extra = snap
    for name, v in zip(type(st).__slots__, core_vals, strict=True):
        cur = getattr(st, name)
        if isinstance(v, list) and isinstance(cur, list):
            cur[:] = v
        else:
            setattr(st, name, v)
    for k, v in extra.items():
        cur = getattr(board, k)
        if isinstance(v, list) and isinstance(cur, list):
            cur[:] = v
        else:
            setattr(board, k, v)


@dataclass
class Divergence:
    """One recorded ValveCommand the replay does not reproduce (or a missing one)."""

    kind: str  # valves | tick | alive_counter | crc | missing | unexpected | safe_state
    tick: int  # the tick it belongs to (recorded Tick, or the replayed tick)
    time_s: float | None  # recorded time since the first frame of the trace
    where: int | None  # line (candump) or frame number of the ValveCommand
    detail: str
    bogies: list[int] = field(default_factory=list)  # 1-based, where valves differ
    expected: dict[str, Any] | None = None  # what the trace recorded
    got: dict[str, Any] | None = None  # what the core produced
    inputs: dict[str, list[int]] | None = None  # the core's inputs of that tick

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class ReplayResult:
    trace: str
    mode: str
    controller: str
    frames: int = 0
    elapsed_s: float = 0.0
    ticks: int = 0
    valve_commands: int = 0
    compared: int = 0
    divergences: int = 0
    divergent_ticks: list[int] = field(default_factory=list)
    first_divergence: Divergence | None = None
    all_divergences: list[Divergence] = field(default_factory=list)
    safe_state: dict[str, Any] | None = None
    unanswered_syncs: int = 0
    unknown_frames: int = 0
    unknown_ids: dict[str, int] = field(default_factory=dict)
    skipped_frames: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    status_compared: int = 0
    status_mismatches: int = 0
    creep_mismatches: int = 0
    first_status_mismatch: dict[str, Any] | None = None
    realigned_ticks: int = 0
    strict: bool = False
    read_s: float = 0.0  # of elapsed_s, the time spent reading the file

    def diverge(self, d: Divergence) -> None:
        self.divergences += 1
        if not self.divergent_ticks or self.divergent_ticks[-1] != d.tick:
            self.divergent_ticks.append(d.tick)
        if self.first_divergence is None:
            self.first_divergence = d
        if len(self.all_divergences) < 100:
            self.all_divergences.append(d)

    @property
    def identical(self) -> bool:
        extra = (self.status_mismatches + self.creep_mismatches) if self.strict else 0
        return self.divergences == 0 and extra == 0 and self.compared > 0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        d = {
            k: v
            for k, v in dataclasses.asdict(self).items()
            if k not in ("first_divergence", "all_divergences")
        }
        d["identical"] = self.identical
        d["frames_per_s"] = round(self.frames_per_s)
        d["elapsed_s"] = round(self.elapsed_s, 4)
        d["read_s"] = round(self.read_s, 4)
        d["first_divergence"] = (
            None if self.first_divergence is None else self.first_divergence.to_json()
        )
        d["divergent_ticks"] = self.divergent_ticks[:1000]
        return d


def _modes(bits: int) -> dict[str, Any]:
    """Packed NO1 NC1 NO2 NC2 NO3 NC3 (bit 0 = NO1) as per-bogie fields."""
    no = [(bits >> (2 * b)) & 1 for b in range(N_BOGIES)]
    nc = [(bits >> (2 * b + 1)) & 1 for b in range(N_BOGIES)]
    return {
        "NO": no,
        "NC": nc,
        "mode": [MODE_NAMES[(no[b], nc[b])] for b in range(N_BOGIES)],
    }


@functools.lru_cache(maxsize=1)
def shared_codec() -> Codec:
    """One Codec per process: parsing the DBC costs about 20 ms, as long as replaying
    thousands of frames. Replay only reads its layout, never its counters."""
    return Codec()


def make_calibration(path: str | None = None, pulses_per_rev: int | None = None) -> Calibration:
    """The board's calibration as `python -m firmware` builds it from its options."""
    cal = load_calibration(path)
    if pulses_per_rev:
        cal = dataclasses.replace(cal, pulses_per_rev=pulses_per_rev)
    return cal


class Replayer:
    """Feeds recorded frames into a fresh Board and compares its outputs."""

    def __init__(
        self,
        calibration: Calibration | None = None,
        controller: str = "paper",
        codec: Codec | None = None,
        strict: bool = False,
    ) -> None:
        if controller not in ("paper", "off"):
            raise ValueError(f"controller must be paper or off, got {controller!r}")
        self.calibration = calibration or make_calibration()
        self.controller = controller
        self.strict = strict
        c = codec or shared_codec()
        self.codec = c
        self.enc_ids = {c.frame_id(f"EncoderReading{j + 1}"): j for j in range(N_WHEELSETS)}
        self.enc_data_ids = [int(c.data_id(f"EncoderReading{j + 1}") or 0) for j in range(6)]
        self.enc_len = message_length(c, "EncoderReading1")
        self.sync_id = c.frame_id("Sync")
        self.sync_len = message_length(c, "Sync")
        self.vc_id = c.frame_id("ValveCommand")
        self.vc_len = message_length(c, "ValveCommand")
        self.vc_data_id = int(c.data_id("ValveCommand") or 0)
        self.status_id = c.frame_id("WspStatus")
        self.status_len = message_length(c, "WspStatus")
        self.creep_id = c.frame_id("WspCreep")
        self.creep_len = message_length(c, "WspCreep")
        self.known_ids = {c.frame_id(n) for n in c.message_names}
        for j in range(N_WHEELSETS):  # every encoder message has the same layout
            for s in ("AliveCounter", "PulseCount", "EdgeTime", "SampleTime"):
                if signal_field(c, f"EncoderReading{j + 1}", s) != signal_field(
                    c, "EncoderReading1", s
                ):
                    raise ValueError(f"EncoderReading{j + 1}.{s} differs from EncoderReading1")
        self.f_enc_counter = signal_field(c, "EncoderReading1", "AliveCounter")
        self.f_count = signal_field(c, "EncoderReading1", "PulseCount")
        self.f_edge = signal_field(c, "EncoderReading1", "EdgeTime")
        self.f_sample = signal_field(c, "EncoderReading1", "SampleTime")
        self.f_sync_tick = signal_field(c, "Sync", "Tick")
        self.f_vc_counter = signal_field(c, "ValveCommand", "AliveCounter")
        self.f_vc_tick = signal_field(c, "ValveCommand", "Tick")
        self.f_valves = [
            signal_field(c, "ValveCommand", f"N{k}{b + 1}") for b in range(N_BOGIES) for k in "OC"
        ]
        self.f_status = {
            s: signal_field(c, "WspStatus", s) for s in ("VEst", "Mode1", "Mode2", "Mode3")
        }
        self.f_status["Faults"] = signal_field(c, "WspStatus", "Faults")
        self.f_status["Tick"] = signal_field(c, "WspStatus", "Tick")
        creep_sigs = [
            c.db.get_message_by_name("WspCreep").get_signal_by_name(f"Creep{j + 1}")
            for j in range(6)
        ]
        self.f_creep = [(int(s.start), (1 << int(s.length)) - 1, int(s.length)) for s in creep_sigs]

    # ---- one recorded ValveCommand, as packed fields
    def _vc_fields(self, data: bytes) -> tuple[int, int, int]:
        v = int.from_bytes(data, "little")
        bits = 0
        for i, (start, mask) in enumerate(self.f_valves):
            bits |= ((v >> start) & mask) << i
        return (
            bits,
            (v >> self.f_vc_tick[0]) & self.f_vc_tick[1],
            (v >> self.f_vc_counter[0]) & self.f_vc_counter[1],
        )

    def replay(self, frames: list[RawFrame], path: str = "", mode: str = "auto") -> ReplayResult:
        """Replay `frames` (from `hil.trace.read_raw`). `mode`: auto, lockstep, realtime."""
        if mode == "auto":
            mode = self.detect_mode(frames)
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be auto, lockstep or realtime, got {mode!r}")
        res = ReplayResult(trace=path, mode=mode, controller=self.controller, strict=self.strict)
        t_start = time.perf_counter()
        self._prev_counter = -1
        if mode == "lockstep":
            self._run_lockstep(frames, res)
        else:
            self._run_realtime(frames, res)
        res.elapsed_s = time.perf_counter() - t_start
        res.frames = len(frames)
        if res.valve_commands == 0:
            raise TraceError(
                f"{path}: no ValveCommand frames in this trace: nothing to compare "
                "(it must record the controller's side of the bus)"
            )
        return res

    def detect_mode(self, frames: list[RawFrame]) -> str:
        """lockstep when the ValveCommands answer the Syncs (each one's Tick is that of
        the latest Sync before it), else realtime (the plant sends Sync in both modes)."""
        sync_id, vc_id = self.sync_id, self.vc_id
        ts, tm = self.f_sync_tick
        latest = -1
        answered = total = 0
        for f in frames:
            if f[1] == sync_id and len(f[2]) == self.sync_len:
                latest = (int.from_bytes(f[2], "little") >> ts) & tm
            elif f[1] == vc_id and len(f[2]) == self.vc_len and latest >= 0:
                total += 1
                answered += self._vc_fields(f[2])[1] == latest
        return "lockstep" if total and answered >= 0.9 * (total - 1) else "realtime"

    # ---- lockstep: the board ticked on each Sync
    def _run_lockstep(self, frames: list[RawFrame], res: ReplayResult) -> None:
        """Tick on each Sync, after the encoder frames recorded before it; Sync k is
        answered by the ValveCommand with Tick k (matched by tick number, so that a
        command lost by the recorder shows as `missing`, not as a shifted comparison)."""
        board = Board(self.calibration)
        on_encoder = board.on_encoder
        events = dict(self._check_encoders(frames, res))
        enc_ids = self.enc_ids
        sync_id, sync_len = self.sync_id, self.sync_len
        vc_id, status_id, creep_id = self.vc_id, self.status_id, self.creep_id
        known = self.known_ids
        sts, stm = self.f_sync_tick
        t0 = frames[0][0]
        pending: deque[tuple[Any, ...]] = deque()  # Syncs not yet answered
        last_entry: tuple[Any, ...] | None = None  # for WspStatus / WspCreep
        fed: list[_Event] = []
        vc_frames = [i for i, f in enumerate(frames) if f[1] == vc_id]
        last_vc = vc_frames[-1] if vc_frames else -1
        got_status = got_creep = False
        skipped = 0
        for i, fr in enumerate(frames):
            aid = fr[1]
            if aid in enc_ids:
                ev = events.get(i)
                if ev is not None:
                    on_encoder(ev[0], ev[1], ev[2], ev[3])
                    fed.append(ev)
            elif aid == sync_id:
                if fr[3] or len(fr[2]) != sync_len:
                    kind = "FrameFormatError" if fr[3] else "FrameLengthError"
                    res.rejected[kind] = res.rejected.get(kind, 0) + 1
                    continue
                entry = self._tick_entry(board, fed)
                res.ticks += 1
                fed = []
                k_sync = (int.from_bytes(fr[2], "little") >> sts) & stm
                # the firmware answers with the Sync's tick number
                pending.append((k_sync, entry[1], entry[2], fr[5], fr[0], entry[5]))
            elif aid == vc_id:
                res.valve_commands += 1
                data, where, ts = fr[2], fr[5], fr[0]
                if fr[3] or len(data) != self.vc_len:
                    kind = "FrameFormatError" if fr[3] else "FrameLengthError"
                    res.rejected[kind] = res.rejected.get(kind, 0) + 1
                    res.diverge(Divergence("crc", -1, ts - t0, where, "malformed ValveCommand"))
                    continue
                rbits, rtick, rcounter = self._vc_fields(data)
                while (
                    pending
                    and pending[0][0] != rtick
                    and not (i == last_vc and rbits == 0 and rtick == board.state.tick & 0xFFFF)
                ):
                    self._missing(res, pending.popleft(), t0, "")
                if pending and pending[0][0] == rtick:
                    last_entry = pending.popleft()
                    got_status = got_creep = False
                    self._compare_vc(res, last_entry, data, where, ts - t0)
                elif i == last_vc:
                    self._safe_state(res, data, where, ts - t0, board)
                    last_entry = None
                else:
                    res.diverge(
                        Divergence(
                            "unexpected",
                            rtick,
                            ts - t0,
                            where,
                            "a ValveCommand that answers no Sync and is not the final "
                            "safe-state command",
                            expected=_modes(rbits),
                        )
                    )
                    self._prev_counter = rcounter
            elif aid == status_id and last_entry is not None and not got_status:
                got_status = True
                self._compare_status(res, True, fr, last_entry)
            elif aid == creep_id and last_entry is not None and not got_creep:
                got_creep = True
                self._compare_status(res, False, fr, last_entry)
            elif aid in known:
                skipped += 1
            else:
                res.unknown_frames += 1
                key = f"0x{aid:X}"
                res.unknown_ids[key] = res.unknown_ids.get(key, 0) + 1
        for lost in pending:
            self._missing(res, lost, t0, " (end of trace)")
        res.skipped_frames = skipped

    def _missing(self, res: ReplayResult, lost: tuple[Any, ...], t0: float, why: str) -> None:
        res.unanswered_syncs += 1
        res.diverge(
            Divergence(
                "missing",
                lost[0],
                lost[4] - t0,
                lost[3],
                f"no recorded ValveCommand answers this Sync{why}",
                got=_modes(lost[1]),
                inputs=_inputs_dict(lost[2]),
            )
        )

    def _compare_vc(
        self, res: ReplayResult, entry: tuple[Any, ...], data: bytes, where: int, when: float
    ) -> None:
        """Compare one recorded ValveCommand with the tick it answers, field by field."""
        k, bits, inputs = entry[0], entry[1], entry[2]
        rbits, rtick, rcounter = self._vc_fields(data)
        res.compared += 1
        if rbits != bits:
            diff = [b + 1 for b in range(N_BOGIES) if (rbits ^ bits) >> (2 * b) & 3]
            res.diverge(
                Divergence(
                    "valves",
                    k,
                    when,
                    where,
                    f"valve command differs on bogie(s) {', '.join(map(str, diff))}",
                    diff,
                    _modes(rbits),
                    _modes(bits),
                    _inputs_dict(inputs),
                )
            )
        if rtick != k:
            res.diverge(
                Divergence(
                    "tick",
                    k,
                    when,
                    where,
                    f"recorded Tick {rtick}, the core's tick is {k}",
                    inputs=_inputs_dict(inputs),
                )
            )
        self._check_counter(res, k, rcounter, where, when)
        if data[0] != crc8_frame(data, self.vc_data_id):
            res.diverge(Divergence("crc", k, when, where, "recorded ValveCommand fails its CRC"))

    def _check_counter(self, res: ReplayResult, k: int, counter: int, where: int, when: float):
        prev = self._prev_counter
        if prev >= 0 and counter != (prev + 1) & 15:
            res.diverge(
                Divergence(
                    "alive_counter",
                    k,
                    when,
                    where,
                    f"ValveCommand alive counter {prev} -> {counter}: a command is missing "
                    "or repeated",
                )
            )
        self._prev_counter = counter

    # ---- realtime: the board ticked on its own timer
    def _run_realtime(self, frames: list[RawFrame], res: ReplayResult) -> None:
        """Tick on each recorded ValveCommand, after the encoder frames recorded before
        it (checked in recorded order, as the firmware checked them). A board that is
        short of CPU may tick while the last frames before its command still wait unread
        in its socket (the recorder has them, the board not yet): where every-frame-
        before-the-command does not reproduce the tick's ValveCommand, WspStatus and
        WspCreep, `_search_cuts` moves the last frames to the next tick. Such ticks are
        counted in `realigned_ticks`."""
        vc_id, status_id, creep_id = self.vc_id, self.status_id, self.creep_id
        # pass 1: the frames through the firmware's checks, and one segment per command
        accepted = self._check_encoders(frames, res)
        events_by_frame = dict(accepted)
        segments: list[tuple[int, list[_Event]]] = []
        seg: list[_Event] = []
        status_of: dict[int, tuple[RawFrame | None, RawFrame | None]] = {}
        current_vc = -1
        skipped = 0
        for i, fr in enumerate(frames):
            aid = fr[1]
            ev = events_by_frame.get(i)
            if ev is not None:
                seg.append(ev)
            elif aid == vc_id:
                segments.append((i, seg))
                seg = []
                current_vc = i
                status_of[i] = (None, None)
            elif aid == status_id or aid == creep_id:
                if current_vc >= 0:
                    st, cr = status_of[current_vc]
                    if aid == status_id and st is None:
                        status_of[current_vc] = (fr, cr)
                    elif aid == creep_id and cr is None:
                        status_of[current_vc] = (st, fr)
                    else:
                        skipped += 1
                else:
                    skipped += 1
            elif aid in self.enc_ids:
                pass  # rejected by the checks, counted there
            elif aid in self.known_ids:
                skipped += 1
            else:
                res.unknown_frames += 1
                key = f"0x{aid:X}"
                res.unknown_ids[key] = res.unknown_ids.get(key, 0) + 1
        res.skipped_frames = skipped
        board = Board(self.calibration)
        t0 = frames[0][0]
        # the final command is the safe state when it is all zero (sent at SIGTERM)
        safe: int | None = None
        if len(segments) > 1:
            i_last = segments[-1][0]
            d_last = frames[i_last][2]
            if len(d_last) == self.vc_len and self._vc_fields(d_last)[0] == 0:
                safe = i_last
                segments = segments[:-1]
        plan: list[tuple[int, list[_Event], tuple[Any, ...]]] = []
        for i, seg in segments:
            fr = frames[i]
            res.valve_commands += 1
            if fr[3] or len(fr[2]) != self.vc_len:
                kind = "FrameFormatError" if fr[3] else "FrameLengthError"
                res.rejected[kind] = res.rejected.get(kind, 0) + 1
                res.diverge(Divergence("crc", -1, fr[0] - t0, fr[5], "malformed ValveCommand"))
                if plan:  # its encoder frames go to the next tick
                    plan[-1][1].extend(seg)
                continue
            st_fr, cr_fr = status_of.get(i, (None, None))
            rec = (self._vc_fields(fr[2])[0], self._status_raw(st_fr), self._creep_raw(cr_fr))
            plan.append((i, seg, rec))
        choices = self._search_cuts(board, plan, res)
        for (i, _seg, _rec), (entry, c) in zip(plan, choices, strict=True):
            fr = frames[i]
            res.ticks += 1
            res.realigned_ticks += c > 0
            self._compare_vc(res, entry, fr[2], fr[5], fr[0] - t0)
            st_fr, cr_fr = status_of.get(i, (None, None))
            if st_fr is not None:
                self._compare_status(res, True, st_fr, entry)
            if cr_fr is not None:
                self._compare_status(res, False, cr_fr, entry)
        if safe is not None:
            res.valve_commands += 1
            fr = frames[safe]
            self._safe_state(res, fr[2], fr[5], fr[0] - t0, board)

    def _search_cuts(
        self, board: Board, plan: list[tuple[int, list[_Event], tuple[Any, ...]]], res: ReplayResult
    ) -> list[tuple[tuple[Any, ...], int]]:
        """For each tick the number c of trailing encoder frames the board had not read
        yet when it ticked (they go to the next tick): the smallest c whose outputs match
        the recorded ValveCommand, WspStatus and WspCreep, with backtracking (at most
        REALIGN_BACKTRACK ticks) when a later tick has no matching c at all. A tick where
        nothing matches keeps c = 0 (every frame before its command) and diverges.
        Leaves `board` in the state after the last tick."""
        n = len(plan)
        # per tick: [snapshot before, carry before, next c to try, largest c]
        stack: list[list[Any]] = []
        chosen: list[tuple[tuple[Any, ...], int, list[_Event]]] = []
        carry: list[_Event] = []
        floor = 0
        budget = REALIGN_BUDGET_PER_TICK * n + 1000
        k = 0
        while k < n:
            first_visit = k == len(stack)
            if first_visit:
                max_c = min(len(carry) + len(plan[k][1]), REALIGN_MAX_FRAMES)
                stack.append([_snapshot(board), carry, 0, max_c])
            frame = stack[k]
            snap, carry_before, c, max_c = frame
            todo = carry_before + plan[k][1]
            del chosen[k:]
            found: tuple[tuple[Any, ...], int] | None = None
            while c <= max_c and budget > 0:
                if not (first_visit and c == 0):
                    _restore(board, snap)
                budget -= 1
                m = len(todo) - c
                for ev in todo[:m]:
                    board.on_encoder(ev[0], ev[1], ev[2], ev[3])
                entry = self._tick_entry(board, todo[:m])
                c += 1
                if self._matches(entry, plan[k][2]):
                    found = (entry, c - 1)
                    break
            frame[2] = c
            if found is not None:
                chosen.append((found[0], found[1], todo[len(todo) - found[1] :]))
                carry = chosen[-1][2]
            elif k > floor and budget > 0:  # back to the previous tick's next cut
                stack.pop()
                k -= 1
                continue
            else:  # nothing matches: every frame before the command (a divergence)
                _restore(board, snap)
                for ev in todo:
                    board.on_encoder(ev[0], ev[1], ev[2], ev[3])
                chosen.append((self._tick_entry(board, todo), 0, []))
                carry = []
                floor = k + 1
            k += 1
            new_floor = max(floor, k - REALIGN_BACKTRACK)
            for j in range(floor, new_floor):
                stack[j][0] = None  # no way back there: free the snapshot
            floor = new_floor
        return [(e, c) for e, c, _carry in chosen]

    def _check_encoders(
        self, frames: list[RawFrame], res: ReplayResult
    ) -> list[tuple[int, _Event]]:
        """(frame index, (wheelset, count, edge, sample, where, ts)) of every encoder
        frame that passes the firmware's checks, in order; the others are counted."""
        out: list[tuple[int, _Event]] = []
        t = CRC_TABLE
        init, xor = _CRC_INIT, _CRC_XOR
        cs, cm = self.f_enc_counter
        ps, pm = self.f_count
        es, em = self.f_edge
        ss, sm = self.f_sample
        last_counter = [-1] * N_WHEELSETS
        rejected = res.rejected
        enc_ids, enc_did, enc_len = self.enc_ids, self.enc_data_ids, self.enc_len
        for i, fr in enumerate(frames):
            j = enc_ids.get(fr[1])
            if j is None:
                continue
            data = fr[2]
            kind = ""
            if fr[3] or len(data) != enc_len:
                kind = "FrameFormatError" if fr[3] else "FrameLengthError"
            else:
                crc = init
                for b in data[1:]:
                    crc = t[crc ^ b]
                if t[crc ^ enc_did[j]] ^ xor != data[0]:
                    kind = "CrcError"
            if kind:
                rejected[kind] = rejected.get(kind, 0) + 1
                continue
            v = int.from_bytes(data, "little")
            counter = (v >> cs) & cm
            last = last_counter[j]
            if last >= 0:
                delta = (counter - last) & 15
                if delta != 1:
                    if delta == 0:
                        kind = "counter_repeated"
                    else:
                        last_counter[j] = counter
                        kind = "counter_wrong_sequence"
                    rejected[kind] = rejected.get(kind, 0) + 1
                    continue
            last_counter[j] = counter
            out.append((i, (j, (v >> ps) & pm, (v >> es) & em, (v >> ss) & sm, fr[5], fr[0])))
        return out

    def _tick_entry(self, board: Board, fed: list[_Event]) -> tuple[Any, ...]:
        out = board.tick()
        if self.controller == "paper":
            no, nc = out.no_cmd, out.nc_cmd
            bits = no[0] | nc[0] << 1 | no[1] << 2 | nc[1] << 3 | no[2] << 4 | nc[2] << 5
            modes = tuple(out.bogie_state)
        else:
            bits = 0
            modes = (0, 0, 0)
        inp = board.inputs
        where = [0] * N_WHEELSETS
        for ev in fed:
            where[ev[0]] = ev[4]
        inputs = (
            tuple(inp.pulse_count),
            tuple(inp.edge_time_us),
            tuple(inp.sample_time_us),
            tuple(inp.valid),
            tuple(where),
        )
        status = (
            min(65535, max(0, round(out.v_est * 1000 / Q16))),
            modes,
            out.faults & 0xFFFF,
            out.tick & 0xFFFF,
            tuple(max(-512, min(511, round(c / Q16 / 0.002))) for c in out.creep),
        )
        return (out.tick & 0xFFFF, bits, inputs, 0, 0.0, status)

    @staticmethod
    def _matches(entry: tuple[Any, ...], recorded: tuple[Any, ...]) -> bool:
        rbits, rstatus, rcreep = recorded
        v_est, modes, faults, _k, creep = entry[5]
        if entry[1] != rbits:
            return False
        if rstatus is not None and rstatus != (v_est, modes, faults):
            return False
        return rcreep is None or rcreep == creep

    def _status_raw(self, fr: RawFrame | None) -> tuple[Any, ...] | None:
        if fr is None or fr[3] or len(fr[2]) != self.status_len:
            return None
        v = int.from_bytes(fr[2], "little")
        f = self.f_status
        return (
            (v >> f["VEst"][0]) & f["VEst"][1],
            tuple((v >> f[f"Mode{b + 1}"][0]) & f[f"Mode{b + 1}"][1] for b in range(3)),
            (v >> f["Faults"][0]) & f["Faults"][1],
        )

    def _creep_raw(self, fr: RawFrame | None) -> tuple[int, ...] | None:
        if fr is None or fr[3] or len(fr[2]) != self.creep_len:
            return None
        v = int.from_bytes(fr[2], "little")
        got = []
        for start, mask, length in self.f_creep:
            x = (v >> start) & mask
            if x >> (length - 1):
                x -= 1 << length
            got.append(x)
        return tuple(got)

    def _safe_state(
        self, res: ReplayResult, data: bytes, where: int, when: float, board: Board
    ) -> None:
        """The final ValveCommand, sent at SIGTERM: all zero, Tick = the core's next tick."""
        rbits, rtick, rcounter = self._vc_fields(data)
        self._check_counter(res, rtick, rcounter, where, when)
        expected_tick = board.state.tick & 0xFFFF
        ok = rbits == 0 and rtick == expected_tick
        res.safe_state = {"where": where, "time_s": when, "tick": rtick, "all_zero": rbits == 0}
        res.compared += 1
        if not ok:
            res.diverge(
                Divergence(
                    "safe_state",
                    rtick,
                    when,
                    where,
                    f"the final ValveCommand (safe state) should be all zero with Tick "
                    f"{expected_tick}; recorded Tick {rtick}",
                    expected=_modes(rbits),
                    got=_modes(0),
                )
            )

    def _compare_status(
        self, res: ReplayResult, is_status: bool, fr: RawFrame, entry: tuple[Any, ...]
    ) -> None:
        v_est, modes, faults, _k, creep = entry[5]
        if is_status:
            got = self._status_raw(fr)
            if got is None:
                return
            res.status_compared += 1
            if got != (v_est, modes, faults):
                res.status_mismatches += 1
                if res.first_status_mismatch is None:
                    res.first_status_mismatch = {
                        "frame": "WspStatus",
                        "tick": entry[0],
                        "where": fr[5],
                        "recorded": {"VEst_raw": got[0], "modes": got[1], "faults": got[2]},
                        "replayed": {"VEst_raw": v_est, "modes": modes, "faults": faults},
                    }
        else:
            got_c = self._creep_raw(fr)
            if got_c is None:
                return
            if got_c != creep:
                res.creep_mismatches += 1
                if res.first_status_mismatch is None:
                    res.first_status_mismatch = {
                        "frame": "WspCreep",
                        "tick": entry[0],
                        "where": fr[5],
                        "recorded_raw": list(got_c),
                        "replayed_raw": list(creep),
                    }


def _inputs_dict(inputs: tuple[Any, ...]) -> dict[str, list[int]]:
    return {
        "pulse_count": list(inputs[0]),
        "edge_time_us": list(inputs[1]),
        "sample_time_us": list(inputs[2]),
        "valid": list(inputs[3]),
        "encoder_frame_at": list(inputs[4]),
    }


def replay_file(
    path: str | Path,
    *,
    mode: str = "auto",
    controller: str = "paper",
    calibration: str | None = None,
    pulses_per_rev: int | None = None,
    strict: bool = False,
) -> ReplayResult:
    """Read a trace and replay it (TraceError for a file that is not a trace)."""
    t_start = time.perf_counter()
    frames = read_raw(path)
    read_s = time.perf_counter() - t_start
    rep = Replayer(make_calibration(calibration, pulses_per_rev), controller, strict=strict)
    res = rep.replay(frames, str(path), mode)
    res.read_s = read_s
    res.elapsed_s += read_s
    return res


def format_divergence(d: Divergence) -> str:
    """Several lines describing one divergence, for the terminal."""
    at = "" if d.where is None else f" (line/frame {d.where})"
    when = "" if d.time_s is None else f", t = {d.time_s:.3f} s"
    lines = [f"first divergence: tick {d.tick}{when}{at}: {d.kind}: {d.detail}"]
    if d.bogies and d.expected and d.got:
        for b in d.bogies:
            e = f"NO={d.expected['NO'][b - 1]} NC={d.expected['NC'][b - 1]}"
            g = f"NO={d.got['NO'][b - 1]} NC={d.got['NC'][b - 1]}"
            lines.append(
                f"  bogie {b}: recorded {e} ({d.expected['mode'][b - 1]}), "
                f"core gives {g} ({d.got['mode'][b - 1]})"
            )
    elif d.got and not d.expected:
        lines.append(f"  core gives {d.got['mode']}")
    if d.inputs:
        lines.append("  inputs of that tick (wheelsets 1..6):")
        for key in ("pulse_count", "edge_time_us", "sample_time_us", "valid", "encoder_frame_at"):
            lines.append(f"    {key:<16} " + " ".join(f"{x:>8}" for x in d.inputs[key]))
    return "\n".join(lines)
