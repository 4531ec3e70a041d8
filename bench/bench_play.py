"""Playback timing of `wsp play` over a long synthetic trace (python-can virtual bus).

Usage: .venv/bin/python bench/bench_play.py [--minutes M] [--python-can] [--spin S]
       [--rt-priority N]

The trace has the frame pattern of a default-rate HIL run: every 10 ms the six
encoder readings and five truth frames in a burst (~0.1 ms apart), every 100 ms a
Sync; about 1 140 frames/s. The player sends it on an in-process virtual bus with
absolute deadlines (hil.player.Player); the error of each frame is its send time
minus its deadline t0 + recorded offset. Prints p50/p99/max and the drift (median
error of the last 1 % of frames minus that of the first 1 %), and the wall time
against the trace's length. `--python-can` plays the same frames through
python-can's own `can.MessageSync` (sleeps the recorded gap after each send) for
comparison. Targets: p99 <= 0.5 ms, no drift. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import sys
import time
from array import array
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import can  # noqa: E402

from hil.player import Player, PlayFrame, timing_summary  # noqa: E402

ENCODERS = [0x101 + j for j in range(6)]
TRUTH = [0x600, 0x601, 0x602, 0x603, 0x604, 0x606]


def synthetic(minutes: float) -> list[PlayFrame]:
    frames: list[PlayFrame] = []
    n_bursts = int(minutes * 60 / 0.01)
    for n in range(n_bursts):
        t = n * 0.01
        for i, aid in enumerate(ENCODERS + TRUTH):
            frames.append((t + i * 0.0001, aid, bytes(8), 0, 0))
        if n % 10 == 0:
            frames.append((t + 0.0012, 0x010, bytes(6), 0, 0))
    return frames


def play_wsp(frames: list[PlayFrame], spin_s: float = 0.002) -> dict:
    ch = f"bench-play-{time.monotonic_ns()}"
    tx = can.Bus(interface="virtual", channel=ch)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        res = Player(tx, frames, tail_s=0.0, spin_s=spin_s).run()
    finally:
        tx.shutdown()
        rx.shutdown()
    s = res.summary()
    return {"wall_s": res.wall_time_s, "duration_s": res.trace_duration_s, **s["timing"]}


def play_python_can(frames: list[PlayFrame]) -> dict:
    ch = f"bench-play-{time.monotonic_ns()}"
    tx = can.Bus(interface="virtual", channel=ch)
    msgs = [can.Message(timestamp=o, arbitration_id=a, data=d) for o, a, d, _f, _b in frames]
    errors = array("d")
    t_start = time.perf_counter()
    try:
        for i, msg in enumerate(can.MessageSync(msgs, timestamps=True)):
            now = time.perf_counter()
            if i == 0:
                t0 = now
            tx.send(msg)
            errors.append(now - (t0 + frames[i][0]))
    finally:
        tx.shutdown()
    wall = time.perf_counter() - t_start
    return {"wall_s": wall, "duration_s": frames[-1][0], **timing_summary(errors)}


def show(name: str, r: dict) -> None:
    print(
        f"{name:<22} {r['frames']:>8} frames, {r['duration_s']:8.1f} s of trace in "
        f"{r['wall_s']:8.1f} s: error p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, "
        f"max {r['max_ms']:.3f} ms, drift {r['drift_ms']:+.3f} ms"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=1.0, help="trace length (default 1)")
    p.add_argument("--python-can", action="store_true", help="also time can.MessageSync")
    p.add_argument("--spin", type=float, default=0.002, help="Player spin before a frame [s]")
    p.add_argument(
        "--rt-priority", type=int, default=0, help="run as SCHED_FIFO at this priority (0: no)"
    )
    args = p.parse_args()
    policy = "normal policy"
    if args.rt_priority:
        from firmware.scheduling import set_realtime_priority

        policy = set_realtime_priority(args.rt_priority, "bench_play")
    print(f"scheduling: {policy}, spin {args.spin * 1e3:g} ms")
    frames = synthetic(args.minutes)
    show("wsp play (Player)", play_wsp(frames, args.spin))
    if args.python_can:
        show("python-can MessageSync", play_python_can(frames))
    print("targets: p99 <= 0.5 ms, no drift")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
