"""What the two recorded buses of a fault run show: when a fault began, and when
something first reacted to it.

A fault run (`wsp hil --fault`) records the plant's bus (``trace.log``, vcan0) and the
firmware's bus (``trace_fw.log``, vcan1), with the gateway between them. Whatever the
gateway does to a frame shows as a difference between the two: a frame on one side
missing on the other (loss, burst, silence), seen twice (dup), with other bytes
(crc), a frame on the firmware's bus that the plant never sent (flood), or the same
frame later (delay). The first such difference is the fault's onset. The plant's own
encoder faults show in the readings themselves (a latch that stops changing), a
firmware kill as the first Sync the firmware never answered.

Reactions, each read from the buses as well:
- the controller's fault bits: the first WspStatus (on the firmware's bus, which the
  gateway cannot hide) carrying a bit that was not set on the tick before the onset;
- the board's frame checks: the first frame on the firmware's bus, at or after the
  onset, that the board's own receive checks (``firmware.process.FirmwareNode``,
  behind its kernel filters) reject;
- the valve drivers' fallback: the first plant truth frame from the onset on in
  which every valve pair is in fill (de-energised), and stays so until a command
  arrives again.

Times are ticks: a frame counts in the tick of the latest Sync at or before it on its
bus (a WspStatus carries its tick; a truth frame its plant time). Both recorders run
in one process on one clock, so timestamps of the two buses compare.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from can_dbc import Codec, FrameError
from can_dbc.topology import SYNC_PERIOD_S
from firmware.faults import NOT_READY, STATUS_MASK, describe
from hil.trace import FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE, iter_raw

DROP_SEARCH_FRAMES = 5000
"""How far ahead a frame missing on the far side is looked for (a 1 s silence drops
about 70 frames of the lean lockstep, a 0.5 s burst of the full one about 600)."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One recorded frame: timestamp [s], id, data, hil.trace FLAG_* bits, and the
    tick of the latest Sync at or before it on its bus (0 before the first Sync)."""

    ts: float
    aid: int
    data: bytes
    flags: int
    tick: int

    @property
    def is_data(self) -> bool:
        """A standard-id data frame (what the nodes send; not remote, error or extended)."""
        return not self.flags & (FLAG_EXTENDED | FLAG_REMOTE | FLAG_ERROR | FLAG_FD)


@dataclass(frozen=True, slots=True)
class Event:
    """Something seen on a bus: at which tick, when (timestamp, s) and what."""

    tick: int
    ts: float
    what: str


@dataclass(frozen=True, slots=True)
class Routes:
    """The DBC's message groups across the gateway (from the senders and receivers)."""

    to_fw: frozenset[int]  # sent by the plant, received by the board
    to_plant: frozenset[int]  # sent by the board
    sync_id: int
    encoder_ids: tuple[int, ...]
    valve_id: int
    status_id: int

    @classmethod
    def from_dbc(cls, codec: Codec) -> Routes:
        to_fw = frozenset(
            m.frame_id
            for m in codec.db.messages
            if "PLANT" in m.senders and "WSP_BOARD" in m.receivers
        )
        to_plant = frozenset(m.frame_id for m in codec.db.messages if "WSP_BOARD" in m.senders)
        encoders = tuple(
            codec.frame_id(n) for n in codec.message_names if n.startswith("EncoderReading")
        )
        return cls(
            to_fw=to_fw,
            to_plant=to_plant,
            sync_id=codec.frame_id("Sync"),
            encoder_ids=encoders,
            valve_id=codec.frame_id("ValveCommand"),
            status_id=codec.frame_id("WspStatus"),
        )


def sync_tick(data: bytes) -> int:
    """The tick of a Sync frame from its SimTime (32-bit ms, never wraps in a run)."""
    codec = _codec()
    _, sig = codec.decode(codec.frame_id("Sync"), data, scaling=False)
    return int(round(int(sig["SimTime"]) / 1000.0 / SYNC_PERIOD_S))


@functools.cache
def _codec() -> Codec:
    """One decoder for the evidence (decoding keeps no state)."""
    return Codec()


def read_bus(path: Path, routes: Routes) -> list[Frame]:
    """Every frame of one recorded bus, each with its tick; [] for a missing or empty file."""
    if not path.is_file() or path.stat().st_size == 0:
        return []
    out: list[Frame] = []
    tick = 0  # frames before the first Sync belong to tick 0
    for raw in iter_raw(path):
        ts, aid, data, flags = raw[0], raw[1], raw[2], raw[3]
        if aid == routes.sync_id and not flags and len(data) == 6:
            try:
                tick = sync_tick(data)
            except FrameError:
                pass
        out.append(Frame(ts, aid, data, flags, tick))
    return out


