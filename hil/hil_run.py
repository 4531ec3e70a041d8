"""One hardware-in-the-loop run: firmware and plant as separate OS processes on a
CAN bus, every frame recorded, metrics and plots made from the recorded trace.

The recorder is this process (the DBC's RECORDER node): a thread drains the bus in
bursts into python-can's candump `.log` and `.blf` writers. Reading in bursts
(every 20 ms, whatever has queued in the kernel's enlarged receive buffer) instead
of waking per frame matters inside the UML guest, where a context switch is dear.
Nothing here assumes vcan: any python-can interface both child processes can open
works (socketcan on vcan0 or can0; a real board on slcan replaces the firmware
process, see README).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import can

from can_dbc import SyncReader
from can_dbc.bus import BusIO, enlarge_receive_buffer, open_bus, receive_drops
from hil import firmwares
from hil.metrics import compute_metrics
from hil.offline import run as run_offline
from hil.report import diagnostics_summary
from hil.trace import TraceRun, read_trace
from plant_sim.params import WagonParams, load_params
from plant_sim.scenario import Scenario, load_scenario


@dataclass
class HilSettings:
    scenario: str
    controller: str = "paper"
    mode: str = "lockstep"
    interface: str | None = "socketcan"
    channel: str | None = "vcan0"
    out: Path = Path("out/hil")
    timeout_s: float = 900.0
    fallback_s: float = 0.2
    plots: bool = True
    truth_period_s: float | None = None
    tick_latches_only: bool = False
    fault: str | None = None  # a hil.faults SPEC: plant on `channel`, firmware on fault_channel
    fault_channel: str = "vcan1"
    fault_seed: int = 1
    rt_priority: int | None = 50  # realtime mode: the firmware's SCHED_FIFO priority
    firmware: str = "python"  # a hil.firmwares name
    nvm: Path | None = None  # the firmware's NVM file (learned factors); None: OUT/nvm.bin

    @property
    def nvm_path(self) -> Path:
        """The NVM file the firmware loads at start and saves at exit."""
        return self.nvm if self.nvm is not None else self.out / NVM_FILE


NVM_FILE = "nvm.bin"
"""The firmware's non-volatile memory in a run folder (unless ``--nvm`` names another)."""


class HilError(RuntimeError):
    """The run could not be made (a process failed to start or did not finish)."""


class FirmwareStartError(HilError, firmwares.FirmwareError):
    """The firmware process did not report ready (a HilError for the campaign, one
    `error:` line for the CLI)."""


def _bus_args(st: HilSettings) -> list[str]:
    args: list[str] = []
    if st.interface:
        args += ["--interface", st.interface]
    if st.channel:
        args += ["--channel", st.channel]
    return args


def _wait_ready(proc: subprocess.Popen[str], timeout_s: float, log: IO[str]) -> None:
    """Wait for the firmware's ready line; what it prints before goes to ``log``."""
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                raise HilError(f"firmware process exited with status {proc.returncode} at start")
            continue
        log.write(line)
        if "firmware: ready" in line:
            log.flush()
            return
    raise HilError(f"firmware process did not report ready within {timeout_s} s")


class BurstRecorder(threading.Thread):
    """Drains a bus every `period_s` into listeners; `stop()` drains once more, then
    stops the listeners (which flushes and closes writers) and reads how many frames the
    kernel dropped before the recorder read them (`dropped`; None where not counted)."""

    def __init__(self, bus: can.BusABC, listeners: list[can.Listener], period_s: float = 0.02):
        super().__init__(name="recorder", daemon=True)
        self.bus = bus
        self.io = BusIO(bus)
        self.listeners = listeners
        self.period_s = period_s
        self._stopping = threading.Event()
        self.error: str = ""
        self.dropped: int | None = None

    def _drain(self) -> None:
        while True:
            msg = self.io.recv_nowait()
            if msg is None:
                return
            for listener in self.listeners:
                listener.on_message_received(msg)

    def run(self) -> None:
        try:
            while not self._stopping.wait(self.period_s):
                self._drain()
            self._drain()
        except (can.CanError, OSError) as exc:
            self.error = str(exc)

    def stop(self) -> None:
        self._stopping.set()
        self.join(10.0)
        self.dropped = receive_drops(self.bus)
        for listener in self.listeners:
            listener.stop()


