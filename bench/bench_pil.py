"""Processor-in-the-loop figures: the M4 board image against the other firmwares.

    .venv/bin/python bench/bench_pil.py [--out DIR] [--scenario NAME] [--repeats N]
        [--no-realtime]

1. HIL lockstep speed (lean: --tick-latches-only --truth-period 0.1), in ticks per
   second of wall time, with the python, c and m4 firmwares (paper controller) and
   the m4 image of the adaptive controller, in the same UML guest boot (or on the
   host's vcan0) and the same run, interleaved;
2. instructions per tick of each m4 image measured in those runs (-icount: SysTick
   counts instructions; the median over every tick of a run, median of the runs,
   and the worst tick of all runs);
3. the realtime run with m4 (QEMU on the host's clock, SysTick the 10 Hz tick): the
   jitter of the board's ValveCommand arrivals against a 100 ms schedule, and the
   board's own wake-up latency after its SysTick period began;
4. flash and RAM of each whole image (arm-none-eabi-size: flash = text + data,
   RAM = data + bss, the 4 KiB stack included).
The machine is shared: compare medians of more than one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
LEAN = ["--tick-latches-only", "--truth-period", "0.1"]
TICK_S = 0.1  # the calibration's tick (one Sync per tick in lockstep)


class Loop(NamedTuple):
    """One firmware and controller in the interleaved lockstep runs."""

    firmware: str
    controller: str

    @property
    def label(self) -> str:
        return f"{self.firmware}-{self.controller}"


LOOPS = [Loop("python", "paper"), Loop("c", "paper"), Loop("m4", "paper"), Loop("m4", "adaptive")]


def inside(out: Path, scenario: str, repeats: int) -> int:
    """The interleaved lockstep runs, where vcan0 is: OUT/<label>_<i>."""
    for i in range(repeats):
        for loop in LOOPS:
            argv = [sys.executable, "-m", "hil.cli", "hil", "--scenario", scenario,
                    "--controller", loop.controller, "--mode", "lockstep", "--firmware",
                    loop.firmware, "--no-plots", "--out", str(out / f"{loop.label}_{i}"),
                    *LEAN]  # fmt: skip
            subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, check=False)
    return 0


def _runs(speed: Path, loop: Loop) -> list[tuple[dict, dict]]:
    """(plant statistics, firmware statistics) of each run of `loop` that finished."""
    runs = []
    for d in sorted(speed.glob(f"{loop.label}_*")):
        try:
            plant = json.loads((d / "plant_stats.json").read_text())
            fw = json.loads((d / "firmware_stats.json").read_text())
        except (OSError, ValueError):
            continue
        runs.append((plant, fw))
    return runs


def report_speed(speed: Path) -> None:
    print(f"{'loop':14s} {'ticks/s':>8s} {'x real time':>12s} runs (ticks/s each)")
    for loop in LOOPS:
        rates = [p["sim_time_s"] / TICK_S / p["wall_time_s"] for p, _ in _runs(speed, loop)]
        if not rates:
            print(f"{loop.label:14s} {'no run':>8s}")
            continue
        med = statistics.median(rates)
        each = ", ".join(f"{r:.1f}" for r in rates)
        print(f"{loop.label:14s} {med:8.1f} {med * TICK_S:12.2f} {len(rates)} ({each})")


def report_instructions(speed: Path) -> None:
    for loop in LOOPS:
        if loop.firmware != "m4":
            continue
        ipt = [fw["instructions_per_tick"] for _, fw in _runs(speed, loop)
               if fw.get("instructions_per_tick")]  # fmt: skip
        if not ipt:
            print(f"instructions per tick ({loop.label}): no run")
            continue
        median = statistics.median(x["median"] for x in ipt)
        worst = max(x["worst"] for x in ipt)
        first = [x["first_tick"] for x in ipt]
        print(f"instructions per tick ({loop.label}, -icount): median {median:.0f}, "
              f"worst {worst}, first tick {first} ({len(ipt)} runs)")  # fmt: skip


def _in_vcan(argv: list[str], mode: str, scenario: str, out: Path) -> None:
    """Run argv where a vcan0 is: the host's, else a UML guest with the m4 board's
    QEMU on the host for the session."""
    from hil.hil_run import HilSettings, uml_firmware_session
    from hil.uml import run_on_vcan0

    st = HilSettings(scenario, mode=mode, firmware="m4")
    run_on_vcan0(
        argv, cwd=str(ROOT), timeout_s=3600, guest_session=lambda: uml_firmware_session(st, out)
    )


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def image_sizes(image: Path) -> dict[str, int]:
    done = subprocess.run(["arm-none-eabi-size", str(image)], capture_output=True, text=True,
                          check=True)  # fmt: skip
    text, data, bss = (int(x) for x in done.stdout.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_pil")
    ap.add_argument("--scenario", default="paper-degraded-loaded")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-realtime", action="store_true")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    if args.inside:  # the interleaved runs, where vcan0 is
        return inside(out / "speed", args.scenario, args.repeats)
    from hil.hil_run import HilSettings, prepare_firmware
    from hil.pil.image import image_path

    for loop in LOOPS:
        prepare_firmware(HilSettings(args.scenario, controller=loop.controller,
                                     firmware=loop.firmware))  # fmt: skip
    speed = out / "speed"
    argv = [sys.executable, str(Path(__file__).resolve()), "--inside", "--out", str(out),
            "--scenario", args.scenario, "--repeats", str(args.repeats)]  # fmt: skip
    _in_vcan(argv, "lockstep", args.scenario, out)
    print(f"HIL lockstep speed (lean), {args.scenario}, one Sync per tick (10 ticks/s = 1.0 x):")
    report_speed(speed)
    report_instructions(speed)

    if not args.no_realtime:
        rt = out / "realtime"
        argv = [sys.executable, "-m", "hil.cli", "hil", "--scenario", "dry-loaded-30",
                "--controller", "paper", "--mode", "realtime", "--firmware", "m4",
                "--no-plots", "--out", str(rt)]  # fmt: skip
        prepare_firmware(HilSettings("dry-loaded-30", mode="realtime", firmware="m4"))
        _in_vcan(argv, "realtime", "dry-loaded-30", out)
        try:
            st = json.loads((rt / "firmware_stats.json").read_text())
            j = st["jitter_us"]
            print(f"realtime m4 (QEMU on the host clock, no -icount): ValveCommand arrival "
                  f"jitter p50 {percentile(j, 50):.0f} us, p99 {percentile(j, 99):.0f} us, "
                  f"max {max(j):.0f} us over {len(j)} ticks, overruns {st['overruns']}; "
                  f"board wake-up latency {st.get('board_wake_latency_us')}")  # fmt: skip
        except (OSError, ValueError, KeyError) as exc:
            print(f"realtime m4: no result ({exc})")

    for controller in ("paper", "adaptive"):
        image = image_path("lockstep", controller, None)
        sizes = image_sizes(image)
        print(f"image {image.relative_to(ROOT)}: flash {sizes['flash']} B (text "
              f"{sizes['text']}, data {sizes['data']}), RAM {sizes['ram']} B (data + bss "
              f"{sizes['bss']}, 4096 B of it the stack)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
