"""Play the plant side of a trace onto a bus with its recorded timing, and record
what comes back.

Timing is by absolute deadlines: frame i is due at t0 + offset_i on
`time.perf_counter`, where offset_i is its recorded time since the first frame
(after looping and gap shortening). Until `spin_s` before a deadline the player
waits in `bus.recv`, recording whatever the controller sends meanwhile; then it
spins on the clock and sends. A late frame never delays the schedule of the frames
after it, so errors do not add up into drift (python-can's own player sleeps the
recorded gap after each send, and drifts by the send and wake-up times: its
issue 1372, 120 s of log played in 324 s).

The output trace gets both directions in bus order: the frames sent (time-stamped
when sent, `is_rx=False`) and those received, so that it can be replayed itself
(`wsp replay`) to check the controller that answered against the firmware core.
"""

from __future__ import annotations

import math
import statistics
import time
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import can

from can_dbc import Codec
from hil.trace import FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE, RawFrame

PlayFrame = tuple[float, int, bytes, int, int]  # offset s, id, data, FLAG_* bits, bus index


def plant_ids(codec: Codec | None = None) -> set[int]:
    """Ids of the messages the DBC says the PLANT sends (encoders, Sync, truth)."""
    codec = codec or Codec()
    return {m.frame_id for m in codec.db.messages if "PLANT" in m.senders}


@dataclass
class Selection:
    frames: list[PlayFrame]
    skipped: dict[str, int] = field(default_factory=dict)


def select_frames(
    raw: list[RawFrame],
    ids: set[int] | None = None,
    from_channel: str | None = None,
    skip_gaps_s: float | None = None,
    channel_map: dict[str, int] | None = None,
) -> Selection:
    """The frames to play (plant-side ids, optionally only from one recorded channel),
    as offsets from the first of them; gaps longer than `skip_gaps_s` are shortened
    to it (canplayer's -s idea). With `channel_map` (recorded channel -> index of the
    bus to play it on, canplayer's WRITE=LOG), only frames of the mapped channels are
    played, each on its bus."""
    ids = plant_ids() if ids is None else ids
    skipped: dict[str, int] = {}
    chosen: list[RawFrame] = []
    dests: list[int] = []
    for f in raw:
        if channel_map is not None and f[4] not in channel_map:
            skipped["other_channel"] = skipped.get("other_channel", 0) + 1
        elif from_channel is not None and f[4] != from_channel:
            skipped["other_channel"] = skipped.get("other_channel", 0) + 1
        elif f[3] & (FLAG_ERROR | FLAG_REMOTE) or f[1] not in ids:
            skipped["not_plant_side"] = skipped.get("not_plant_side", 0) + 1
        else:
            chosen.append(f)
            dests.append(channel_map[f[4]] if channel_map is not None else 0)
    frames: list[PlayFrame] = []
    if chosen:
        t_first = chosen[0][0]
        shift = 0.0
        prev = t_first
        for (ts, aid, data, flags, _ch, _w), dest in zip(chosen, dests, strict=True):
            gap = ts - prev
            if gap < 0:  # a recorder's out-of-order stamp: keep the order, no gap
                shift += gap
            elif skip_gaps_s is not None and gap > skip_gaps_s:
                shift += gap - skip_gaps_s
            prev = ts
            frames.append((ts - t_first - shift, aid, data, flags, dest))
    return Selection(frames, skipped)


def timing_summary(errors_s: array, edge_fraction: float = 0.01) -> dict[str, Any]:
    """p50/p99/max of the send-time error (ms) and the drift: median error of the
    last `edge_fraction` of the frames minus that of the first."""
    n = len(errors_s)
    if n == 0:
        return {"frames": 0}
    ms = sorted(abs(e) * 1e3 for e in errors_s)
    edge = max(1, min(n, int(n * edge_fraction), 1000))
    first = statistics.median(errors_s[:edge]) * 1e3
    last = statistics.median(errors_s[-edge:]) * 1e3

    def pct(p: float) -> float:
        return ms[min(n - 1, int(math.ceil(p / 100.0 * n)) - 1)]

    return {
        "frames": n,
        "p50_ms": round(pct(50), 4),
        "p99_ms": round(pct(99), 4),
        "max_ms": round(ms[-1], 4),
        "mean_ms": round(sum(ms) / n, 4),
        "drift_ms": round(last - first, 4),
        "first_median_ms": round(first, 4),
        "last_median_ms": round(last, 4),
        "edge_frames": edge,
    }


