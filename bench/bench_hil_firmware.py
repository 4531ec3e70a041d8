"""HIL lockstep speed with each firmware, in the same guest boot and the same run.

    .venv/bin/python bench/bench_hil_firmware.py [--out DIR] [--scenario NAME]
        [--firmware python --firmware c ...] [--repeats N]

Over a real vcan0 (the host's, else one User-Mode Linux guest boot for every run),
the lockstep runs of `wsp hil --firmware F`, lean (--tick-latches-only
--truth-period 0.1) and full fidelity, the firmwares interleaved (python, c, python,
c, ...) so that a change in the machine's load falls on all alike. Prints per
firmware and fidelity the plant's simulated seconds per wall second (the plant
loop's own wall time: the speed of the whole loop, plant and recorder included) and
the firmware process's CPU time for the run (its statistics' cpu_time_s), medians
over the repeats. The machine is shared: compare medians of more than one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

FIDELITY = {
    "lean": ["--tick-latches-only", "--truth-period", "0.1"],
    "full": [],
}


def inside(out: Path, scenario: str, firmwares: list[str], repeats: int) -> int:
    for fidelity, opts in FIDELITY.items():
        for i in range(repeats):
            for fw in firmwares:
                run_dir = out / f"{fidelity}_{fw}_{i}"
                argv = [sys.executable, "-m", "hil.cli", "hil", "--scenario", scenario,
                        "--controller", "paper", "--mode", "lockstep", "--firmware", fw,
                        "--no-plots", "--out", str(run_dir), *opts]  # fmt: skip
                subprocess.run(argv, stdout=subprocess.DEVNULL, check=False)
    return 0


def report(out: Path, firmwares: list[str]) -> None:
    print(f"{'fidelity':8s} {'firmware':8s} {'x real time':>12s} {'fw CPU s':>9s} runs")
    for fidelity in FIDELITY:
        for fw in firmwares:
            speeds, cpu = [], []
            for d in sorted(out.glob(f"{fidelity}_{fw}_*")):
                try:
                    plant = json.loads((d / "plant_stats.json").read_text())
                    stats = json.loads((d / "firmware_stats.json").read_text())
                except (OSError, ValueError):
                    continue
                speeds.append(plant["sim_time_s"] / plant["wall_time_s"])
                cpu.append(float(stats["cpu_time_s"]))
            if not speeds:
                print(f"{fidelity:8s} {fw:8s} {'no run':>12s}")
                continue
            each = ", ".join(f"{s:.1f}" for s in speeds)
            print(f"{fidelity:8s} {fw:8s} {statistics.median(speeds):12.1f} "
                  f"{statistics.median(cpu):9.3f} {len(speeds)} ({each})")  # fmt: skip


def main() -> int:
    from hil import firmwares as registry

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_hil_firmware")
    ap.add_argument("--scenario", default="paper-degraded-loaded")
    ap.add_argument("--firmware", action="append", choices=registry.names())
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    out = args.out.resolve()
    fws = args.firmware or ["python", "c"]
    if args.inside:
        return inside(out, args.scenario, fws, args.repeats)
    from hil.hil_run import HilSettings, prepare_firmware
    from hil.uml import run_on_vcan0

    for fw in fws:  # built on the host, before the guest boots
        prepare_firmware(HilSettings(args.scenario, firmware=fw))
    argv = [sys.executable, str(Path(__file__).resolve()), "--inside", "--out", str(out),
            "--scenario", args.scenario, "--repeats", str(args.repeats)]  # fmt: skip
    for fw in fws:
        argv += ["--firmware", fw]
    _, where = run_on_vcan0(argv, cwd=str(ROOT), timeout_s=3600)
    print(f"HIL lockstep speed per firmware, {args.scenario}, {where}:")
    report(out, fws)
    return 0


if __name__ == "__main__":
    sys.exit(main())
