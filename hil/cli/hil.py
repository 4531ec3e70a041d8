"""`wsp hil`: a hardware-in-the-loop run over a CAN bus (vcan0 by default)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from hil import firmwares
from hil.errors import UserError
from hil.matrix.build import names_a_case, write_case_files


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("hil", help="run firmware and plant as processes over CAN, record, report")
    p.add_argument(
        "--scenario",
        required=True,
        help="scenario name (plant_sim/scenarios) or path, or a matrix case MATRIX:CASE "
        "(written to OUT/case-CASE.toml and its wagon file, which the run then reads)",
    )
    p.add_argument("--controller", choices=("off", "paper", "adaptive"), default="adaptive")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--interface", default="socketcan", help="python-can interface")
    p.add_argument("--channel", default="vcan0", help="CAN channel")
    p.add_argument("--out", type=Path, required=True, help="folder for trace, metrics, plots")
    p.add_argument("--uml", action="store_true", help="run inside a User-Mode Linux guest")
    p.add_argument("--timeout", type=float, default=900.0, help="give up after this [s]")
    p.add_argument("--fallback", type=float, default=0.2, help="plant valve fallback [s]")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--truth-period", type=float, help="plant truth frame period [s]")
    p.add_argument(
        "--tick-latches-only",
        action="store_true",
        help="lockstep: the plant sends only the encoder latch the board reads at each Sync",
    )
    p.add_argument(
        "--fault",
        metavar="SPEC",
        help="inject a fault between the processes, e.g. loss:p=0.2, dead:wheel=4,at=3, "
        "kill:at=4,restart=1.0 (grammar: hil/faults.py, README 'Safety and fault "
        "injection'); the firmware then runs on --fault-channel behind a gateway",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=50,
        metavar="0-99",
        help="realtime mode: run the firmware as SCHED_FIFO at this priority (0: normal "
        "policy; without the permission the firmware warns and runs normally)",
    )
    p.add_argument(
        "--firmware",
        choices=firmwares.names(),
        default=firmwares.DEFAULT,
        help="the firmware process (hil/firmwares.py): python -m firmware, or the C one",
    )
    p.add_argument("--fault-channel", default="vcan1", help="the firmware's bus with --fault")
    p.add_argument("--fault-seed", type=int, default=1, help="random seed of the fault")
    p.add_argument(
        "--nvm",
        type=Path,
        metavar="FILE",
        help="the firmware's non-volatile memory (learned wheel factors, loaded at start, "
        "saved at exit; default OUT/nvm.bin, which a later run into OUT loads)",
    )
    p.set_defaults(func=main)


def guest_argv(args: argparse.Namespace) -> list[str]:
    """The same command for inside the guest, without --uml."""
    argv = [
        sys.executable,
        "-m",
        "hil.cli",
        "hil",
        "--scenario",
        args.scenario,
        "--controller",
        args.controller,
        "--mode",
        args.mode,
        "--interface",
        args.interface,
        "--channel",
        args.channel,
        "--out",
        str(args.out.resolve()),
        "--timeout",
        str(args.timeout),
        "--fallback",
        str(args.fallback),
    ]
    if args.no_plots:
        argv.append("--no-plots")
    argv += ["--rt-priority", str(args.rt_priority)]
    argv += ["--firmware", args.firmware]
    if args.truth_period:
        argv += ["--truth-period", str(args.truth_period)]
    if args.tick_latches_only:
        argv.append("--tick-latches-only")
    if getattr(args, "fault", None):
        argv += ["--fault", args.fault, "--fault-channel", args.fault_channel]
        argv += ["--fault-seed", str(args.fault_seed)]
    if getattr(args, "nvm", None):
        argv += ["--nvm", str(args.nvm.resolve())]
    return argv


def main(args: argparse.Namespace) -> int:
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority must be from 0 to 99, not {args.rt_priority}")
    if names_a_case(args.scenario):
        # The plant and firmware processes (and the guest) read scenarios from files.
        args.scenario = str(write_case_files(args.scenario, args.out))
    if getattr(args, "fault", None):
        from hil.faults import parse_spec

        parse_spec(args.fault)  # a bad spec: one `error:` line before anything starts
    if args.uml:
        from hil.hil_run import HilSettings, prepare_firmware, uml_firmware_session
        from hil.uml import run_in_guest

        st = HilSettings(args.scenario, controller=args.controller, mode=args.mode,
                         interface=args.interface, firmware=args.firmware)  # fmt: skip
        # Built here, before the guest boots (it sees these files): errors as one line.
        prepare_firmware(st)
        args.out.mkdir(parents=True, exist_ok=True)
        with uml_firmware_session(st, args.out.resolve()) as guest_env:
            rc = run_in_guest(
                guest_argv(args),
                cwd=os.getcwd(),
                env=guest_env,
                timeout_s=args.timeout + 60,
                log_path=str(args.out.resolve() / "guest.log"),
            )
        metrics_path = args.out / "metrics.json"
        if metrics_path.exists():
            _print_summary(json.loads(metrics_path.read_text()))
        elif rc != 0:
            raise UserError(
                f"the HIL run in the UML guest failed (status {rc}); see {args.out}/guest.log"
            )
        return rc
    if args.interface == "socketcan":
        from hil.vcan import host_has_vcan

        missing = [c for c in (args.channel, args.fault_channel if args.fault else None) if c]
        if not all(host_has_vcan(c) for c in missing):
            raise UserError(
                f"no SocketCAN interface {' / '.join(missing)} on this host: run `make vcan` "
                "(Linux with the vcan module), or add --uml to run in a User-Mode Linux guest"
            )
    from hil.hil_run import HilSettings, run_hil

    rc, metrics = run_hil(
        HilSettings(
            scenario=args.scenario,
            controller=args.controller,
            mode=args.mode,
            interface=args.interface,
            channel=args.channel,
            out=args.out,
            timeout_s=args.timeout,
            fallback_s=args.fallback,
            plots=not args.no_plots,
            truth_period_s=args.truth_period,
            tick_latches_only=args.tick_latches_only,
            fault=args.fault,
            fault_channel=args.fault_channel,
            fault_seed=args.fault_seed,
            rt_priority=args.rt_priority or None,
            firmware=args.firmware,
            nvm=args.nvm,
        )
    )
    _print_summary(metrics)
    return rc


def _print_summary(m: dict[str, Any]) -> None:
    from hil.metrics import format_table

    print(
        f"HIL {m.get('mode')} run of {m.get('scenario')} on {m.get('interface')}:{m.get('channel')}"
    )
    print(format_table({f"hil {m.get('controller')}": m}))
    dropped = m.get("recorder_dropped_frames") or {}
    counted = [n for n in dropped.values() if n is not None]
    lost = f"dropped {sum(counted)}" if counted else "drops not counted"
    print(
        f"frames recorded {m.get('frames_recorded')} ({lost}), wall time "
        f"{m.get('wall_time_s')} s, firmware exit {m.get('firmware_exit')}, plant exit "
        f"{m.get('plant_exit')}"
    )
    diag = m.get("diagnostics")
    if diag:
        factors = " ".join(f"{f:.5f}" for f in diag["wheel_factors_end"])
        print(
            f"board: logic {diag['logic']}, NVM {m.get('nvm_file')} {diag['nvm_load']} at "
            f"start; wheel factors at the end {factors}"
        )
