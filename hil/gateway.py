"""`python -m hil.gateway`: the fault-injecting bridge between the plant's and the
firmware's buses (`wsp hil --fault SPEC`).

The plant runs on one bus (``--plant-channel``, vcan0), the firmware on another
(``--fw-channel``, vcan1). The gateway forwards what the firmware needs (Sync and the
six encoder readings) one way, and what the board sends (ValveCommand, WspStatus,
WspCreep) the other way, applying the network faults of the spec (hil/faults.py):
loss, bursts, delay, duplication, corrupted CRC, silence, and a flood of random and
malformed frames on the firmware's bus. Plant time comes from the Sync frames.

It prints ``gateway: ready`` once both buses are open, and at SIGTERM/SIGINT writes its
statistics (``--stats``: frames forwarded, dropped, duplicated, corrupted, delayed and
flooded, and the plant time at which each timed fault started).
"""

from __future__ import annotations

import argparse
import heapq
import json
import random
import select
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

import can

from can_dbc import (
    CRC_BYTE,
    ENCODER_MESSAGES,
    N_WHEELSETS,
    WSP_BOARD,
    Codec,
    SyncReader,
    protected,
    received_by,
    sent_by,
)
from can_dbc.bus import BusIO, enlarge_receive_buffer
from hil.faults import Fault, FaultSet, FaultSpecError, parse_spec

TO_FW_NAMES = received_by(WSP_BOARD)
"""Forwarded from the plant's bus to the firmware's: what the board receives."""
TO_PLANT_NAMES = sent_by(WSP_BOARD)
"""Forwarded from the firmware's bus to the plant's (and its recorder): what the board sends."""
E2E_NAMES = protected()
"""The frames loss, bursts, duplication and CRC faults act on: the E2E-protected ones."""


def _filters(codec: Codec, names: tuple[str, ...]) -> list[dict[str, Any]]:
    return [{"can_id": codec.frame_id(n), "can_mask": 0x7FF, "extended": False} for n in names]


class FloodGenerator:
    """Random and malformed frames, a mix of every kind a board must survive."""

    KINDS = ("wrong_dlc", "bad_crc", "unknown_id", "extended", "remote", "error", "random")

    def __init__(self, codec: Codec, rng: random.Random) -> None:
        self.rng = rng
        self.codec = codec
        self.encoder_ids = [codec.frame_id(n) for n in ENCODER_MESSAGES]
        self.sync_id = codec.frame_id("Sync")
        self.known = {codec.frame_id(n) for n in codec.message_names}
        self.unknown = [i for i in range(0x7FF) if i not in self.known]
        self.counts = dict.fromkeys(self.KINDS, 0)

    def frame(self) -> can.Message:
        r = self.rng
        kind = r.choice(self.KINDS)
        self.counts[kind] += 1
        if kind == "wrong_dlc":
            aid = r.choice([*self.encoder_ids, self.sync_id])
            n = r.choice([0, 1, 2, 3, 4, 5, 6, 7]) if aid != self.sync_id else r.choice([0, 1, 8])
            return can.Message(arbitration_id=aid, data=r.randbytes(n), is_extended_id=False)
        if kind == "bad_crc":
            # A well-formed reading with random fields, its CRC byte made wrong.
            j = r.randrange(N_WHEELSETS)
            msg = self.codec.make_message(
                ENCODER_MESSAGES[j],
                {"PulseCount": r.randrange(4096), "EdgeTime": r.randrange(1 << 20),
                 "SampleTime": r.randrange(1 << 20)},
                scaling=False,
                counter=r.randrange(16),
            )  # fmt: skip
            data = bytearray(msg.data)
            data[CRC_BYTE] ^= r.randrange(1, 256)
            return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                               is_extended_id=False)  # fmt: skip
        if kind == "unknown_id":
            return can.Message(
                arbitration_id=r.choice(self.unknown),
                data=r.randbytes(r.randint(0, 8)),
                is_extended_id=False,
            )
        if kind == "extended":
            aid = r.choice([*self.encoder_ids, r.randrange(1 << 29)])
            return can.Message(arbitration_id=aid, data=r.randbytes(8), is_extended_id=True)
        if kind == "remote":
            return can.Message(
                arbitration_id=r.choice([*self.encoder_ids, self.sync_id]),
                is_remote_frame=True,
                dlc=8,
                is_extended_id=False,
            )
        if kind == "error":
            return can.Message(arbitration_id=r.randrange(0x800), is_error_frame=True, dlc=8)
        aid = r.randrange(0x800)
        if aid in self.encoder_ids or aid == self.sync_id:
            aid = self.unknown[aid % len(self.unknown)]
        return can.Message(
            arbitration_id=aid, data=r.randbytes(r.randint(0, 8)), is_extended_id=False
        )


