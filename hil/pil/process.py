"""`python -m hil.pil`: the board image on QEMU as the HIL run's firmware process.

The command line of ``python -m firmware`` (mode, controller, encoder pulses per
revolution, statistics file, realtime priority, bus): it starts QEMU with the image
for those settings (hil.pil.image; built beforehand by ``hil.firmwares``' prepare),
opens the board's UART with python-can's ``slcan`` interface (python-can sends the
adapter's open sequence: close, bitrate S6, open), bridges frames between it and the
bus (hil.pil.bridge) and prints ``firmware: ready`` once the board has answered.

Lockstep runs QEMU with ``-icount`` (hil.pil.qemu): the board ticks on each Sync,
and its tick profile is in instructions. Realtime runs QEMU on the host's clock: the
board ticks on its SysTick; the jitter is measured here, on the arrival of its
ValveCommand frames, against a 100 ms schedule.

On SIGTERM or SIGINT: forwarding to the board stops, its counters are read, and the
channel is closed with python-can (slcan ``C``), on which the board drives its
valves de-energised and sends the ValveCommand saying so (forwarded to the bus); then
QEMU ends. A board or UART that fails ends the process with one line (status 1); the
valve drivers fall back to fill by themselves when the board's commands stop.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import IO, Any

import can

from can_dbc import SYNC_PERIOD_S
from can_dbc.bus import BusOpenError, add_bus_arguments, enlarge_receive_buffer, open_bus
from firmware.process import board_filters
from firmware.scheduling import set_realtime_priority
from hil.errors import UserError
from hil.pil.bridge import Bridge
from hil.pil.image import image_path
from hil.pil.qemu import ICOUNT_SHIFT, QemuBoard, QemuSettings
from hil.pil.service import BoardCounters
from hil.pil.uml import GuestBoard, guest_board

BITRATE = 500000  # the adapter's bitrate command (S6); the link itself is the UART
SERIAL_TIMEOUT_S = 0.05  # pyserial's read timeout under python-can's slcan reads
ANSWER_TIMEOUT_S = 10.0  # the board's first answer (QEMU start included)
COUNTERS_TIMEOUT_S = 2.0  # the board's whole counters answer, per request
CLOSE_ANSWER_S = 2.0  # the board's ValveCommand after slcan C
# The whole closing sequence; below hil.hil_run's 10 s grace between SIGTERM and kill,
# so the statistics are written even when the board's line stalls.
CLOSE_BUDGET_S = 7.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hil.pil", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--controller", choices=("paper", "adaptive", "off"), default="adaptive")
    p.add_argument(
        "--nvm",
        type=Path,
        metavar="FILE",
        help="accepted for the firmware command line; the emulated board keeps no "
        "non-volatile memory (it powers up with factors of 1 and reports NO_NVM)",
    )
    p.add_argument("--pulses-per-rev", type=int, help="the encoders' ppr the image is built for")
    p.add_argument("--stats", type=Path, help="write run statistics (JSON) here at exit")
    p.add_argument("--rt-priority", type=int, metavar="1-99", help="SCHED_FIFO for QEMU")
    p.add_argument("--image", type=Path, help="board image (default: the one for these settings)")
    p.add_argument("--qemu-log", type=Path, help="QEMU's output (default: beside --stats)")
    return p


def realtime_jitter(arrivals_s: list[float], period_s: float) -> tuple[list[float], int]:
    """Lateness of each arrival against the schedule t0 + k * period that the earliest
    arrival fits (us, all >= 0), and the ticks the schedule has no arrival for."""
    if not arrivals_s:
        return [], 0
    first = arrivals_s[0]
    ks = [round((t - first) / period_s) for t in arrivals_s]
    offsets = [t - first - k * period_s for t, k in zip(arrivals_s, ks, strict=True)]
    t0 = first + min(offsets)
    jitter = [round((t - t0 - k * period_s) * 1e6, 1) for t, k in zip(arrivals_s, ks, strict=True)]
    missing = (ks[-1] + 1) - len(set(ks))
    return jitter, missing


class _Stop:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signal = signum
        self.event.set()


class _BoardClose:
    """The board's closing sequence in a thread of its own, bounded in time: its
    counters (asked again once if the first answer is incomplete), slcan C and the
    ValveCommand that answers it, then the bridge's reads stop and the slcan bus
    shuts down; `notes` say what the board did not answer in time (the statistics'
    ``board_close``). python-can's slcan writes wait until the serial line has sent
    every byte (pyserial's flush), so a stalled line would hold the process past its
    grace; `run` returns False then, and `stage` names the step that did not finish.
    With `talk` False (the board gone or the bridge failed) only the shutdown is done."""

    def __init__(self, bridge: Bridge, board: can.BusABC, talk: bool) -> None:
        self.bridge = bridge
        self.board = board
        self.talk = talk
        self.counters = BoardCounters()
        self.error = ""
        self.stage = "starting"
        self.notes: list[str] = []  # what the board did not answer in time

    def run(self, budget_s: float) -> bool:
        worker = threading.Thread(target=self._close, name="board-close", daemon=True)
        worker.start()
        worker.join(budget_s)
        return not worker.is_alive()

    def _close(self) -> None:
        bridge = self.bridge
        if self.talk:
            try:
                for attempt in (1, 2):
                    self.stage = f"asking the board for its counters (attempt {attempt})"
                    self.counters = bridge.read_counters(COUNTERS_TIMEOUT_S)
                    if self.counters.complete:
                        break
                    self.notes.append(
                        f"counters incomplete after {COUNTERS_TIMEOUT_S:.0f} s (try {attempt})"
                    )
                self.stage = "sending slcan C"
                bridge.valve_seen.clear()
                bridge.close_channel()
                self.stage = "waiting for the board's ValveCommand after slcan C"
                if not bridge.valve_seen.wait(CLOSE_ANSWER_S):
                    self.notes.append(f"no ValveCommand within {CLOSE_ANSWER_S:.0f} s of slcan C")
            except (can.CanError, OSError) as exc:
                self.error = f"closing the board failed: {exc}"
        self.stage = "stopping the bridge's reads from the board"
        bridge.stop_up()
        self.stage = "closing the board's serial line"
        try:
            self.board.shutdown()
        except (can.CanError, OSError):
            pass
        self.stage = "done"


def _profile_stats(bridge: Bridge, lockstep: bool) -> dict[str, Any]:
    prof = bridge.profile
    cal = bridge.calibration
    out: dict[str, Any] = {"ticks_profiled": len(prof.tick_counts)}
    if cal is not None:
        out["clock_calibration"] = {
            "overhead_counts": cal.overhead_counts,
            "nops_counts": cal.nops_counts,
            "nops": cal.nops,
            "counts_per_instruction": round(cal.counts_per_instruction, 4),
        }
    if prof.tick_counts and cal is not None and lockstep:
        insns = [cal.instructions(c) for c in prof.tick_counts]
        out["instructions_per_tick"] = {
            "median": statistics.median(insns),
            "worst": max(insns),
            "first_tick": insns[0],
        }
    if prof.tick_counts and not lockstep:
        from hil.pil.service import COUNTS_PER_US

        out["tick_time_us"] = {
            "median": statistics.median(prof.tick_counts) / COUNTS_PER_US,
            "worst": max(prof.tick_counts) / COUNTS_PER_US,
        }
        lat = [c / COUNTS_PER_US for c in prof.latency_counts]
        out["board_wake_latency_us"] = {"median": statistics.median(lat), "worst": max(lat)}
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    lockstep = args.mode == "lockstep"
    try:
        image = args.image or image_path(args.mode, args.controller, args.pulses_per_rev)
    except UserError as exc:
        print(f"firmware: error: {exc}", file=sys.stderr)
        return 2
    if args.nvm is not None:
        print(
            f"firmware: NVM NO_NVM: the emulated board keeps no non-volatile memory, "
            f"{args.nvm} is not read or written; factors of 1",
            file=sys.stderr,
        )
    log_path = args.qemu_log or (args.stats.parent / "qemu.log" if args.stats else None)
    log: IO[bytes] = open(log_path or os.devnull, "wb")  # noqa: SIM115
    stats: dict[str, Any] = {"mode": args.mode, "controller": args.controller, "firmware": "m4"}
    if args.rt_priority and not lockstep:  # inherited by QEMU's threads
        stats["scheduling"] = set_realtime_priority(args.rt_priority, "firmware")
    settings = QemuSettings(image, ICOUNT_SHIFT if lockstep else None)
    qemu: QemuBoard | GuestBoard | None = None
    board: can.BusABC | None = None
    bus: can.BusABC | None = None
    try:
        guest = guest_board()
        if guest is not None:  # the host runs the board (hil.pil.uml)
            qemu = guest
            stats["qemu"] = {"host": guest.start(settings)}
            uart = guest.uart
        else:
            local = QemuBoard(settings, log)
            qemu = local
            uart = local.pty
            stats["qemu"] = {"argv": settings.argv()}
        board = open_bus(
            None,
            interface="slcan",
            channel=uart,
            bitrate=BITRATE,
            sleep_after_open=0,
            timeout=SERIAL_TIMEOUT_S,
        )
        bus = open_bus(args, can_filters=board_filters())
        enlarge_receive_buffer(bus)
    except (UserError, BusOpenError, OSError) as exc:
        print(f"firmware: error: {exc}", file=sys.stderr)
        for b in (board, bus):
            if b is not None:
                b.shutdown()
        if qemu is not None:
            qemu.stop()
        log.close()
        return 2
    bridge = Bridge(board, bus)
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    last_error = ""
    counters = BoardCounters()
    try:
        bridge.start()
        bridge.request(bridge.ids.calibration)
        bridge.request(bridge.ids.profile)
        if not bridge.calibrated.wait(ANSWER_TIMEOUT_S):
            raise UserError(
                f"the board does not answer on its UART ({uart}); see {log_path or 'QEMU'}"
            )
        print(f"firmware: ready (board on {uart})", flush=True)
        while not stop.event.wait(0.2):
            if bridge.error:
                break
            if not qemu.alive():
                last_error = "the board stopped: QEMU exited"
                break
    except UserError as exc:
        last_error = str(exc)
    except Exception as exc:  # any failure: one line, the board closed below
        last_error = f"internal error: {type(exc).__name__}: {exc}"
    finally:
        bridge.stop_down()
        talk = bridge.calibrated.is_set() and qemu.alive() and not bridge.error
        closing = _BoardClose(bridge, board, talk)
        if not closing.run(CLOSE_BUDGET_S):
            last_error = last_error or (
                f"the board's UART ({uart}) did not take the closing sequence within "
                f"{CLOSE_BUDGET_S:.0f} s (a stalled serial line): {closing.stage}"
            )
        counters = closing.counters
        last_error = last_error or closing.error
        bridge.stop_up()
        last_error = last_error or bridge.error
        try:
            bus.shutdown()
        except (can.CanError, OSError):
            pass
        stats["qemu_exit"] = qemu.stop()  # None: the host's QEMU goes on
        log.close()
    link = counters.link
    stats.update(
        ticks=link.get("ticks", 0),
        frames_in=link.get("frames_in", 0),
        rejected=counters.rejected,
        send_errors=link.get("send_errors", 0),
        last_error=last_error,
        fault_counters=counters.fault_counters,
        fault_log=[],  # the board keeps none; WspStatus in the trace carries the bits
        link=link,
        counters_complete=counters.complete,
        board_close=closing.notes,
        bridge={"to_board": bridge.to_board, "to_bus": bridge.to_bus},
        # this process and (when it ran it) QEMU; a host session's QEMU is not counted
        cpu_time_s=round(sum(os.times()[:4]), 3),
        **_profile_stats(bridge, lockstep),
    )
    if not lockstep:
        jitter, missing = realtime_jitter(bridge.valve_times_s[:-1], SYNC_PERIOD_S)
        stats["jitter_us"] = jitter
        stats["overruns"] = link.get("overruns", 0) + missing
    if args.stats:
        args.stats.write_text(json.dumps(stats) + "\n")
    if last_error:
        print(f"firmware: stopped: {last_error}; valves de-energised", file=sys.stderr)
        return 1
    print(f"firmware: stopped after {stats['ticks']} ticks; valves de-energised", flush=True)
    return 0
