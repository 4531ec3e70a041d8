"""`wsp play`: send the plant side of a trace onto a bus with its recorded timing,
for driving an external controller, and record what comes back."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
from pathlib import Path
from types import FrameType
from typing import Any

from hil.errors import UserError


def _loops(text: str) -> int | None:
    if text.lower() in ("inf", "infinite", "forever"):
        return None
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a count or 'inf', got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"loop count must be at least 1, got {n}")
    return n


def _mapping(text: str) -> tuple[str, str]:
    write, sep, log = text.partition("=")
    if not sep or not write or not log or "=" in log:
        raise argparse.ArgumentTypeError(
            f"expected WRITE=LOG (bus channel = recorded channel, as canplayer's "
            f"vcan0=can0), got {text!r}"
        )
    return write, log


def add_subparser(sub: Any) -> None:
    from can_dbc.bus import add_bus_arguments

    p = sub.add_parser(
        "play",
        help="play a trace's plant-side frames onto a bus in real time, record the answers",
        description=(
            "Send the plant-side frames of TRACE (EncoderReading*, Sync, PlantTruth*) "
            "onto a bus at their recorded times (absolute deadlines: no drift), and "
            "record both directions into --out. Prints timing error statistics."
        ),
    )
    p.add_argument("trace", type=Path, help="trace file, or a `wsp hil` run folder")
    add_bus_arguments(p)
    p.add_argument("--out", type=Path, help="record the bus into this trace (.log .blf .asc ...)")
    p.add_argument(
        "-l", "--loop", type=_loops, default=1, metavar="N", help="play N times, or 'inf'"
    )
    p.add_argument(
        "--loop-gap", type=float, default=0.0, metavar="S", help="silence between loops [s]"
    )
    p.add_argument(
        "--skip-gaps", type=float, metavar="S", help="shorten gaps longer than S seconds to S"
    )
    p.add_argument(
        "--map",
        type=_mapping,
        action="append",
        metavar="WRITE=LOG",
        help="play the frames recorded on channel LOG onto bus channel WRITE (canplayer's "
        "mapping; repeat for several buses, all on --interface); only mapped channels play",
    )
    p.add_argument(
        "--from-channel",
        metavar="CH",
        help="play only the frames recorded on channel CH (the bus's own --channel is "
        "where they go: e.g. --from-channel vcan0 --channel can0)",
    )
    p.add_argument(
        "--spin",
        type=float,
        metavar="S",
        help="busy-wait S before each frame (default 0.3 ms under SCHED_FIFO, else 2 ms)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=50,
        metavar="0-99",
        help="run as SCHED_FIFO at this priority for steady timing (0: normal policy; "
        "without CAP_SYS_NICE or an rtprio limit: a warning and the normal policy)",
    )
    p.add_argument(
        "--tail", type=float, default=0.5, metavar="S", help="keep recording S after the end"
    )
    p.add_argument("--json", type=Path, help="write the timing statistics (JSON) here")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    import can

    from can_dbc.bus import BusOpenError, open_bus
    from hil.player import Player, select_frames
    from hil.trace import read_raw, trace_in

    if args.interface == "udp_multicast":
        raise UserError("the udp_multicast interface is not supported here; use socketcan")
    if args.skip_gaps is not None and args.skip_gaps < 0:
        raise UserError(f"--skip-gaps must be >= 0, got {args.skip_gaps}")
    if args.loop_gap < 0:
        raise UserError(f"--loop-gap must be >= 0, got {args.loop_gap}")
    channel_map: dict[str, int] | None = None
    writes: list[str] = []
    if args.map:
        if args.channel or args.from_channel:
            raise UserError("--map names the channels itself; drop --channel / --from-channel")
        channel_map = {}
        for write, log in args.map:
            if log in channel_map:
                raise UserError(f"--map: recorded channel {log!r} is mapped twice")
            if write not in writes:
                writes.append(write)
            channel_map[log] = writes.index(write)
    if args.spin is not None and not 0 <= args.spin <= 0.1:
        raise UserError(f"--spin must be 0..0.1 s, got {args.spin}")
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority must be from 0 to 99, not {args.rt_priority}")
    path = trace_in(args.trace)
    raw = read_raw(path)
    sel = select_frames(
        raw, from_channel=args.from_channel, skip_gaps_s=args.skip_gaps, channel_map=channel_map
    )
    if not sel.frames:
        recorded = sorted({f[4] for f in raw if f[4]})
        raise UserError(
            f"{path}: no plant-side frames to play ({sel.skipped}); recorded channels: "
            f"{', '.join(recorded) or 'none named'}"
        )
    writer: can.Listener | None = None
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        try:
            writer = can.Logger(str(args.out))
        except ValueError as exc:
            raise UserError(f"--out {args.out}: {exc}") from None
    buses: list[can.BusABC] = []
    try:
        targets: list[str | None] = [*writes] if writes else [None]
        for write in targets:
            buses.append(open_bus(args, **({"channel": write} if write else {})))
    except BusOpenError as exc:
        for b in buses:
            b.shutdown()
        if writer is not None:
            writer.stop()
        raise UserError(str(exc)) from None
    bus = buses[0]
    from firmware.scheduling import realtime_priority

    scheduling = contextlib.ExitStack()  # closed in the finally below
    policy = "other"
    if args.rt_priority:
        policy = scheduling.enter_context(realtime_priority(args.rt_priority, "wsp play"))
    # Under SCHED_FIFO a wake-up is on time, so a short spin suffices; a long one would
    # keep the CPU busy at real-time priority and run into the kernel's RT throttling.
    spin = args.spin if args.spin is not None else (0.0003 if policy != "other" else 0.002)
    player = Player(
        bus,
        sel.frames,
        more_buses=buses[1:],
        loop_gap_s=args.loop_gap,
        loops=args.loop,
        spin_s=spin,
        tail_s=args.tail,
        record=writer.on_message_received if writer is not None else None,
    )

    def on_signal(signum: int, frame: FrameType | None) -> None:
        player.stop = True

    old = signal.signal(signal.SIGTERM, on_signal)
    loops = "for ever" if args.loop is None else f"{args.loop} time(s)"
    print(
        f"playing {len(sel.frames)} plant-side frames of {path} "
        f"({sel.frames[-1][0]:.3f} s) {loops}; Ctrl-C stops",
        flush=True,
    )
    try:
        res = player.run()
    finally:
        scheduling.close()
        signal.signal(signal.SIGTERM, old)
        for b in buses:
            b.shutdown()
        if writer is not None:
            writer.stop()
    summary = res.summary()
    summary.update(
        trace=str(path),
        skipped=sel.skipped,
        out=str(args.out) if args.out else None,
        scheduling=policy,
        spin_s=spin,
    )
    tm = summary["timing"]
    print(
        f"sent {res.frames_sent} frames ({res.send_errors} send errors), received "
        f"{res.frames_received}, {res.loops_done} loop(s), "
        f"{res.trace_duration_s:.3f} s of trace in {res.wall_time_s:.3f} s"
    )
    if tm.get("frames"):
        print(
            f"timing error: p50 {tm['p50_ms']:.3f} ms, p99 {tm['p99_ms']:.3f} ms, "
            f"max {tm['max_ms']:.3f} ms; drift (last vs first {tm['edge_frames']} frames) "
            f"{tm['drift_ms']:+.3f} ms"
        )
    if args.out:
        print(f"recorded into {args.out}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    return 1 if res.send_errors else 0