class Gateway:
    """Bridge plant bus <-> firmware bus with the faults of a FaultSet."""

    def __init__(
        self, plant_bus: can.BusABC, fw_bus: can.BusABC, faults: FaultSet, seed: int = 1
    ) -> None:
        self.plant_bus = BusIO(plant_bus)
        self.fw_bus = BusIO(fw_bus)
        self.faults = faults.gateway
        self.rng = random.Random(seed)
        self.codec = Codec()
        self.sync = SyncReader(self.codec.db)
        self.sync_id = self.sync.frame_id
        self.e2e_ids = {self.codec.frame_id(n) for n in E2E_NAMES}
        self.t = 0.0  # plant time from the latest Sync
        self.queue: list[tuple[float, int, BusIO, can.Message]] = []
        self.seq = 0
        self.flood = FloodGenerator(self.codec, self.rng)
        self.flood_credit = 0.0
        self.last_flood = time.monotonic()
        self.stats: dict[str, Any] = {
            "forwarded": 0,
            "dropped": 0,
            "duplicated": 0,
            "corrupted": 0,
            "delayed": 0,
            "flooded": 0,
            "flood_send_errors": 0,
            "send_errors": 0,
            "onsets_s": {},
        }
        self.stop = False

    # ---- per frame
    def _applies(self, f: Fault, to_fw: bool) -> bool:
        return f.direction == "both" or (f.direction == "fw") == to_fw

    def _note_onset(self, f: Fault) -> None:
        self.stats["onsets_s"].setdefault(f.text, round(self.t, 3))

    def process(self, msg: can.Message, to_fw: bool) -> None:
        """One frame received on one side: forward it (or not) to the other."""
        if to_fw and msg.arbitration_id == self.sync_id and not msg.is_extended_id:
            t = self.sync.sim_time_s(msg.data)
            if t is not None:
                self.t = t
        dest = self.fw_bus if to_fw else self.plant_bus
        e2e = msg.arbitration_id in self.e2e_ids and not msg.is_extended_id
        delay_s = 0.0
        copies = 1
        for f in self.faults:
            if f.kind == "silence":
                if f.active(self.t) and not (to_fw and msg.arbitration_id == self.sync_id):
                    self._note_onset(f)
                    self.stats["dropped"] += 1
                    return
                continue
            if f.kind == "delay" and self._applies(f, to_fw):
                delay_s += f.get("ms") / 1000.0
                continue
            if not e2e or not self._applies(f, to_fw):
                continue
            if f.kind == "loss" and f.active(self.t) and self.rng.random() < f.get("p"):
                self._note_onset(f)
                self.stats["dropped"] += 1
                return
            if f.kind == "burst" and f.active(self.t):
                self._note_onset(f)
                self.stats["dropped"] += 1
                return
            if f.kind == "dup" and self.rng.random() < f.get("p"):
                self._note_onset(f)
                copies = 2
            if f.kind == "crc" and self.rng.random() < f.get("p"):
                self._note_onset(f)
                buf = bytearray(msg.data)
                if buf:
                    buf[CRC_BYTE] ^= 1 << self.rng.randrange(8)
                    msg = can.Message(
                        arbitration_id=msg.arbitration_id,
                        data=bytes(buf),
                        is_extended_id=False,
                        timestamp=msg.timestamp,
                    )
                    self.stats["corrupted"] += 1
        if copies == 2:
            self.stats["duplicated"] += 1
        for _ in range(copies):
            if delay_s > 0:
                self.stats["delayed"] += 1
                self.seq += 1
                heapq.heappush(self.queue, (time.monotonic() + delay_s, self.seq, dest, msg))
            else:
                self._send(dest, msg)

    def _send(self, bus: BusIO, msg: can.Message) -> None:
        try:
            bus.send(msg, timeout=0.05)
            self.stats["forwarded"] += 1
        except (can.CanError, OSError):
            self.stats["send_errors"] += 1

    # ---- timed work
    def release_due(self) -> None:
        now = time.monotonic()
        while self.queue and self.queue[0][0] <= now:
            _, _, bus, msg = heapq.heappop(self.queue)
            self._send(bus, msg)

    def do_flood(self) -> None:
        now = time.monotonic()
        elapsed = now - self.last_flood
        self.last_flood = now
        for f in self.faults:
            if f.kind != "flood" or not f.active(self.t):
                continue
            self._note_onset(f)
            self.flood_credit += f.get("rate") * min(elapsed, 0.1)
            while self.flood_credit >= 1.0:
                self.flood_credit -= 1.0
                try:
                    self.fw_bus.send(self.flood.frame(), timeout=0.01)
                    self.stats["flooded"] += 1
                except (can.CanError, OSError, ValueError):
                    self.stats["flood_send_errors"] += 1

    def next_wake(self) -> float:
        wake = 0.01 if any(f.kind == "flood" for f in self.faults) else 0.1
        if self.queue:
            wake = min(wake, max(0.0, self.queue[0][0] - time.monotonic()))
        return wake

    def run(self) -> None:
        buses = [(self.plant_bus, True), (self.fw_bus, False)]
        fds = {b.bus.fileno(): (b, to_fw) for b, to_fw in buses}
        while not self.stop:
            try:
                ready, _, _ = select.select(list(fds), [], [], self.next_wake())
            except InterruptedError:
                continue
            except (OSError, ValueError):
                break
            for fd in ready:
                bus, to_fw = fds[fd]
                while True:
                    try:
                        msg = bus.recv_nowait()
                    except (can.CanError, OSError):
                        self.stop = True
                        break
                    if msg is None:
                        break
                    self.process(msg, to_fw)
            self.release_due()
            self.do_flood()
        self.stats["flood_kinds"] = dict(self.flood.counts)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hil.gateway", description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="socketcan")
    p.add_argument("--plant-channel", default="vcan0")
    p.add_argument("--fw-channel", default="vcan1")
    p.add_argument("--fault", required=True, help="fault SPEC (hil/faults.py)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--stats", type=Path)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        faults = parse_spec(args.fault)
    except FaultSpecError as exc:
        print(f"gateway: error: {exc}", file=sys.stderr)
        return 2
    codec = Codec()
    try:
        plant_bus = can.Bus(
            interface=args.interface,
            channel=args.plant_channel,
            can_filters=_filters(codec, TO_FW_NAMES),
        )
        fw_bus = can.Bus(
            interface=args.interface,
            channel=args.fw_channel,
            can_filters=_filters(codec, TO_PLANT_NAMES),
        )
    except (can.CanError, OSError, ValueError) as exc:
        print(f"gateway: error: cannot open the buses: {exc}", file=sys.stderr)
        return 2
    for b in (plant_bus, fw_bus):
        enlarge_receive_buffer(b)
    gw = Gateway(plant_bus, fw_bus, faults, args.seed)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        gw.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print("gateway: ready", flush=True)
    try:
        gw.run()
    finally:
        plant_bus.shutdown()
        fw_bus.shutdown()
    if args.stats:
        args.stats.write_text(json.dumps(gw.stats) + "\n")
    print(f"gateway: stopped: {json.dumps(gw.stats)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