def report_dropped_frames(out: Path, dropped: dict[str, int | None]) -> bool:
    """Print dropped_frames_error to stderr if a trace lost frames; True if one did."""
    lost = dropped_frames_error(out, dropped)
    if lost:
        print(lost, file=sys.stderr)
    return bool(lost)


def dropped_frames_error(out: Path, dropped: dict[str, int | None]) -> str:
    """The message for a trace the kernel dropped frames from ("" if none did): which
    file, how many, and what to do."""
    lost = {name: n for name, n in dropped.items() if n}
    if not lost:
        return ""
    names = ", ".join(f"{out / name}: {n} frames" for name, n in lost.items())
    return (
        f"error: the recorder fell behind and the kernel dropped frames before it read "
        f"them ({names}); the trace is incomplete. Run again with fewer frames on the bus "
        f"(--tick-latches-only, --truth-period 0.1) or on a less loaded machine."
    )


class _Activity(can.Listener):
    """Notes when the recorder last received a frame, to know when it has drained."""

    def __init__(self) -> None:
        self.last = time.monotonic()
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        self.last = time.monotonic()

    def wait_idle(self, quiet_s: float, limit_s: float) -> None:
        end = time.monotonic() + limit_s
        while time.monotonic() < end and time.monotonic() - self.last < quiet_s:
            time.sleep(0.05)


def _child_scheduling() -> None:  # runs in the child between fork and exec
    """Inside the UML guest (one emulated CPU, dear context switches) the two nodes
    run as SCHED_BATCH: a frame sent to the other node then does not preempt the
    sender mid-burst; and at nice 5, so the recorder (this process, normal policy)
    wins the CPU whenever frames wait for it and never lets its queue overflow.
    On a real host nothing is changed."""
    if os.environ.get("WSP_IN_UML") and hasattr(os, "SCHED_BATCH"):
        try:
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
            os.nice(5)
        except OSError:
            pass


