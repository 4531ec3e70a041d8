"""`wsp faults`: the fault-injection campaign (hil/campaign.py), Markdown + JSON table."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from hil import firmwares
from hil.errors import UserError


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("faults", help="run the fault-injection campaign over HIL")
    p.add_argument("--out", type=Path, required=True, help="folder for runs and the table")
    p.add_argument("--reduced", action="store_true", help="the test suite's short matrix")
    p.add_argument("--scenario", action="append", help="scenario(s) (default: the matrix's)")
    p.add_argument("--fault", action="append", help="fault SPEC(s) (default: the matrix's)")
    p.add_argument("--uml", action="store_true", help="run inside one User-Mode Linux guest")
    p.add_argument("--interface", default="socketcan")
    p.add_argument("--channel", default="vcan0", help="the plant's bus")
    p.add_argument("--fault-channel", default="vcan1", help="the firmware's bus")
    p.add_argument("--timeout", type=float, default=300.0, help="per run [s]")
    p.add_argument(
        "--firmware",
        choices=firmwares.names(),
        default=firmwares.DEFAULT,
        help="the firmware process of every run (hil/firmwares.py)",
    )
    from hil.campaign import CONTROLLER, CONTROLLERS

    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=CONTROLLER,
        help=f"the firmware's logic in every run (default: {CONTROLLER}, the default "
        "calibration's)",
    )
    p.set_defaults(func=main)


def _matrix(args: argparse.Namespace) -> tuple[tuple[str, ...], tuple[str, ...]]:
    from hil import campaign

    scenarios = campaign.REDUCED_SCENARIOS if args.reduced else campaign.DEGRADED_SCENARIOS
    faults = campaign.REDUCED_FAULTS if args.reduced else campaign.FULL_FAULTS
    return tuple(args.scenario or scenarios), tuple(args.fault or faults)


def _prepare_firmware(firmware: str, controller: str, scenarios: tuple[str, ...]) -> None:
    from hil.hil_run import HilSettings, prepare_firmware

    for s in scenarios:  # one build per calibration the scenarios need
        prepare_firmware(HilSettings(s, controller=controller, firmware=firmware))


def main(args: argparse.Namespace) -> int:
    from hil.faults import parse_spec

    firmware = getattr(args, "firmware", firmwares.DEFAULT)
    scenarios, faults = _matrix(args)
    for spec in faults:
        parse_spec(spec)
    out = args.out.resolve()
    if args.uml:
        from hil.uml import run_in_guest

        out.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-m", "hil.cli", "faults", "--out", str(out)]
        for s in scenarios:
            argv += ["--scenario", s]
        for f in faults:
            argv += ["--fault", f]
        argv += ["--timeout", str(args.timeout), "--controller", args.controller]
        argv += ["--firmware", firmware]
        _prepare_firmware(firmware, args.controller, scenarios)  # on the host first
        n = len(scenarios) * len(faults)
        from hil.hil_run import HilSettings, uml_firmware_session

        # every run of the campaign: lockstep, paper (hil.campaign)
        st = HilSettings(scenarios[0], firmware=firmware)
        with uml_firmware_session(st, out) as guest_env:
            rc = run_in_guest(
                argv, cwd=os.getcwd(), env=guest_env, timeout_s=n * (args.timeout + 30) + 120,
                log_path=None,
            )  # fmt: skip
        table = out / "faults.md"
        if not table.exists():
            raise UserError(f"the campaign in the UML guest failed (status {rc})")
        print(table.read_text())
        summary = json.loads((out / "faults.json").read_text())
        return 0 if summary["passed"] == summary["runs"] else 1
    if args.interface == "socketcan":
        from hil.vcan import host_has_vcan

        for c in (args.channel, args.fault_channel):
            if not host_has_vcan(c):
                raise UserError(
                    f"no SocketCAN interface {c} on this host: create vcan0 and vcan1 "
                    "(see `make vcan`), or add --uml"
                )
    from hil.campaign import run_campaign

    rows = run_campaign(
        out,
        scenarios,
        faults,
        controller=args.controller,
        interface=args.interface,
        channel=args.channel,
        fault_channel=args.fault_channel,
        timeout_s=args.timeout,
        firmware=firmware,
    )
    print((out / "faults.md").read_text())
    return 0 if all(r["passed"] for r in rows) else 1
