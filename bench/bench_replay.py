"""Replay speed, end to end (read the file, check and decode, run the core, compare).

Usage: .venv/bin/python bench/bench_replay.py [TRACE ...] [--repeats N]

Without arguments it times the reference traces in tests/data/ (lockstep ones are
recorded with --tick-latches-only --truth-period 0.1: 15 frames per tick) and a
default-rate lockstep trace (every 10 ms encoder latch and truth frame, ~110 frames
per tick, as `wsp hil` records by default), made in-process for the paper's case by
the plant and firmware nodes on python-can's virtual bus, as candump .log and .blf.
Prints frames/s (median over the repeats) against the 100 000 frames/s target.
A measurement, not a test.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import can  # noqa: E402

from hil.replay import replay_file  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TARGET = 100_000.0


def default_rate_trace(folder: Path, scenario: str) -> list[Path]:
    """A default-rate lockstep trace made in-process: the plant node and the firmware
    node of `wsp hil` on python-can's virtual bus (threads), every frame recorded by a
    third bus into candump .log and .blf. Same frames as a `wsp hil` lockstep run."""
    import threading

    from firmware.board import Board
    from firmware.process import FirmwareNode
    from hil.paper_controller import calibration_for
    from plant_sim.params import load_params
    from plant_sim.plant import Plant
    from plant_sim.process import PlantNode
    from plant_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    channel = f"bench-replay-{time.monotonic_ns()}"
    rec = can.Bus(interface="virtual", channel=channel)
    fw_bus = can.Bus(interface="virtual", channel=channel)
    plant_bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(fw_bus, Board(calibration_for(sc)), "paper")
    fw = threading.Thread(target=node.run_lockstep, daemon=True)
    fw.start()
    PlantNode(plant_bus, Plant(load_params(sc.wagon), sc)).run_lockstep()
    time.sleep(0.2)
    node.stop = True
    fw.join(2.0)
    node.send_safe_state()
    paths = [folder / "default_rate.log", folder / "default_rate.blf"]
    writers = [can.CanutilsLogWriter(str(paths[0]), channel="vcan0"), can.BLFWriter(str(paths[1]))]
    while (msg := rec.recv(0.0)) is not None:
        msg.channel = None  # the virtual bus's channel name is no BLF channel number
        for w in writers:
            w.on_message_received(msg)
    for w in writers:
        w.stop()
    for bus in (rec, fw_bus, plant_bus):
        bus.shutdown()
    return paths


def bench(path: Path, repeats: int) -> tuple[float, int, bool, float]:
    rates, read_share = [], []
    res = None
    for _ in range(repeats):
        t = time.perf_counter()
        res = replay_file(path)
        dt = time.perf_counter() - t
        rates.append(res.frames / dt)
        read_share.append(res.read_s / dt)
    assert res is not None
    return statistics.median(rates), res.frames, res.identical, statistics.median(read_share)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("traces", nargs="*", type=Path)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--scenario", default="paper-degraded-loaded", help="for the default-rate trace")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        traces = args.traces or [
            *sorted((ROOT / "tests" / "data").glob("*.log.gz")),
            *sorted((ROOT / "tests" / "data").glob("*.blf")),
            *default_rate_trace(Path(tmp), args.scenario),
        ]
        for path in traces:
            rate, frames, identical, read = bench(path, args.repeats)
            flag = "ok" if rate >= TARGET else "BELOW TARGET"
            print(
                f"{path.name:<42} {frames:>7} frames  {rate:>10,.0f} frames/s "
                f"(reading {read:.0%})  identical={identical}  {flag}"
            )
    print(f"target {TARGET:,.0f} frames/s end to end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