@dataclass
class PlayResult:
    frames_sent: int = 0
    send_errors: int = 0
    frames_received: int = 0
    loops_done: int = 0
    trace_duration_s: float = 0.0
    wall_time_s: float = 0.0
    interrupted: bool = False
    last_send_error: str = ""
    errors_s: array = field(default_factory=lambda: array("d"))

    def summary(self) -> dict[str, Any]:
        return {
            "frames_sent": self.frames_sent,
            "send_errors": self.send_errors,
            "last_send_error": self.last_send_error,
            "frames_received": self.frames_received,
            "loops": self.loops_done,
            "trace_duration_s": round(self.trace_duration_s, 6),
            "wall_time_s": round(self.wall_time_s, 6),
            "interrupted": self.interrupted,
            "timing": timing_summary(self.errors_s),
        }


class Player:
    """Sends `frames` at t0 + offset, `loops` times (None: until stopped), with
    `loop_gap_s` of silence between loops, each frame on ``[bus, *more_buses]`` by its
    bus index. Answers are received from `bus` while waiting, and from `more_buses`
    without waiting in between (each keeps its kernel receive time stamp, but across
    buses the recording is only ordered to within that wait)."""

    def __init__(
        self,
        bus: can.BusABC,
        frames: list[PlayFrame],
        *,
        loops: int | None = 1,
        loop_gap_s: float = 0.0,
        spin_s: float = 0.002,
        lead_s: float = 0.05,
        tail_s: float = 0.5,
        record: Callable[[can.Message], None] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        more_buses: list[can.BusABC] | None = None,
    ) -> None:
        if loops is not None and loops < 1:
            raise ValueError(f"loops must be at least 1 (or None for ever), got {loops}")
        if loop_gap_s < 0:
            raise ValueError(f"loop_gap_s must be >= 0, got {loop_gap_s}")
        self.bus = bus
        self.buses = [bus, *(more_buses or [])]
        if any(not 0 <= f[4] < len(self.buses) for f in frames):
            raise ValueError(f"a frame's bus index is outside 0..{len(self.buses) - 1}")
        self.frames = frames
        self.loops = loops
        self.loop_gap_s = loop_gap_s
        self.spin_s = spin_s
        self.lead_s = lead_s
        self.tail_s = tail_s
        self.record = record
        self.clock = clock
        self.stop = False

    def _deadlines(self, t0: float) -> Iterator[tuple[float, PlayFrame]]:
        period = (self.frames[-1][0] if self.frames else 0.0) + self.loop_gap_s
        n = 0
        while self.loops is None or n < self.loops:
            base = t0 + n * period
            for f in self.frames:
                yield base + f[0], f
            n += 1

    def _receive_until(self, until: float, res: PlayResult) -> None:
        clock, spin = self.clock, self.spin_s
        while not self.stop:
            left = until - clock()
            if left <= spin:
                return
            msg = self.bus.recv(left - spin)
            if msg is not None:
                res.frames_received += 1
                if self.record is not None:
                    self.record(msg)
            for other in self.buses[1:]:
                while (msg := other.recv(0.0)) is not None:
                    res.frames_received += 1
                    if self.record is not None:
                        self.record(msg)

    def run(self) -> PlayResult:
        res = PlayResult()
        if not self.frames:
            return res
        clock = self.clock
        errors = res.errors_s
        wall_offset = time.time() - clock()
        t_start = clock()
        t0 = t_start + self.lead_s
        per_loop = len(self.frames)
        sends = [b.send for b in self.buses]
        last_deadline = t0
        try:
            for deadline, (_off, aid, data, flags, dest) in self._deadlines(t0):
                if self.stop:
                    break
                msg = can.Message(
                    arbitration_id=aid,
                    data=data,
                    is_extended_id=bool(flags & FLAG_EXTENDED),
                    is_fd=bool(flags & FLAG_FD),
                    is_rx=False,
                )
                self._receive_until(deadline, res)
                while clock() < deadline:
                    pass
                t = clock()
                try:
                    sends[dest](msg)
                except (can.CanError, OSError) as exc:
                    res.send_errors += 1
                    res.last_send_error = str(exc)
                    continue
                errors.append(t - deadline)
                res.frames_sent += 1
                last_deadline = deadline
                if self.record is not None:
                    msg.timestamp = wall_offset + t
                    self.record(msg)
                if res.frames_sent % per_loop == 0:
                    res.loops_done += 1
            self._receive_until(clock() + self.tail_s + self.spin_s, res)
        except KeyboardInterrupt:
            res.interrupted = True
        res.wall_time_s = clock() - t_start
        res.trace_duration_s = last_deadline - t0
        return res
