"""`python -m firmware`: the WSP board as its own process on a CAN bus.

Receives the encoder frames (CRC, alive counter, length and id checked; failures
counted and ignored) into the board's latest-value buffers, ticks the core at
10 Hz and sends ValveCommand, WspStatus and WspCreep (``can_dbc.BoardFrames``), and
the diagnostics WspDiag1/WspDiag2 (learned wheel factors, NVM load result, logic)
once at power-up and after every tenth tick.

Non-volatile memory (``--nvm FILE``, firmware.nvm): at start the learned wheel factors
are read from FILE and handed to the core (``core.load_factors``), rounded to the
diagnostics' resolution (2**-16, can_dbc) so that the power-up diagnostics carry
exactly the factors the core starts from. A missing or corrupt record (truncated, bad
magic, version or CRC, a factor out of the calibrated band) means factors of 1: one
log line (stderr) and the NvmLoad code of the diagnostics say which, the board runs
on. The factors are saved (atomically: temporary file, fsync, rename) when the
vehicle comes to a stop (v_est falls below the WSP cut-off speed after running above
it; nothing is learned that slow or while braking, so these are the factors it will
stand with) and at every exit the process sees (SIGTERM, SIGINT, the bus gone, an
internal error, the end of the run); a SIGKILL saves nothing, as a board losing power
between two saves.

``--controller`` names the logic: ``paper`` (calibration paper.toml) or ``adaptive``
(the default calibration) drive the valves; ``off`` runs the core on the default
calibration but never energises a valve. ``--calibration FILE`` replaces the named
controller's file; its ``[logic] mode`` must be that controller's logic.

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
from firmware import nvm
from firmware.board import Board
from firmware.calibration import (
    Calibration,
    CalibrationError,
    calibration_path,
    load_calibration,
)
from firmware.diagnostics import learned_flags
from firmware.faults import NAMES, STATUS_MASK, describe
from firmware.fixed import Q16_SHIFT, WHEEL_FACTOR_SHIFT
from firmware.scheduling import set_realtime_priority

FAULT_LOG_MAX = 2000
ENCODER_COUNTER_MAX_DELTA = 3  # E2E MaxDeltaCounter: up to 2 lost frames still fresh
SPIN_S = 0.002  # realtime: poll instead of sleeping this close to a deadline
DRAIN_MAX = 1024  # realtime: frames folded in at one deadline (a 100 ms tick brings ~70)
CONTROLLERS = ("paper", "adaptive", "off")
"""``--controller``: the logic that drives the valves, or ``off`` (valves never energised)."""


def calibration_for(controller: str, path: str | None) -> Calibration:
    """The calibration of ``controller``: ``path`` or the controller's own file
    (firmware.calibration.CALIBRATION_OF; ``off``: the default). A file whose
    ``[logic] mode`` is not the named logic is a CalibrationError."""
    cal = load_calibration(calibration_path(controller, path))
    if path and controller != "off" and cal.mode != controller:
        raise CalibrationError(
            path,
            "logic.mode",
            f"is {cal.mode!r}, but the firmware was started with --controller {controller}",
            f"use --controller {cal.mode}, or a calibration with mode = {controller!r}",
        )
    return cal


class FirmwareNode:
    """The board on a bus. `handle()` takes frames, `tick()` runs the core and sends."""

    def __init__(
        self,
        bus: can.BusABC,
        board: Board,
        controller: str = "paper",
        nvm_path: Path | None = None,
    ) -> None:
        self.bus = bus
        self.io = BusIO(bus)
        self.board = board
        self.controller = controller
        self.drives_valves = controller != "off"
        self.codec = Codec()
        self.counters = AliveCounterChecker(max_delta=ENCODER_COUNTER_MAX_DELTA)
        self.frames = BoardFrames(Q16_SHIFT, factor_frac_bits=WHEEL_FACTOR_SHIFT)
        self.nvm_path = nvm_path
        self.nvm_load = nvm.NvmRead(nvm.NO_NVM, None, "not loaded yet")
        self.nvm_saves = 0
        self.nvm_error = ""
        self._nvm_code = self.frames.nvm_code(nvm.NO_NVM)
        self._logic_code = self.frames.logic_code(board.calibration.mode)
        self._moving = False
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
        self._held: can.Message | None = None  # realtime: received after the last deadline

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

    def power_up(self) -> nvm.NvmRead:
        """Load the factors from the NVM (after the core's init), rounded to the
        diagnostics' resolution, and send the power-up diagnostics."""
        found = nvm.read(self.nvm_path)
        if found.factors is not None:
            on_wire = tuple(self.frames.factor_on_wire(f) for f in found.factors)
            found = found._replace(factors=on_wire)
        self.nvm_load = nvm.power_up(self.board.state, found)
        self._nvm_code = self.frames.nvm_code(self.nvm_load.status)
        self.send_diagnostics(startup=1)
        return self.nvm_load

    def save_factors(self) -> bool:
        """Write the core's factors to the NVM file (if any); False on failure, which
        ``nvm_error`` keeps until a later save succeeds."""
        if self.nvm_path is None:
            return True
        try:
            nvm.write(self.nvm_path, self.board.state.wheel_factor)
        except (OSError, ValueError) as exc:
            self.nvm_error = f"NVM {self.nvm_path} not saved: {exc}"
            return False
        self.nvm_saves += 1
        self.nvm_error = ""
        return True

    def send_diagnostics(self, startup: int = 0) -> None:
        """WspDiag1..N: the core's factors and learned flags, the NVM result, the logic."""
        st = self.board.state
        d = self.frames.diag_raw(
            startup, self._nvm_code, self._logic_code, learned_flags(st), st.wheel_factor
        )
        for name, signals in self.frames.diag_signals(d).items():
            self._send(name, signals)

    def tick(self, tick_no: int | None = None) -> None:
        """One core step on the buffered readings, then send the WSP frames."""
        out = self.board.tick()
        self.ticks += 1
        t = self.frames.tick_raw(out.tick if tick_no is None else tick_no)
        if out.faults != self._last_faults and len(self.fault_log) < FAULT_LOG_MAX:
            self.fault_log.append((t, out.faults))
        self._last_faults = out.faults
        fr = self.frames
        if self.drives_valves:
            bits = fr.valve_bits(out.no_cmd, out.nc_cmd, out.pulse_ms)
            modes: list[int] | tuple[int, ...] = out.bogie_state
        else:  # valves never energised, every bogie reported OFF
            bits = 0
            modes = (0,) * len(out.bogie_state)
        self._send("ValveCommand", fr.valve_signals(bits, t))
        status = fr.status_raw(out.v_est, modes, out.faults & STATUS_MASK)
        self._send("WspStatus", fr.status_signals(status, t))
        self._send("WspCreep", fr.creep_signals(fr.creep_raw(out.creep)))
        if fr.diag_due(self.board.ticks):
            self.send_diagnostics()
        if out.v_est >= self.board.state.cutoff:
            self._moving = True
        elif self._moving:  # below the cut-off: the vehicle is coming to a stop, save
            self._moving = False
            self.save_factors()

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

    def drain(self, deadline_wall_s: float) -> None:
        """Fold in every frame received up to the deadline (``deadline_wall_s``, wall
        clock, as the receive time stamps), without waiting; the first frame received
        after it is held for the next tick.

        A board's receive interrupt takes each frame as it arrives and its timer ticks
        on time, so at a tick its latest-value buffers hold exactly the frames on the
        bus before that instant. A process woken late may find frames still queued in
        its socket, some from before the deadline and some after: without this the tick
        would see some wheelsets' latest sample and others' older one, or readings newer
        than its deadline. The host C firmware does the same (firmware/c/linux)."""
        if self._held is not None:
            if self._held.timestamp > deadline_wall_s:
                return
            self._take_held()
        for _ in range(DRAIN_MAX):
            msg = self._recv(0.0)
            if msg is None or self.stop:
                return
            if msg.timestamp > deadline_wall_s:
                self._held = msg
                return
            self.handle(msg)

    def _take_held(self) -> None:
        """Handle the frame `drain` held back, if any."""
        if self._held is not None:
            held, self._held = self._held, None
            self.handle(held)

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
                    self._take_held()  # received after the last deadline, so first
                    self.handle(msg)
                continue
            jitter_us.append((now - deadline) * 1e6)
            self.drain(deadline + time.time() - time.monotonic())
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
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default="adaptive",
        help="the logic driving the valves (paper: calibration paper.toml, adaptive: "
        "default.toml), or off (the core runs, valves never energised)",
    )
    p.add_argument(
        "--calibration", help="calibration TOML (default: the controller's, firmware/calibration)"
    )
    p.add_argument(
        "--nvm",
        type=Path,
        metavar="FILE",
        help="the board's non-volatile memory: learned wheel factors loaded at start, "
        "saved at a stop and at exit (missing or corrupt: factors of 1)",
    )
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
        cal = calibration_for(args.controller, args.calibration)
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
    node = FirmwareNode(bus, Board(cal), args.controller, args.nvm)
    loaded = node.power_up()
    if loaded.status != nvm.LOADED:
        print(f"firmware: NVM {loaded.status}: {loaded.detail}; factors of 1", file=sys.stderr)
    else:
        print(f"firmware: NVM LOADED: {loaded.detail}", file=sys.stderr)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        node.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    stats: dict[str, Any] = {
        "mode": args.mode,
        "controller": args.controller,
        "logic": cal.mode,
        "calibration": str(calibration_path(args.controller, args.calibration)),
    }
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
            node.save_factors()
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
        nvm={
            "path": None if args.nvm is None else str(args.nvm),
            "load": node.nvm_load.status,
            "detail": node.nvm_load.detail,
            "saves": node.nvm_saves,
            "error": node.nvm_error,
        },
        wheel_factor=list(node.board.state.wheel_factor),
    )
    if args.stats:
        args.stats.write_text(json.dumps(stats) + "\n")
    if node.nvm_error:
        print(f"firmware: error: {node.nvm_error}", file=sys.stderr)
    if node.last_error:
        print(f"firmware: stopped: {node.last_error}; valves de-energised", file=sys.stderr)
        return 1
    print(f"firmware: stopped after {node.ticks} ticks; valves de-energised", flush=True)
    return 1 if node.nvm_error else 0
