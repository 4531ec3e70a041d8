"""``python -m hil.uml``: fetch the guest, check its vcan0, or run a command in it.

    python -m hil.uml fetch                 # fetch and cache only
    python -m hil.uml check                 # boot, check python-can over vcan0
    python -m hil.uml run [--cwd DIR] -- CMD ARGS...

Exit status: the command's own (``run``, ``check``), 124 on timeout, 125 when the
guest failed before the command finished, 2 for a guest that cannot be had (one
``wsp-uml: error:`` line), 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import os
import sys

from hil.uml.cache import ensure_uml
from hil.uml.errors import UmlError
from hil.uml.guest import run_guest

__all__ = ["main"]

#: The program ``check`` runs inside the guest (hil/uml/check_vcan.py).
CHECK_MODULE = "hil.uml.check_vcan"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m hil.uml", description="UML guest with a real SocketCAN vcan0"
    )
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("fetch", help="fetch and cache the UML kernel only")
    p_check = sub.add_parser("check", help="boot and check python-can over vcan0")
    p_check.add_argument("--round-trips", type=int, default=500)
    p_run = sub.add_parser("run", help="run a command in the guest")
    p_run.add_argument("--cwd", default=os.getcwd())
    p_run.add_argument("--timeout", type=float, default=600)
    p_run.add_argument("--mem", default="1G")
    p_run.add_argument("--log", default=None, help="send the command's output to this file")
    p_run.add_argument("command", nargs=argparse.REMAINDER)
    for p in (p_check, p_run):
        p.add_argument("-v", "--verbose", action="store_true", help="print boot timing")
    args = parser.parse_args(argv)

    try:
        if args.cmd == "fetch":
            inst = ensure_uml()
            vers = ", ".join(f"{k} {v}" for k, v in sorted(inst.versions.items()))
            print(f"UML kernel {inst.release} ready in {inst.root} ({vers})")
            return 0
        if args.cmd == "check":
            res = run_guest(
                [sys.executable, "-m", CHECK_MODULE, str(args.round_trips)],
                cwd=os.getcwd(),
                timeout_s=300,
            )
            cmd_timing = res.boot_s
        else:
            command = list(args.command)
            if command and command[0] == "--":
                command = command[1:]
            if not command:
                parser.error("run needs a command after --")
            res = run_guest(
                command, cwd=args.cwd, timeout_s=args.timeout, mem=args.mem, log_path=args.log
            )
            cmd_timing = res.boot_s
    except UmlError as exc:
        print(f"wsp-uml: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wsp-uml: interrupted", file=sys.stderr)
        return 130
    if args.cmd == "check" or args.verbose:
        boot = f"{cmd_timing:.2f} s" if cmd_timing is not None else "n/a"
        print(
            f"wsp-uml: boot {boot}, total {res.total_s:.2f} s (boot + command + power-off), "
            f"exit code {res.returncode}",
            file=sys.stderr,
        )
    return res.returncode
