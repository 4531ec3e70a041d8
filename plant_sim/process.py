"""`python -m plant_sim`: the bench, the plant on a CAN bus.

Integrates the plant, publishes the six encoder readings at their sample period and
the truth frames at the record period, and applies valve commands.
- lockstep: before tick k the plant sends the encoder readings latched at t_k, then
  Sync(k); it waits for the ValveCommand of tick k (or `--command-timeout`), then
  advances one tick of plant time (Sync's cycle time in the DBC). The command reaches
  the valves after the scenario's latency, exactly as in the in-process loop.
- realtime: paced to the wall clock (absolute deadlines on the monotonic clock);
  a command is applied when it arrives (plus the scenario's latency).
Like a real valve driver, the valves fall back to de-energised (fill) when no valid
command has arrived for `--fallback` seconds (default 0.2 s: the last valid command
is held for at most 2 ticks after it was due). Frames failing CRC, alive counter,
length or id checks are counted and ignored, so they count as no command.
Encoder-level faults for the HIL fault campaign (`--encoder-fault`, grammar in
plant_sim.faultspec, behaviour in plant_sim.encoder.EncoderFault): `stuck:wheel=N,at=S`
(the latch freezes), `dead:wheel=N,at=S` (no more pulses: count and edge time frozen,
sample time runs), `radius:wheel=N,scale=X[,at=S]` (the encoder counts X times the
true angle). `--repeat N` runs the scenario N times in one process
(the soak bench), with 1.5 s of Syncs without encoder frames between runs.
Exit status 0 when the wagon stopped, 1 when the run hit its time limit, 2 on bad
arguments or files.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any, NamedTuple

import can

from can_dbc import SYNC_PERIOD_S, AliveCounterChecker, Codec, FrameError, pulse_step_ms
from can_dbc.bus import BusIO, BusOpenError, add_bus_arguments, enlarge_receive_buffer, open_bus
from can_dbc.raw import SyncReader
from plant_sim.encoder import EncoderFault
from plant_sim.errors import PlantInputError
from plant_sim.faultspec import FaultSpecError
from plant_sim.params import N_BOGIES, N_WHEELSETS, load_params
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import load_scenario
from plant_sim.valve_driver import ValveDriver

REPEAT_GAP_TICKS = 15  # Syncs without encoder frames between repeated runs (> max gap)


# The plant's --encoder-fault errors are the fault grammar's (plant_sim.faultspec).
EncoderFaultError = FaultSpecError


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class Command(NamedTuple):
    """One valid ValveCommand."""

    tick: int
    no: list[int]
    nc: list[int]
    pulse_ms: list[int]
    """Per bogie, ms of the fill or release before the bogie holds (0: the tick)."""


class PlantNode:
    """The plant on a bus: publishes readings and truth, takes valve commands."""

    def __init__(
        self,
        bus: can.BusABC,
        plant: Plant,
        fallback_s: float = 0.2,
        command_timeout_s: float = 2.0,
        truth_period_s: float | None = None,
        all_latches: bool = True,
    ) -> None:
        self.bus = bus
        self.io = BusIO(bus)
        self.plant = plant
        self.codec = Codec()
        # E2E MaxDeltaCounter 3: a command after one or two lost ones is still fresh.
        self.counters = AliveCounterChecker(max_delta=3)
        self.valve_id = self.codec.frame_id("ValveCommand")
        self.pulse_step_ms = pulse_step_ms()
        self.sync = SyncReader()
        h = plant.h
        self.n_tick = int(round(SYNC_PERIOD_S / h))
        self.driver = ValveDriver(h, plant.scenario.run.valve_latency_s)
        truth = plant.scenario.run.record_period_s if truth_period_s is None else truth_period_s
        self.n_record = max(1, int(round(truth / h)))
        # Lockstep without all_latches: only the latch the board reads at each Sync is
        # sent (the intermediate ones would be overwritten unread in its buffer).
        self.n_publish = plant.n_sample if all_latches else self.n_tick
        self.tick_latches_only = not all_latches
        self.n_fallback = max(1, int(round(fallback_s / h)))
        self.command_timeout_s = command_timeout_s
        self.n_last_valid = 0
        self.rejected: dict[str, int] = {}
        self.missed_commands = 0
        self.fallbacks = 0
        self.fallback_times_s: list[float] = []
        self.fallback_after_s: list[float] = []  # time since the last valid command
        self.quiet_encoders = False
        self.in_fallback = False
        self.stop = False
        self.send_errors = 0

    # ---- frames out
    def _send(self, name: str, signals: dict[str, Any], scaling: bool = True) -> None:
        try:
            self.io.send(self.codec.make_message(name, signals, scaling=scaling), timeout=0.05)
        except (can.CanError, OSError):
            self.send_errors += 1

    def publish_encoders(self) -> None:
        if self.quiet_encoders:
            return
        enc = self.plant.encoders
        for j in range(N_WHEELSETS):
            self._send(
                f"EncoderReading{j + 1}",
                {
                    "PulseCount": enc.pulse_count[j],
                    "EdgeTime": enc.edge_time_us[j],
                    "SampleTime": enc.sample_time_us[j],
                },
                scaling=False,
            )

    def publish_truth(self) -> None:
        p = self.plant
        sim_ms = int(round(p.t * 1000))
        x = p.distance_since_brake if p.n > p.n_brake else 0.0
        self._send(
            "PlantTruthMotion",
            {
                "SimTime": sim_ms,
                "VehicleSpeed": _clamp(p.v, 0.0, 65.535),
                "Distance": _clamp(x, 0.0, 16383.75),
            },
        )
        pr = {f"BcPressure{b + 1}": _clamp(p.p_cyl_g(b) / BAR, -32.0, 32.0) for b in range(3)}
        pr["MbpPressure"] = _clamp(p.mbp_g / BAR, -32.0, 32.0)
        self._send("PlantTruthPressure", pr)
        res: dict[str, Any] = {
            "AuxResPressure1": _clamp(p.p_aux_g(0) / BAR, -32.0, 32.0),
            "AuxResPressure2": _clamp(p.p_aux_g(1) / BAR, -32.0, 32.0),
            "AirConsumed": _clamp(p.air_consumed_nl, 0.0, 167772.15),
            "Stopped": 1 if p.stopped else 0,
        }
        for b in range(N_BOGIES):
            res[f"AppliedNO{b + 1}"] = p.w_no[b]
            res[f"AppliedNC{b + 1}"] = p.w_nc[b]
        self._send("PlantTruthReservoir", res)
        self._send(
            "PlantTruthValves",
            {
                f"LongestOutOfFill{b + 1}": _clamp(p.longest_out_of_fill_s[b], 0.0, 655.35)
                for b in range(N_BOGIES)
            },
        )
        wheel = [_clamp(w * r, 0.0, 65.535) for w, r in zip(p.omega, p.radius, strict=True)]
        self._send("PlantTruthWheels1", {f"WheelSpeed{j + 1}": wheel[j] for j in range(4)})
        self._send("PlantTruthWheels2", {f"WheelSpeed{j + 1}": wheel[j] for j in (4, 5)})

    def publish_stop(self) -> None:
        p = self.plant
        self._send(
            "PlantTruthStop",
            {
                "StopDistance": _clamp(p.distance_since_brake, 0.0, 16777.215),
                "StopTime": _clamp(p.t_stop, 0.0, 1048.575),
                "BrakeTime": _clamp(p.n_brake * p.h, 0.0, 1048.575),
            },
        )

    def send_sync(self, k: int) -> None:
        self._send("Sync", self.sync.signals(k, self.plant.t))

    # ---- frames in
    def take_command(self, msg: can.Message) -> Command | None:
        """Decode a ValveCommand; None (counted) if it is not a valid one."""
        if msg.arbitration_id != self.valve_id:
            return None
        try:
            name, sig = self.codec.decode_message(msg, scaling=False)
        except FrameError as exc:
            self.rejected[type(exc).__name__] = self.rejected.get(type(exc).__name__, 0) + 1
            return None
        check = self.counters.update(name, int(sig["AliveCounter"]))
        if not check.ok and check.status.name != "INITIAL":
            key = f"counter_{check.status.name.lower()}"
            self.rejected[key] = self.rejected.get(key, 0) + 1
            return None
        no = [int(sig[f"NO{b + 1}"]) for b in range(N_BOGIES)]
        nc = [int(sig[f"NC{b + 1}"]) for b in range(N_BOGIES)]
        pulse = [int(sig[f"Pulse{b + 1}"]) * self.pulse_step_ms for b in range(N_BOGIES)]
        return Command(int(sig["Tick"]), no, nc, pulse)

    def _recv(self, timeout: float) -> can.Message | None:
        try:
            return self.io.recv(timeout)
        except (can.CanError, OSError):
            self.stop = True
            return None

    def _accept(self, no: list[int], nc: list[int], pulse_ms: list[int] | None = None) -> None:
        self.driver.command(self.plant.n, no, nc, pulse_ms)
        self.n_last_valid = self.plant.n

    def _apply_due(self) -> None:
        p = self.plant
        if self.driver.apply_due(p):
            self.in_fallback = False
        # Fallback once `fallback_s` has passed since the last valid command arrived
        # (default 0.2 s: two consecutive tick commands missing or failing their checks).
        if not self.in_fallback and p.n - self.n_last_valid >= self.n_fallback:
            if any(p.w_no) or any(p.w_nc):
                p.set_valves([0] * N_BOGIES, [0] * N_BOGIES)
            self.in_fallback = True
            self.fallbacks += 1
            if len(self.fallback_times_s) < 1000:
                self.fallback_times_s.append(round(p.t, 3))
                self.fallback_after_s.append(round((p.n - self.n_last_valid) * p.h, 3))

    def _advance(self) -> None:
        p = self.plant
        self._apply_due()
        p.step()
        if p.n % self.n_publish == 0 and not (p.done and self.tick_latches_only):
            # Only the latch a Sync reads: a run that ends on this step has no Sync
            # left to read it.  With every latch, each sample is sent as it is taken.
            self.publish_encoders()
        if p.n % self.n_record == 0 or p.done:
            self.publish_truth()

    def _sync_and_wait(self, k: int) -> bool:
        """Lockstep: Sync(k), then wait for the ValveCommand of tick k."""
        self.send_sync(k)
        deadline = time.monotonic() + self.command_timeout_s
        while not self.stop:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            msg = self._recv(left)
            if msg is None:
                continue
            cmd = self.take_command(msg)
            if cmd is not None and cmd.tick == self.sync.wrap_tick(k):
                self._accept(cmd.no, cmd.nc, cmd.pulse_ms)
                return True
        self.missed_commands += 1
        return False

    def run_lockstep(self, k0: int = 0) -> int:
        """One run to standstill; returns the next tick number."""
        p = self.plant
        self.publish_encoders()
        self.publish_truth()
        k = k0
        while not p.done and not self.stop:
            if p.n % self.n_tick == 0:
                self._sync_and_wait(k)
                k += 1
            self._advance()
        return k

    def gap(self, k: int, ticks: int) -> int:
        """Lockstep Syncs without encoder frames (the board sees its encoders off)."""
        for _ in range(ticks):
            if self.stop:
                break
            self._sync_and_wait(k)
            k += 1
        return k

    def run_realtime(self) -> None:
        p = self.plant
        self.publish_encoders()
        self.publish_truth()
        t0 = time.monotonic()
        k = 0
        while not p.done and not self.stop:
            deadline = t0 + p.n * p.h
            while not self.stop:
                left = deadline - time.monotonic()
                msg = self._recv(max(0.0, left)) if left > 0 else None
                if msg is not None:
                    cmd = self.take_command(msg)
                    if cmd is not None:
                        self._accept(cmd.no, cmd.nc, cmd.pulse_ms)
                if left <= 0:
                    break
            if p.n % self.n_tick == 0:
                self.send_sync(k)
                k += 1
            self._advance()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m plant_sim", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--scenario", required=True, help="scenario name or path")
    p.add_argument("--params", help="wagon parameter file (default: the scenario's wagon)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--fallback", type=float, default=0.2, help="valve fallback time [s]")
    p.add_argument("--command-timeout", type=float, default=2.0, help="lockstep wait [s]")
    p.add_argument(
        "--truth-period",
        type=float,
        help="truth frame period [s] (default: the scenario's record period)",
    )
    p.add_argument(
        "--tick-latches-only",
        action="store_true",
        help="lockstep: send only the encoder latch read at each Sync, not every sample",
    )
    p.add_argument(
        "--encoder-fault",
        action="append",
        default=[],
        help="encoder fault: stuck:wheel=N,at=S | dead:wheel=N,at=S | radius:wheel=N,scale=X",
    )
    p.add_argument("--repeat", type=int, default=1, help="lockstep: run the scenario N times")
    p.add_argument("--rss-log", type=Path, help="with --repeat: append RSS per run (JSON lines)")
    p.add_argument("--stats", type=Path, help="write run statistics (JSON) here at exit")
    return p


def rss_kib(pid: int | str = "self") -> int:
    """Resident set size of a process (default: this one) in KiB (Linux /proc), 0 if unknown."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
        params = load_params(args.params or sc.wagon)
        codec = Codec()
        bus = open_bus(
            args,
            can_filters=[
                {"can_id": codec.frame_id("ValveCommand"), "can_mask": 0x7FF, "extended": False}
            ],
        )
        enlarge_receive_buffer(bus)
    except (PlantInputError, BusOpenError) as exc:
        print(f"plant_sim: error: {exc}", file=sys.stderr)
        return 2
    if args.tick_latches_only and args.mode != "lockstep":
        bus.shutdown()
        print("plant_sim: error: --tick-latches-only needs --mode lockstep", file=sys.stderr)
        return 2
    if args.repeat != 1 and (args.mode != "lockstep" or args.repeat < 1):
        bus.shutdown()
        print("plant_sim: error: --repeat needs --mode lockstep and N >= 1", file=sys.stderr)
        return 2

    def new_plant() -> Plant:
        """A fresh plant with fresh encoder faults (a fault's state is per run)."""
        plant = Plant(params, sc)
        for spec in args.encoder_fault:
            plant.encoders.inject(EncoderFault(spec))
        return plant

    try:
        first_plant = new_plant()
    except FaultSpecError as exc:
        bus.shutdown()
        print(f"plant_sim: error: {exc}", file=sys.stderr)
        return 2
    node = PlantNode(
        bus,
        first_plant,
        args.fallback,
        args.command_timeout,
        truth_period_s=args.truth_period,
        all_latches=not args.tick_latches_only,
    )

    def on_signal(signum: int, frame: FrameType | None) -> None:
        node.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    t_wall = time.monotonic()
    runs = 0
    try:
        if args.mode == "lockstep":
            k = 0
            while True:
                k = node.run_lockstep(k)
                runs += 1
                if node.plant.stopped:
                    node.publish_stop()
                if args.rss_log:
                    with args.rss_log.open("a") as fh:
                        fh.write(json.dumps({"run": runs, "tick": k, "rss_kib": rss_kib()}) + "\n")
                if runs >= args.repeat or node.stop or not node.plant.stopped:
                    break
                node.quiet_encoders = True
                # Between runs, a full collection: it also empties CPython's free lists,
                # which otherwise keep a few blocks of every finished run (measured:
                # +2 blocks a run, +118 KiB RSS over a 24 h soak; flat with this).
                gc.collect()
                k = node.gap(k, REPEAT_GAP_TICKS)
                node.quiet_encoders = False
                node.plant = new_plant()
                node.driver.clear()
                node.n_last_valid = 0
        else:
            node.run_realtime()
            if node.plant.stopped:
                node.publish_stop()
    finally:
        bus.shutdown()
    wall = time.monotonic() - t_wall
    stats = {
        "mode": args.mode,
        "sim_time_s": node.plant.t,
        "wall_time_s": wall,
        "stopped": node.plant.stopped,
        "missed_commands": node.missed_commands,
        "fallbacks": node.fallbacks,
        "fallback_times_s": node.fallback_times_s,
        "fallback_after_s": node.fallback_after_s,
        "runs": runs,
        "rejected": node.rejected,
        "send_errors": node.send_errors,
        "cpu_time_s": round(sum(os.times()[:2]), 3),
    }
    if args.stats:
        args.stats.write_text(json.dumps(stats) + "\n")
    print(f"plant_sim: {json.dumps(stats)}", flush=True)
    return 0 if node.plant.stopped else 1
