"""Soak: firmware and plant processes in lockstep over SocketCAN through repeated
braking runs, watching both processes' resident memory (RSS).

    .venv/bin/python bench/bench_soak.py                 # 24 h simulated (864 000 ticks)
    .venv/bin/python bench/bench_soak.py --hours 0.05    # a quick check (~1 min)

The plant runs the scenario again and again in one process (`python -m plant_sim
--repeat N`, 1.5 s of Syncs without encoder frames between runs, so the board sees its
encoders off and re-seeds); the firmware process runs throughout. A sampler reads
/proc/PID/status of both every `--sample` seconds. Writes out/soak/rss.jsonl (one
sample a line) and out/soak/summary.json: ticks, runs, wall time, RSS first/last/max of
each process and the growth between the median of the first and of the last tenth of
the samples. Without vcan0 on the host it runs in the UML guest (`--uml` forces it).
Not part of `make test` (`make soak`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from can_dbc import SYNC_PERIOD_S  # noqa: E402
from plant_sim.process import REPEAT_GAP_TICKS  # noqa: E402


def rss_kib(pid: int) -> int:
    from plant_sim.process import rss_kib as _rss

    return _rss(pid)


def ticks_per_run(scenario: str) -> int:
    from hil.offline import run
    from hil.paper_controller import PaperController
    from plant_sim.params import load_params
    from plant_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    return run(load_params(sc.wagon), sc, PaperController.from_scenario(sc)).ticks


def soak(args: argparse.Namespace) -> int:
    out: Path = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    total_ticks = int(round(args.hours * 3600 / SYNC_PERIOD_S))
    per_run = ticks_per_run(args.scenario) + REPEAT_GAP_TICKS
    runs = max(1, math.ceil(total_ticks / per_run))
    print(f"soak: {total_ticks} ticks = {runs} runs of {args.scenario} ({per_run} ticks each)")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    bus = ["--interface", "socketcan", "--channel", args.channel]
    fw = subprocess.Popen(
        [sys.executable, "-m", "firmware", "--mode", "lockstep",
         "--stats", str(out / "firmware_stats.json"), *bus],
        stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    assert fw.stdout is not None
    if "firmware: ready" not in fw.stdout.readline():
        print("soak: the firmware process did not start", file=sys.stderr)
        return 1
    for stale in ("rss.jsonl", "plant_runs.jsonl", "summary.json"):
        (out / stale).unlink(missing_ok=True)
    plant = subprocess.Popen(
        [sys.executable, "-m", "plant_sim", "--scenario", args.scenario, "--mode", "lockstep",
         "--repeat", str(runs), "--tick-latches-only", "--truth-period", "1.0",
         "--rss-log", str(out / "plant_runs.jsonl"), "--stats", str(out / "plant_stats.json"),
         *bus],
        stdout=subprocess.DEVNULL, env=env, cwd=ROOT,
    )  # fmt: skip
    samples: list[dict[str, float]] = []
    t0 = time.monotonic()
    done = threading.Event()

    def sample() -> None:
        with (out / "rss.jsonl").open("a") as fh:
            while not done.wait(args.sample):
                row = {
                    "wall_s": round(time.monotonic() - t0, 1),
                    "firmware_kib": rss_kib(fw.pid),
                    "plant_kib": rss_kib(plant.pid),
                }
                if row["plant_kib"] == 0:
                    continue
                samples.append(row)
                fh.write(json.dumps(row) + "\n")
                fh.flush()

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    rc_plant = plant.wait()
    done.set()
    th.join()
    fw.terminate()
    rc_fw = fw.wait(30)
    wall = time.monotonic() - t0
    summary: dict[str, object] = {
        "scenario": args.scenario,
        "simulated_ticks_target": total_ticks,
        "runs": runs,
        "wall_time_s": round(wall, 1),
        "plant_exit": rc_plant,
        "firmware_exit": rc_fw,
        "samples": len(samples),
    }
    try:
        runs_done = [json.loads(x) for x in (out / "plant_runs.jsonl").read_text().splitlines()]
        summary["runs_done"] = len(runs_done)
        summary["ticks_done"] = runs_done[-1]["tick"] if runs_done else 0
    except OSError:
        pass
    for key in ("firmware_kib", "plant_kib"):
        xs = [s[key] for s in samples]
        if len(xs) >= 2:
            tenth = max(1, len(xs) // 10)
            summary[key] = {
                "first": xs[0],
                "last": xs[-1],
                "max": max(xs),
                "growth_first_to_last_tenth": statistics.median(xs[-tenth:])
                - statistics.median(xs[:tenth]),
            }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0 if rc_plant == 0 and rc_fw == 0 else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=24.0, help="simulated hours in all")
    p.add_argument("--scenario", default="paper-degraded-loaded")
    p.add_argument("--channel", default="vcan0")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "soak")
    p.add_argument("--sample", type=float, default=5.0, help="RSS sampling period [s]")
    p.add_argument("--uml", action="store_true", help="run in the UML guest")
    p.add_argument("--in-guest", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    from hil.vcan import host_has_vcan

    if not args.in_guest and (args.uml or not host_has_vcan(args.channel)):
        from hil.uml import run_in_guest

        argv = [sys.executable, str(Path(__file__).resolve()), "--in-guest",
                "--hours", str(args.hours), "--scenario", args.scenario,
                "--out", str(args.out.resolve()), "--sample", str(args.sample)]  # fmt: skip
        wall_guess = args.hours * 3600 / SYNC_PERIOD_S / 60 + 300  # ~60+ ticks/s in the guest
        return run_in_guest(argv, cwd=str(ROOT), timeout_s=wall_guess * 3)
    return soak(args)


if __name__ == "__main__":
    sys.exit(main())
