"""Processor-in-the-loop figures: the M4 board image against the other firmwares.

    .venv/bin/python bench/bench_pil.py [--out DIR] [--scenario NAME] [--repeats N]
        [--no-realtime]

1. HIL lockstep speed (lean: --tick-latches-only --truth-period 0.1) with the python,
   c and m4 firmwares, in the same UML guest boot (or on the host's vcan0) and the
   same run, interleaved (bench/bench_hil_firmware.py's driver and report);
2. instructions per tick of the image measured in those m4 runs (-icount: SysTick
   counts instructions; worst and median over every tick of every run);
3. the realtime run with m4 (QEMU on the host's clock, SysTick the 10 Hz tick): the
   jitter of the board's ValveCommand arrivals against a 100 ms schedule, and the
   board's own wake-up latency after its SysTick period began;
4. flash and RAM of the whole image (arm-none-eabi-size: flash = text + data,
   RAM = data + bss, the 4 KiB stack included).
The machine is shared: compare medians of more than one run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
FIRMWARES = ["python", "c", "m4"]


def _bench_hil_firmware():  # the driver and report of the per-firmware bench
    spec = importlib.util.spec_from_file_location("bench_hil_firmware", ROOT / "bench" /
                                                  "bench_hil_firmware.py")  # fmt: skip
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _in_vcan(argv: list[str], mode: str, scenario: str, out: Path) -> None:
    """Run argv where a vcan0 is: the host's, else a UML guest with the m4 board's
    QEMU on the host for the session."""
    from hil.hil_run import HilSettings, uml_firmware_session
    from hil.vcan import host_has_vcan

    if host_has_vcan("vcan0"):
        subprocess.run(argv, cwd=ROOT, check=False)
        return
    from hil.uml import run_in_guest

    st = HilSettings(scenario, mode=mode, firmware="m4")
    with uml_firmware_session(st, out) as env:
        run_in_guest(argv, cwd=str(ROOT), env=env, timeout_s=3600)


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
    bhf = _bench_hil_firmware()
    bhf.FIDELITY.pop("full")  # the lean loop: what the tests and the campaign run
    if args.inside:  # the interleaved runs, where vcan0 is
        return int(bhf.inside(out / "speed", args.scenario, FIRMWARES, args.repeats))
    from hil.hil_run import HilSettings, prepare_firmware
    from hil.pil.image import image_path

    for fw in FIRMWARES:
        prepare_firmware(HilSettings(args.scenario, firmware=fw))
    speed = out / "speed"
    argv = [sys.executable, str(Path(__file__).resolve()), "--inside", "--out", str(out),
            "--scenario", args.scenario, "--repeats", str(args.repeats)]  # fmt: skip
    _in_vcan(argv, "lockstep", args.scenario, out)
    print(f"HIL lockstep speed (lean), {args.scenario}, x real time (10 ticks/s = 1.0):")
    bhf.report(speed, FIRMWARES)

    insns: list[int] = []
    worst_runs = []
    for d in sorted(speed.glob("lean_m4_*")):
        try:
            st = json.loads((d / "firmware_stats.json").read_text())
        except (OSError, ValueError):
            continue
        ipt = st.get("instructions_per_tick")
        if ipt:
            worst_runs.append(ipt["worst"])
            insns.append(ipt["median"])
    if insns:
        print(f"instructions per tick (m4, -icount): median of run medians "
              f"{statistics.median(insns):.0f}, worst {max(worst_runs)}")  # fmt: skip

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

    image = image_path("lockstep", "paper", None)
    sizes = image_sizes(image)
    print(f"image {image.relative_to(ROOT)}: flash {sizes['flash']} B (text {sizes['text']}, "
          f"data {sizes['data']}), RAM {sizes['ram']} B (data + bss {sizes['bss']}, "
          "4096 B of it the stack)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
