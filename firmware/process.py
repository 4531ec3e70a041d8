"""`python -m firmware`: the WSP board as its own process on a CAN bus.

Receives the encoder frames (CRC, alive counter, length and id checked; failures
counted and ignored) into the board's latest-value buffers, ticks the core at
10 Hz and sends ValveCommand, WspStatus and WspCreep (``can_dbc.BoardFrames``).

Modes:
- realtime: its own scheduler on the monotonic clock with absolute deadlines
  (tick k at t0 + k * the calibration's ``tick_period_s``, 100 ms: no drift),
  measuring tick jitter and overruns;
- lockstep: it ticks on the plant's Sync frame, as a board ticks on its timer
  interrupt, and answers with the Sync's tick number.
On SIGINT/SIGTERM, a bus error, a bus that goes away or any unexpected error, it
sends the valves de-energised (fill) if the bus still takes frames, and exits with one
line saying why (never a traceback); a signal ends with status 0, the rest with 1.
Whatever happens to this process, the valve drivers fall back to fill by themselves
when its commands stop (plant_sim: `--fallback`).

The status frame carries the core's fault bits 0..15 (firmware.faults); the statistics
(`--stats`) hold every fault code's counter and a log of the ticks where the fault
bits changed (the first 2000 changes), for the fault campaign.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

import can

from can_dbc import (
    ENCODER_MESSAGES,
    SYNC_PERIOD_S,
    WSP_BOARD,
    AliveCounterChecker,
    BoardFrames,
    Codec,
    FrameError,
    received_by,
)
from can_dbc.bus import BusIO, BusOpenError, add_bus_arguments, enlarge_receive_buffer, open_bus
from firmware.board import Board
from firmware.calibration import CalibrationError, load_calibration
from firmware.faults import NAMES, STATUS_MASK, describe
from firmware.fixed import Q16_SHIFT
from firmware.scheduling import set_realtime_priority

FAULT_LOG_MAX = 2000
ENCODER_COUNTER_MAX_DELTA = 3  # E2E MaxDeltaCounter: up to 2 lost frames still fresh
SPIN_S = 0.002  # realtime: poll instead of sleeping this close to a deadline


class FirmwareNode:
    """The board on a bus. `handle()` takes frames, `tick()` runs the core and sends."""

    def __init__(self, bus: can.BusABC, board: Board, controller: str = "paper") -> None:
        self.bus = bus
        self.io = BusIO(bus)
        self.board = board
        self.controller = controller
        self.codec = Codec()
        self.counters = AliveCounterChecker(max_delta=ENCODER_COUNTER_MAX_DELTA)
        self.frames = BoardFrames(Q16_SHIFT)
        self.encoder_index = {self.codec.frame_id(n): j for j, n in enumerate(ENCODER_MESSAGES)}
        self.encoder_name = dict(enumerate(ENCODER_MESSAGES))
        self.sync_id = self.codec.frame_id("Sync")
        self.known_ids = {self.codec.frame_id(n) for n in self.codec.message_names}
        self.rejected: dict[str, int] = {}
        self.frames_in = 0
        self.ticks = 0
        self.send_errors = 0
        self.stop = False
        self.last_error = ""
        self.fault_log: list[tuple[int, int]] = []
        self._last_faults = 0

    def _reject(self, kind: str) -> None:
        self.rejected[kind] = self.rejected.get(kind, 0) + 1

    def handle(self, msg: can.Message) -> int | None:
        """Take one received frame. Returns the tick number of a Sync frame, else None."""
        self.frames_in += 1
        aid = msg.arbitration_id
        j = self.encoder_index.get(aid)
        if j is None and aid != self.sync_id:
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                self._reject("FrameFormatError")
            elif aid not in self.known_ids:
                self._reject("UnknownFrameError")
            return None  # other nodes' frames (valve commands, truth): not for the board
        try:
            name, sig = self.codec.decode_message(msg, scaling=False)
        except FrameError as exc:
            self._reject(type(exc).__name__)
            return None
        if j is not None:
            check = self.counters.update(name, int(sig["AliveCounter"]))
            if not check.ok:
                self._reject(f"counter_{check.status.name.lower()}")
                return None
            self.board.on_encoder(
                j, int(sig["PulseCount"]), int(sig["EdgeTime"]), int(sig["SampleTime"])
            )
            return None
        return int(sig["Tick"])

    def tick(self, tick_no: int | None = None) -> None:
        """One core step on the buffered readings, then send the three WSP frames."""
        out = self.board.tick()
        self.ticks += 1
        t = self.frames.tick_raw(out.tick if tick_no is None else tick_no)
        if out.faults != self._last_faults and len(self.fault_log) < FAULT_LOG_MAX:
            self.fault_log.append((t, out.faults))
        self._last_faults = out.faults
        fr = self.frames
        if self.controller == "paper":
            bits = fr.valve_bits(out.no_cmd, out.nc_cmd)
            modes: list[int] | tuple[int, ...] = out.bogie_state
        else:  # valves never energised, every bogie reported OFF
            bits = 0
            modes = (0,) * len(out.bogie_state)
        self._send("ValveCommand", fr.valve_signals(bits, t))
        status = fr.status_raw(out.v_est, modes, out.faults & STATUS_MASK)
        self._send("WspStatus", fr.status_signals(status, t))
        self._send("WspCreep", fr.creep_signals(fr.creep_raw(out.creep)))

    def send_safe_state(self) -> None:
        """Valves de-energised on every bogie: fill, brakes applied."""
        self._send("ValveCommand", self.frames.valve_signals(0, self.board.state.tick))

    def fault_counters(self) -> dict[str, int]:
        """Onset counter of every fault code that occurred (firmware.faults names)."""
        counts = self.board.state.fault_count
        out: dict[str, int] = {}
        for bit in range(len(counts)):
            if counts[bit]:
                out[NAMES.get(1 << bit) or describe(1 << bit)[0]] = counts[bit]
        return out

    def _send(self, name: str, raw: dict[str, Any]) -> None:
        try:
            self.io.send(self.codec.make_message(name, raw, scaling=False), timeout=0.05)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self.last_error = str(exc)
            if isinstance(exc, OSError) and exc.errno in (19, 6, 100):  # ENODEV, ENXIO, ENETDOWN
                self.last_error = f"the bus went away ({exc})"
                self.stop = True

    def _recv(self, timeout: float) -> can.Message | None:
        try:
            return self.io.recv(timeout)
        except (can.CanError, OSError) as exc:
            self.last_error = f"bus receive failed: {exc}"
            self.stop = True
            return None

    def run_lockstep(self) -> None:
        while not self.stop:
            msg = self._recv(0.1)
            while msg is not None and not self.stop:  # then what is queued, without waiting
                tick_no = self.handle(msg)
                if tick_no is not None:
                    self.tick(tick_no)
                msg = self._recv(0.0)

    def run_realtime(self, stats: dict[str, Any]) -> None:
        """Absolute deadlines t0 + k * period on the monotonic clock, the period being
        the calibration's ``tick_period_s`` (the one the core's dt assumes)."""
        period_s = self.board.calibration.tick_period_s
        jitter_us: list[float] = []
        overruns = 0
        t0 = time.monotonic() + period_s
        k = 0
        while not self.stop:
            deadline = t0 + k * period_s
            now = time.monotonic()
            if now < deadline:
                # Sleep in the bus wait until SPIN_S before the deadline, then poll:
                # timer wake-ups are coarse (and much coarser in an emulated guest).
                left = deadline - now
                msg = self._recv(min(left - SPIN_S, 0.1) if left > SPIN_S else 0.0)
                if msg is not None:
                    self.handle(msg)
                continue
            jitter_us.append((now - deadline) * 1e6)
            self.tick()
            k += 1
            late = time.monotonic() - (t0 + k * period_s)
            if late > 0:  # the next deadline already passed: an overrun; skip to the future
                skipped = int(late // period_s) + 1
                overruns += skipped
                k += skipped
        stats["jitter_us"] = jitter_us
        stats["overruns"] = overruns


def board_filters() -> list[dict[str, int]]:
    """Kernel-side acceptance filters: the board listens to Sync and the encoders only.

    Frames outside them never reach the process (as a CAN controller's hardware
    filters would drop them); the in-process checks still count anything odd that
    matches, e.g. a wrong DLC or a bad CRC on an encoder id."""
    codec = Codec()
    ids = [codec.frame_id(n) for n in received_by(WSP_BOARD)]
    return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m firmware", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--controller", choices=("paper", "off"), default="paper")
    p.add_argument("--calibration", help="calibration TOML (default: firmware/calibration)")
    p.add_argument("--pulses-per-rev", type=int, help="override the calibration's encoder ppr")
    p.add_argument("--stats", type=Path, help="write run statistics (JSON) here at exit")
    p.add_argument(
        "--rt-priority",
        type=_rt_priority,
        metavar="1-99",
        help="run the tick loop as SCHED_FIFO at this priority (needs CAP_SYS_NICE or "
        "an rtprio limit; without them a warning, and the normal policy)",
    )
    return p


def _rt_priority(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 99:
        raise argparse.ArgumentTypeError(f"must be an integer from 1 to 99, not {text!r}")
    return n


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cal = load_calibration(args.calibration)
        if args.pulses_per_rev:
            import dataclasses

            cal = dataclasses.replace(cal, pulses_per_rev=args.pulses_per_rev)
        if args.mode == "lockstep" and abs(cal.tick_period_s - SYNC_PERIOD_S) > 1e-9:
            raise CalibrationError(
                args.calibration or "the default calibration",
                "timing.tick_period_s",
                f"is {cal.tick_period_s} s, but lockstep ticks on every Sync "
                f"({SYNC_PERIOD_S} s, the cycle time of Sync in wsp.dbc)",
                f"use {SYNC_PERIOD_S} s in lockstep, or run --mode realtime",
            )
        bus = open_bus(args, can_filters=board_filters())
        enlarge_receive_buffer(bus)
    except (CalibrationError, BusOpenError) as exc:
        print(f"firmware: error: {exc}", file=sys.stderr)
        return 2
    node = FirmwareNode(bus, Board(cal), args.controller)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        node.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    stats: dict[str, Any] = {"mode": args.mode, "controller": args.controller}
    if args.rt_priority:
        stats["scheduling"] = set_realtime_priority(args.rt_priority, "firmware")
    print("firmware: ready", flush=True)
    try:
        if args.mode == "lockstep":
            node.run_lockstep()
        else:
            node.run_realtime(stats)
    except KeyboardInterrupt:
        pass
    except Exception as exc:  # any failure ends in the safe state, one line
        node.last_error = f"internal error: {type(exc).__name__}: {exc}"
    finally:
        try:
            node.send_safe_state()
        finally:
            try:
                bus.shutdown()
            except Exception:  # a bus already gone cannot be shut cleanly
                pass
    stats.update(
        ticks=node.ticks,
        frames_in=node.frames_in,
        rejected=node.rejected,
        send_errors=node.send_errors,
        last_error=node.last_error,
        fault_counters=node.fault_counters(),
        fault_log=node.fault_log,
        cpu_time_s=round(sum(os.times()[:2]), 3),
    )
    if args.stats:
        args.stats.write_text(json.dumps(stats) + "\n")
    if node.last_error:
        print(f"firmware: stopped: {node.last_error}; valves de-energised", file=sys.stderr)
        return 1
    print(f"firmware: stopped after {node.ticks} ticks; valves de-energised", flush=True)
    return 0