@dataclass(frozen=True, slots=True)
class Injection:
    """The first frame the gateway changed in one direction."""

    kind: str  # dropped, duplicated, altered, foreign, delayed
    direction: str  # "fw" (towards the firmware) or "plant"
    tick: int
    ts: float
    aid: int

    def describe(self) -> str:
        towards = "firmware" if self.direction == "fw" else "plant"
        return f"{self.kind} 0x{self.aid:03X} towards the {towards}"


def first_injection(
    src: Sequence[Frame], dst: Sequence[Frame], direction: str, delay_s: float | None = None
) -> Injection | None:
    """The first difference between the frames a node sent (``src``, on its bus) and
    what arrived on the far bus (``dst``, its frames in the same order plus anything
    injected). ``delay_s``: also count a frame arriving at least that much later."""
    i = 0
    last: Frame | None = None
    n = len(src)
    for d in dst:
        if i < n and (d.aid, d.data, d.flags) == (src[i].aid, src[i].data, src[i].flags):
            if delay_s is not None and d.ts - src[i].ts >= delay_s:
                return Injection("delayed", direction, src[i].tick, src[i].ts, d.aid)
            last = d
            i += 1
            continue
        if last is not None and (d.aid, d.data, d.flags) == (last.aid, last.data, last.flags):
            return Injection("duplicated", direction, d.tick, d.ts, d.aid)
        key = (d.aid, d.data, d.flags)
        for q in range(i + 1, min(n, i + 1 + DROP_SEARCH_FRAMES)):
            if (src[q].aid, src[q].data, src[q].flags) == key:
                return Injection("dropped", direction, src[i].tick, src[i].ts, src[i].aid)
        if i < n and d.aid == src[i].aid:
            return Injection("altered", direction, d.tick, d.ts, d.aid)
        return Injection("foreign", direction, d.tick, d.ts, d.aid)
    return None


def gateway_injections(
    plant_bus: Sequence[Frame],
    fw_bus: Sequence[Frame],
    routes: Routes,
    delay_s: float | None = None,
) -> dict[str, Injection | None]:
    """The first injected frame towards the firmware ("fw") and towards the plant ("plant")."""
    from_plant = [f for f in plant_bus if f.aid in routes.to_fw and f.is_data]
    own = [f for f in fw_bus if f.aid in routes.to_plant and f.is_data]
    reaching_fw = [f for f in fw_bus if not (f.aid in routes.to_plant and f.is_data)]
    reaching_plant = [f for f in plant_bus if f.aid in routes.to_plant and f.is_data]
    return {
        "fw": first_injection(from_plant, reaching_fw, "fw", delay_s),
        "plant": first_injection(own, reaching_plant, "plant", delay_s),
    }


def encoder_freeze(
    fw_bus: Sequence[Frame], routes: Routes, wheel: int, whole_latch: bool
) -> Event | None:
    """Onset of a plant encoder fault on wheelset ``wheel`` (0-based): the first reading
    of the stretch, lasting to the end of the run, in which the reading repeats its
    predecessor (count and edge time; with ``whole_latch`` the sample time too)."""
    codec = _codec()
    aid = routes.encoder_ids[wheel]
    prev: tuple[int, ...] | None = None
    start: Event | None = None
    for f in fw_bus:
        if f.aid != aid or not f.is_data:
            continue
        try:
            _, sig = codec.decode(aid, f.data, scaling=False)
        except FrameError:
            continue
        key: tuple[int, ...] = (int(sig["PulseCount"]), int(sig["EdgeTime"]))
        if whole_latch:
            key += (int(sig["SampleTime"]),)
        if key == prev:
            if start is None:
                start = Event(f.tick, f.ts, f"EncoderReading{wheel + 1} frozen")
        else:
            start = None
        prev = key
    return start


def kill_onset(fw_bus: Sequence[Frame], routes: Routes, at_s: float) -> Event | None:
    """The first Sync on the firmware's bus, at or after plant time ``at_s``, that no
    ValveCommand answered (the firmware process was gone)."""
    codec = _codec()
    answered: set[int] = set()
    for f in fw_bus:
        if f.aid == routes.valve_id and f.is_data:
            try:
                _, sig = codec.decode(f.aid, f.data, scaling=False)
            except FrameError:
                continue
            answered.add(int(sig["Tick"]))
    first_tick = math.ceil(at_s / SYNC_PERIOD_S - 1e-9)
    for f in fw_bus:
        if f.aid == routes.sync_id and f.is_data and f.tick >= first_tick:
            if (f.tick & 0xFFFF) not in answered:
                return Event(f.tick, f.ts, "Sync unanswered by the firmware")
    return None