def _terminate(proc: subprocess.Popen[Any], timeout_s: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


class _SyncWatch(can.Listener):
    """The plant time of the latest Sync the recorder saw (for kill/restart)."""

    def __init__(self) -> None:
        self.sync = SyncReader()
        self.t = -1.0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.sync.frame_id and not msg.is_extended_id:
            t = self.sync.sim_time_s(msg.data)
            if t is not None:
                self.t = t


def _firmware_run(
    st: HilSettings, sc: Scenario, stats: Path, channel: str | None
) -> firmwares.FirmwareRun:
    return firmwares.FirmwareRun(
        st.mode, st.controller, sc.encoders.pulses_per_rev, stats, st.nvm_path,
        st.rt_priority, st.interface, channel,
    )  # fmt: skip


def prepare_firmware(st: HilSettings) -> None:
    """Build what the run's firmware needs (``hil.firmwares``); FirmwareError if it
    cannot be had. The runs call it first; ``wsp hil --uml`` on the host before the
    guest boots."""
    sc = load_scenario(st.scenario)
    firmwares.get(st.firmware).prepare(_firmware_run(st, sc, st.out, st.channel))


def uml_firmware_session(st: HilSettings, log_dir: Path) -> AbstractContextManager[dict[str, str]]:
    """What the run's firmware keeps on the host while a UML guest runs it
    (``hil.firmwares.uml_session``): a context giving the guest command's environment."""
    sc = load_scenario(st.scenario)
    return firmwares.uml_session(st.firmware, _firmware_run(st, sc, st.out, st.channel), log_dir)


def _start_firmware(
    st: HilSettings,
    sc: Scenario,
    out: Path,
    channel: str | None,
    log: IO[str],
    env: dict[str, str],
    n: int = 0,
) -> subprocess.Popen[str]:
    stats = out / ("firmware_stats.json" if n == 0 else f"firmware_stats_{n}.json")
    fw = subprocess.Popen(
        firmwares.get(st.firmware).argv(_firmware_run(st, sc, stats, channel)),
        stdout=subprocess.PIPE,
        preexec_fn=_child_scheduling,
        stderr=log,
        text=True,
        env=env,
    )
    try:
        _wait_ready(fw, 30.0, log)
    except HilError as exc:
        _terminate(fw)
        raise FirmwareStartError(
            f"{exc} (--firmware {st.firmware}; see {out}/firmware.log)"
        ) from None
    return fw


def _metrics_from_trace(
    log_path: Path, out: Path, params: WagonParams, sc: Scenario, st: HilSettings, label: str
) -> tuple[TraceRun, dict[str, Any]]:
    """The recorded trace, and the metrics (and plots) made from its truth frames,
    with what identifies the run."""
    trace = read_trace(log_path)
    metrics: dict[str, Any] = {}
    if trace.has_truth:
        series = trace.series()
        ideal = run_offline(params, sc, None, ideal=True).series.stopping_distance_m
        metrics = compute_metrics(series, ideal)
        if st.plots:
            from hil.plots import write_run_plots

            write_run_plots(series, params, out / "plots", label)
    metrics.update(
        {
            "controller": st.controller,
            "firmware": st.firmware,
            "scenario": sc.name,
            "scenario_file": sc.source_path,
            "parameter_file": params.source_path,
            "mode": st.mode,
            "interface": st.interface,
            "channel": st.channel,
            "frames_recorded": trace.frames,
            "valve_command_frames": len(trace.valve_commands),
            "nvm_file": str(st.nvm_path),
            "diagnostics": diagnostics_summary(trace),
        }
    )
    return trace, metrics


def _start_plant(
    st: HilSettings,
    sc: Scenario,
    out: Path,
    log: IO[str],
    env: dict[str, str],
    extra: list[str],
) -> subprocess.Popen[str]:
    """`python -m plant_sim` on the settings' bus (vcan0 also with faults)."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "plant_sim",
            "--scenario",
            sc.source_path,
            "--mode",
            st.mode,
            "--fallback",
            str(st.fallback_s),
            "--stats",
            str(out / "plant_stats.json"),
            *(["--truth-period", str(st.truth_period_s)] if st.truth_period_s else []),
            *(["--tick-latches-only"] if st.tick_latches_only else []),
            *extra,
            *_bus_args(st),
        ],
        stdout=log,
        preexec_fn=_child_scheduling,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )


def run_hil_fault(st: HilSettings) -> tuple[int, dict[str, Any]]:
    """A run with `st.fault` injected: plant on `st.channel`, firmware on
    `st.fault_channel`, `python -m hil.gateway` between them (network faults), encoder
    faults in the plant, kill/restart of the firmware here. Both buses are recorded:
    trace.log (the plant's bus, used for the metrics) and trace_fw.log."""
    from hil.faults import parse_spec, plant_args

    assert st.fault is not None
    faults = parse_spec(st.fault)  # FaultSpecError (ValueError) on a bad spec
    kill = faults.kill
    prepare_firmware(st)
    sc: Scenario = load_scenario(st.scenario)
    params = load_params(sc.wagon)
    out = st.out
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    fault_wait = firmwares.get(st.firmware).fault_wait_s  # lockstep wait per tick
    ifc = {"interface": st.interface} if st.interface else {}
    rec_buses = [
        open_bus(None, **ifc, channel=st.channel),
        open_bus(None, **ifc, channel=st.fault_channel),
    ]
    recorders: dict[str, BurstRecorder] = {}  # by the trace file each writes
    watch = _Activity()
    syncs = _SyncWatch()
    for bus, name, extra in (
        (rec_buses[0], "trace.log", [watch, syncs]),
        (rec_buses[1], "trace_fw.log", []),
    ):
        enlarge_receive_buffer(bus)
        writer = can.CanutilsLogWriter(str(out / name), channel=bus.channel_info)
        rec = BurstRecorder(bus, [writer, *extra])
        rec.start()
        recorders[name] = rec
    fw_log: IO[str] = open(out / "firmware.log", "w")
    plant_log: IO[str] = open(out / "plant.log", "w")
    gw_log: IO[str] = open(out / "gateway.log", "w")
    fw: subprocess.Popen[str] | None = None
    gw: subprocess.Popen[str] | None = None
    plant: subprocess.Popen[str] | None = None
    fw_exits: list[int] = []
    events: list[dict[str, Any]] = []
    t0 = time.monotonic()
    rc_plant = rc_fw = rc_gw = -1
    try:
        gw = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hil.gateway",
                *(["--interface", st.interface] if st.interface else []),
                "--plant-channel",
                str(st.channel),
                "--fw-channel",
                st.fault_channel,
                "--fault",
                st.fault,
                "--seed",
                str(st.fault_seed),
                "--stats",
                str(out / "gateway_stats.json"),
            ],
            stdout=subprocess.PIPE,
            stderr=gw_log,
            preexec_fn=_child_scheduling,
            text=True,
            env=env,
        )
        assert gw.stdout is not None
        line = gw.stdout.readline()
        if "gateway: ready" not in line:
            raise HilError(f"gateway did not start (status {gw.poll()}); see {out}/gateway.log")
        fw = _start_firmware(st, sc, out, st.fault_channel, fw_log, env)
        plant = _start_plant(
            st, sc, out, plant_log, env,
            ["--command-timeout", str(fault_wait), *plant_args(faults)],
        )  # fmt: skip
        deadline = time.monotonic() + st.timeout_s
        killed_at: float | None = None
        restarted = False
        while True:
            try:
                rc_plant = plant.wait(0.02)
                break
            except subprocess.TimeoutExpired:
                pass
            if time.monotonic() > deadline:
                rc_plant = 124
                break
            if kill is None or restarted:
                continue
            t_sim = syncs.t
            if killed_at is None and t_sim >= kill.get("at"):
                fw.kill()  # SIGKILL: no safe-state frame, no statistics: a crash
                fw_exits.append(fw.wait())
                # The watch's Sync time trails the plant (the bus listener has its own
                # thread, and a lockstep plant runs many times faster than real time):
                # the kill takes effect later in plant time than t_sim. Without the
                # firmware's answers the plant advances one tick per command timeout,
                # so half of one later the watch has caught up with it: the restart
                # then comes `restart` s after the firmware's last answer.
                time.sleep(fault_wait / 2)
                t_sim = syncs.t
                killed_at = t_sim
                events.append({"event": "kill", "plant_time_s": t_sim})
                if "restart" not in kill.params:
                    restarted = True
            elif killed_at is not None and t_sim >= killed_at + kill.get("restart"):
                fw = _start_firmware(st, sc, out, st.fault_channel, fw_log, env, n=1)
                restarted = True
                events.append({"event": "restart", "plant_time_s": syncs.t})
        if fw is not None and fw.poll() is None:
            rc_fw = _terminate(fw)
            fw_exits.append(rc_fw)
        elif fw is not None:
            rc_fw = int(fw.returncode)
        watch.wait_idle(0.5, 60.0)
        if gw is not None:
            rc_gw = _terminate(gw)
    finally:
        for p in (plant, fw, gw):
            if p is not None and p.poll() is None:
                _terminate(p)
        if fw is not None and fw.stdout is not None:
            fw_log.write(fw.stdout.read() or "")
        if gw is not None and gw.stdout is not None:
            gw_log.write(gw.stdout.read() or "")
        for rec in recorders.values():
            rec.stop()
        dropped = {name: rec.dropped for name, rec in recorders.items()}
        for bus in rec_buses:
            bus.shutdown()
        fw_log.close()
        plant_log.close()
        gw_log.close()
    wall = time.monotonic() - t0
    trace, metrics = _metrics_from_trace(
        out / "trace.log", out, params, sc, st, f"HIL {st.controller} {st.fault}"
    )
    if kill is not None and fw_exits:
        # The killed process's status is -9 by design; the controller "stayed up" when
        # its restart (if any) ran to a clean end.
        rc_fw = fw_exits[-1] if "restart" in kill.params else 0
    metrics.update(
        {
            "fault": st.fault,
            "fault_channel": st.fault_channel,
            "fault_events": events,
            "wall_time_s": round(wall, 3),
            "firmware_exit": rc_fw,
            "firmware_exits": fw_exits,
            "plant_exit": rc_plant,
            "gateway_exit": rc_gw,
            "recorder_dropped_frames": dropped,
        }
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    lost = report_dropped_frames(out, dropped)
    ok = rc_plant == 0 and rc_fw == 0 and rc_gw == 0 and metrics.get("stopped") is True
    return (0 if ok and not lost else 1), metrics


def run_hil(st: HilSettings) -> tuple[int, dict[str, Any]]:
    """Run, record, stop, report. Returns (exit status, metrics)."""
    if st.fault:
        return run_hil_fault(st)
    prepare_firmware(st)
    sc: Scenario = load_scenario(st.scenario)
    params = load_params(sc.wagon)
    out = st.out
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "trace.log"
    blf_path = out / "trace.blf"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    rec_bus = open_bus(
        None,
        **({"interface": st.interface} if st.interface else {}),
        **({"channel": st.channel} if st.channel else {}),
    )
    enlarge_receive_buffer(rec_bus)
    log_writer = can.CanutilsLogWriter(str(log_path), channel=st.channel or "can0")
    blf_writer = can.BLFWriter(str(blf_path))
    watch = _Activity()
    notifier = BurstRecorder(rec_bus, [log_writer, blf_writer, watch])
    notifier.start()
    fw_log: IO[str] = open(out / "firmware.log", "w")
    plant_log: IO[str] = open(out / "plant.log", "w")
    fw: subprocess.Popen[str] | None = None
    plant: subprocess.Popen[str] | None = None
    t0 = time.monotonic()
    rc_plant = rc_fw = -1
    try:
        fw = _start_firmware(st, sc, out, st.channel, fw_log, env)
        plant = _start_plant(st, sc, out, plant_log, env, [])
        try:
            rc_plant = plant.wait(st.timeout_s)
        except subprocess.TimeoutExpired:
            rc_plant = 124
        rc_fw = _terminate(fw)  # its safe-state ValveCommand is the last frame
        watch.wait_idle(0.5, 60.0)  # the recorder drains what the kernel has queued
    finally:
        for p in (plant, fw):
            if p is not None and p.poll() is None:
                _terminate(p)
        if fw is not None and fw.stdout is not None:
            fw_log.write(fw.stdout.read() or "")
        notifier.stop()  # also stops (flushes and closes) both writers
        dropped = {"trace.log": notifier.dropped}
        rec_bus.shutdown()
        fw_log.close()
        plant_log.close()
    wall = time.monotonic() - t0
    trace, metrics = _metrics_from_trace(log_path, out, params, sc, st, f"HIL {st.controller}")
    metrics.update(
        {
            "wall_time_s": round(wall, 3),
            "firmware_exit": rc_fw,
            "plant_exit": rc_plant,
            "recorder_dropped_frames": dropped,
        }
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    lost = report_dropped_frames(out, dropped)
    ok = rc_plant == 0 and rc_fw == 0 and metrics.get("stopped") is True
    return (0 if ok and not lost else 1), metrics
