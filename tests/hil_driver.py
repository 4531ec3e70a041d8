"""Runs the HIL cases of tests/test_hil.py one after the other, as one command, so
that inside the UML guest they share a single boot. Each case is a `wsp hil`
invocation with its own --out folder; the exit status of each is written to
OUT/status.json. Not a test module itself (no test_ prefix)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

CASES = {
    # name: wsp hil arguments (the bus is the default socketcan vcan0)
    "paper_lockstep": [
        "--scenario", "paper-degraded-loaded", "--controller", "paper", "--mode", "lockstep",
        "--tick-latches-only", "--truth-period", "0.1",
    ],
    "off_lockstep": [
        "--scenario", "paper-degraded-loaded", "--controller", "off", "--mode", "lockstep",
        "--tick-latches-only", "--truth-period", "0.1", "--no-plots",
    ],
    "degraded_full_lockstep": [  # every 10 ms latch and truth record on the bus
        "--scenario", "paper-degraded-loaded", "--controller", "paper", "--mode", "lockstep",
        "--no-plots",
    ],
    "dry_full_lockstep": [
        "--scenario", "dry-loaded-30", "--controller", "paper", "--mode", "lockstep", "--no-plots",
    ],
    "dry_realtime": [
        "--scenario", "dry-loaded-30", "--controller", "paper", "--mode", "realtime", "--no-plots",
    ],
    "adaptive_lockstep": [
        "--scenario", "paper-degraded-loaded", "--controller", "adaptive", "--mode", "lockstep",
        "--tick-latches-only", "--truth-period", "0.1", "--no-plots",
    ],
    "adaptive_nvm_lockstep": [  # the board powers up with the factors of OUT/nvm_in.bin
        "--scenario", "paper-degraded-loaded", "--controller", "adaptive", "--mode", "lockstep",
        "--tick-latches-only", "--truth-period", "0.1", "--no-plots", "--nvm", "{out}/nvm_in.bin",
    ],
    "matrix_case_lockstep": [  # a case of the smoke matrix, by its results.csv name
        "--scenario", "smoke:4358024e60f8", "--controller", "adaptive", "--mode", "lockstep",
        "--tick-latches-only", "--truth-period", "0.1", "--no-plots",
    ],
}  # fmt: skip


def main(out: Path, names: list[str]) -> int:
    out.mkdir(parents=True, exist_ok=True)
    status: dict[str, int] = {}
    check = Path(__file__).with_name("busio_check.py")
    busio = [sys.executable, str(check), str(out / "busio.json")]
    status["busio"] = subprocess.run(busio, check=False).returncode
    for name in names:
        case = [a.replace("{out}", str(out)) for a in CASES[name]]
        argv = [sys.executable, "-m", "hil.cli", "hil", *case, "--out", str(out / name)]
        status[name] = subprocess.run(argv, check=False).returncode
        (out / "status.json").write_text(json.dumps(status) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), sys.argv[2:] or list(CASES)))