def status_reaction(fw_bus: Sequence[Frame], routes: Routes, onset_tick: int) -> Event | None:
    """The first WspStatus at or after ``onset_tick`` with a fault bit (other than
    NOT_READY) that the status of the tick before the onset did not carry."""
    codec = _codec()
    before = 0
    for f in fw_bus:
        if f.aid != routes.status_id or not f.is_data:
            continue
        try:
            _, sig = codec.decode(f.aid, f.data, scaling=False)
        except FrameError:
            continue
        tick, bits = int(sig["Tick"]), int(sig["Faults"]) & STATUS_MASK
        if tick < onset_tick:
            before = bits
            continue
        new = bits & ~before & ~NOT_READY
        if new:
            return Event(tick, f.ts, "WspStatus " + "+".join(describe(new)))
    return None


def _matches(f: Frame, filters: list[dict[str, int]]) -> bool:
    """Whether a SocketCAN acceptance filter list (python-can's form) passes a frame."""
    if f.flags & FLAG_ERROR:
        return True  # error frames pass by the error mask, which python-can opens wide
    for flt in filters:
        if bool(flt.get("extended", False)) != bool(f.flags & FLAG_EXTENDED):
            continue
        if (f.aid & flt["can_mask"]) == (flt["can_id"] & flt["can_mask"]):
            return True
    return False


def rejection_reaction(fw_bus: Sequence[Frame], onset_ts: float) -> Event | None:
    """The first frame the board's receive checks reject at or after ``onset_ts``:
    the firmware bus's frames through the board's kernel filters and its own
    ``FirmwareNode.handle`` (CRC, alive counter, length, id), from the start of the run
    so that the alive counters carry."""
    from firmware.board import Board
    from firmware.calibration import load_calibration
    from firmware.process import FirmwareNode, board_filters

    filters = board_filters()
    bus = can.Bus(interface="virtual", channel="fault_evidence_replay")
    try:
        node = FirmwareNode(bus, Board(load_calibration()))
        for f in fw_bus:
            if not _matches(f, filters):
                continue
            before = dict(node.rejected)
            node.handle(
                can.Message(
                    timestamp=f.ts,
                    arbitration_id=f.aid,
                    data=f.data,
                    is_extended_id=bool(f.flags & FLAG_EXTENDED),
                    is_remote_frame=bool(f.flags & FLAG_REMOTE),
                    dlc=len(f.data) if not f.flags & FLAG_REMOTE else 8,
                )
            )
            if node.rejected != before and f.ts >= onset_ts:
                kind = next(k for k in node.rejected if node.rejected[k] != before.get(k, 0))
                return Event(f.tick, f.ts, f"board rejects 0x{f.aid:03X} ({kind})")
    finally:
        bus.shutdown()
    return None


def fallback_reaction(
    t: np.ndarray, no: np.ndarray, nc: np.ndarray, onset_tick: int, until_tick: int | None
) -> Event | None:
    """The first truth row at or after ``onset_tick`` from which every valve pair is in
    fill (applied NO and NC de-energised) up to ``until_tick`` (a command again) or the
    end. ``t`` plant time [s], ``no``/``nc`` (rows, bogies) applied solenoids."""
    ticks = np.rint(t / SYNC_PERIOD_S).astype(int)
    energised = np.asarray(no, dtype=bool) | np.asarray(nc, dtype=bool)
    in_fill = [not x for x in energised.any(axis=1)]
    start: int | None = None
    for r in range(len(t)):
        if ticks[r] < onset_tick:
            continue
        if until_tick is not None and ticks[r] >= until_tick:
            break
        if in_fill[r]:
            if start is None:
                start = r
        else:
            start = None
    if start is None:
        return None
    first = int(np.searchsorted(ticks, onset_tick))
    already = start == first and start > 0 and in_fill[start - 1]
    what = "valves in fill (already at the onset)" if already else "valve drivers fall back to fill"
    return Event(int(ticks[start]), float("nan"), what)


def first_command_after(plant_bus: Sequence[Frame], routes: Routes, tick: int) -> int | None:
    """The tick of the first ValveCommand on the plant's bus answering a Sync after
    ``tick`` (a restarted firmware)."""
    codec = _codec()
    for f in plant_bus:
        if f.aid != routes.valve_id or not f.is_data:
            continue
        try:
            _, sig = codec.decode(f.aid, f.data, scaling=False)
        except FrameError:
            continue
        k = int(sig["Tick"])
        if k > tick:
            return k
    return None
