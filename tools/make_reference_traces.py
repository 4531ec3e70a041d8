"""Regenerate the reference traces in tests/data/ from real HIL runs.

    .venv/bin/python tools/make_reference_traces.py [--out tests/data] [CASE ...]

Each case is one `wsp hil` run (firmware and plant as processes over a real SocketCAN
vcan0: the host's when it has one, else one User-Mode Linux guest boot for all cases,
as `wsp hil --uml` does), lockstep ones with `--tick-latches-only --truth-period 0.1`
so that the traces stay small. The candump log of each run is shipped gzipped
(`NAME.log.gz`, python-can reads it as is) and, for one case, the BLF as well
(`NAME.blf`, compressed by its own format); `NAME.json` keeps the run's metrics.

Run it when the controller (firmware/) has been changed on purpose: the replay tests
(tests/test_replay*.py) then fail, because the shipped traces record the old
controller's valve commands. Check the new behaviour, regenerate, commit the traces.
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOCKSTEP_SMALL = ["--mode", "lockstep", "--tick-latches-only", "--truth-period", "0.1"]

# name: (wsp hil arguments, also ship the .blf)
CASES: dict[str, tuple[list[str], bool]] = {
    "paper-dry-loaded_lockstep": (
        ["--scenario", "paper-dry-loaded", "--controller", "paper", *LOCKSTEP_SMALL],
        False,
    ),
    "paper-degraded-loaded_lockstep": (
        ["--scenario", "paper-degraded-loaded", "--controller", "paper", *LOCKSTEP_SMALL],
        True,
    ),
    "degraded-loaded-40_realtime": (
        [
            "--scenario",
            "degraded-loaded-40",
            "--controller",
            "paper",
            "--mode",
            "realtime",
            "--truth-period",
            "0.1",
        ],
        False,
    ),
}
# Not shipped (large); for checking replay on a default-rate trace: name them explicitly.
EXTRA_CASES: dict[str, tuple[list[str], bool]] = {
    "paper-degraded-loaded_full": (
        ["--scenario", "paper-degraded-loaded", "--controller", "paper", "--mode", "lockstep"],
        False,
    ),
    "dry-loaded-30_realtime": (
        ["--scenario", "dry-loaded-30", "--controller", "paper", "--mode", "realtime"],
        False,
    ),
    "dry-loaded-30_realtime_full": (
        ["--scenario", "dry-loaded-30", "--controller", "paper", "--mode", "realtime"],
        False,
    ),
}
ALL_CASES = {**CASES, **EXTRA_CASES}

# The metrics fields that name files: written relative to the repository, so that the
# committed traces hold no machine path.
PATH_FIELDS = ("scenario_file", "parameter_file")


def repo_relative(path: str) -> str:
    """`path` relative to the repository root (POSIX form); a file outside it by name."""
    p = Path(path)
    try:
        return p.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return p.name


def run_cases(work: Path, names: list[str]) -> int:
    """Inside a machine with vcan0: run each case into work/NAME."""
    status: dict[str, int] = {}
    for name in names:
        argv = [sys.executable, "-m", "hil.cli", "hil", *ALL_CASES[name][0], "--no-plots"]
        argv += ["--out", str(work / name)]
        print("+", " ".join(argv), flush=True)
        status[name] = subprocess.run(argv, cwd=ROOT, check=False).returncode
        (work / "status.json").write_text(json.dumps(status) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="*", help=f"cases (default: {', '.join(CASES)})")
    p.add_argument("--out", type=Path, default=ROOT / "tests" / "data")
    p.add_argument("--keep", type=Path, help="also keep the whole run folders here")
    p.add_argument("--inside", type=Path, help=argparse.SUPPRESS)  # the guest's part
    args = p.parse_args(argv)
    names = args.cases or list(CASES)
    unknown = [n for n in names if n not in ALL_CASES]
    if unknown:
        p.error(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(ALL_CASES)}")
    if args.inside:
        return run_cases(args.inside, names)

    sys.path.insert(0, str(ROOT))
    from hil.uml import run_on_vcan0

    work = Path(tempfile.mkdtemp(prefix="wsp-reftraces-"))
    inner = [sys.executable, str(Path(__file__).resolve()), "--inside", str(work), *names]
    rc, _ = run_on_vcan0(inner, cwd=str(ROOT), timeout_s=1800, log_path=str(work / "guest.log"))
    status_path = work / "status.json"
    status = json.loads(status_path.read_text()) if status_path.exists() else {}
    failed = [n for n in names if status.get(n) != 0]
    if rc != 0 or failed:
        print(f"HIL runs failed (guest {rc}, cases {failed}); see {work}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    for name in names:
        run_dir = work / name
        gz = args.out / f"{name}.log.gz"
        with open(run_dir / "trace.log", "rb") as src, gzip.GzipFile(gz, "wb", 9, mtime=0) as dst:
            shutil.copyfileobj(src, dst)
        if ALL_CASES[name][1]:
            shutil.copyfile(run_dir / "trace.blf", args.out / f"{name}.blf")
        metrics = json.loads((run_dir / "metrics.json").read_text())
        for key in PATH_FIELDS:
            if isinstance(metrics.get(key), str):
                metrics[key] = repo_relative(metrics[key])
        metrics["wsp_hil_arguments"] = ALL_CASES[name][0]
        (args.out / f"{name}.json").write_text(json.dumps(metrics, indent=2) + "\n")
        print(f"wrote {args.out / name}.*  ({metrics.get('frames_recorded')} frames)")
    if args.keep:
        shutil.copytree(work, args.keep, dirs_exist_ok=True)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
