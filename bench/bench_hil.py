"""HIL benchmark: lockstep speed and real-time tick jitter over vcan0.

    .venv/bin/python bench/bench_hil.py [--out DIR] [--scenario NAME]

Runs, over a real vcan0 (the host's, else inside the User-Mode Linux guest, one
boot for all runs):
- lockstep, full fidelity (every 10 ms encoder latch and truth record on the bus);
- lockstep, lean (--tick-latches-only --truth-period 0.1);
- realtime, a whole braking run (the firmware as SCHED_FIFO 50, as `wsp hil` runs it);
and prints the plant's simulated seconds per wall second for the lockstep runs
(the plant loop's own wall time, without process start-up), and the firmware's
tick jitter (p50/p99/max, µs) and overruns in real time. The machine is shared:
run it more than once and compare medians.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = {
    "lockstep_full": ["--mode", "lockstep"],
    "lockstep_lean": ["--mode", "lockstep", "--tick-latches-only", "--truth-period", "0.1"],
    "realtime": ["--mode", "realtime"],
}


def inside(out: Path, scenario: str, repeats: int) -> int:
    for name, opts in RUNS.items():
        n = 1 if name == "realtime" else repeats
        for i in range(n):
            run_dir = str(out / f"{name}_{i}")
            argv = [sys.executable, "-m", "hil.cli", "hil", "--scenario", scenario,
                    "--controller", "paper", "--no-plots", "--out", run_dir, *opts]  # fmt: skip
            subprocess.run(argv, stdout=subprocess.DEVNULL, check=False)
    return 0


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def report(out: Path) -> None:
    for name in RUNS:
        dirs = sorted(out.glob(f"{name}_*"))
        if not dirs:
            print(f"{name}: no run")
            continue
        if name.startswith("lockstep"):
            speeds = []
            for d in dirs:
                st = json.loads((d / "plant_stats.json").read_text())
                speeds.append(st["sim_time_s"] / st["wall_time_s"])
            each = ", ".join(f"{s:.1f}" for s in speeds)
            med = statistics.median(speeds)
            print(f"{name}: {med:.1f}x real time (median of {len(speeds)}: {each})")
        else:
            fw = json.loads((dirs[0] / "firmware_stats.json").read_text())
            j = fw["jitter_us"]
            print(f"{name}: {len(j)} ticks, jitter p50 {percentile(j, 50):.0f} us, "
                  f"p99 {percentile(j, 99):.0f} us, max {max(j):.0f} us, "
                  f"overruns {fw['overruns']}, firmware scheduling "
                  f"{fw.get('scheduling', 'other')}")  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_hil")
    ap.add_argument("--scenario", default="paper-degraded-loaded")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    out = args.out.resolve()
    if args.inside:
        return inside(out, args.scenario, args.repeats)
    from hil.uml import run_on_vcan0

    argv = [sys.executable, str(Path(__file__).resolve()), "--inside", "--out", str(out),
            "--scenario", args.scenario, "--repeats", str(args.repeats)]  # fmt: skip
    _, where = run_on_vcan0(argv, cwd=str(ROOT), timeout_s=3600)
    print(f"HIL benchmark, {args.scenario}, {where}:")
    report(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
