"""`wsp sweep`: a matrix run for every combination of calibration values, ranked
against the hard constraints (hil.matrix.sweep), the best written as a calibration
file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from firmware.calibration import calibration_path
from hil.cli.matrix import add_selection_arguments, run_selection, select_cases
from hil.matrix.controllers import CALIBRATED
from hil.matrix.errors import MatrixError
from hil.matrix.runner import ControllerRun
from hil.matrix.sweep import (
    best_calibration_text,
    combinations,
    controller_runs,
    format_markdown,
    parse_set,
    rank,
    read_base,
)

BEST_FILE = "best_calibration.toml"


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("sweep", help="rank calibration value combinations over a matrix")
    add_selection_arguments(p)
    p.add_argument(
        "--controller", default="adaptive", help="the controller to calibrate (adaptive, paper)"
    )
    p.add_argument(
        "--calibration",
        type=Path,
        help="base calibration file (default: the controller's, paper.toml or default.toml)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        required=True,
        metavar="KEY=V1,V2,...",
        help="a calibration key (SECTION.KEY) and its values; repeat for more keys",
    )
    p.add_argument(
        "--tolerance-pct",
        type=float,
        default=0.0,
        help="a run counts as longer than WSP-off above (1 + this/100) x off (default 0)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.controller not in CALIBRATED:
        raise MatrixError(
            f"--controller: {args.controller!r} has no calibration; use {', '.join(CALIBRATED)}"
        )
    if args.out is None:
        raise MatrixError("--out: missing; give the output folder")  # before any work
    base_path, base = read_base(args.calibration or calibration_path(args.controller))
    keys = [parse_set(s, base, base_path) for s in args.sets]
    combos = combinations(keys, base)
    spec, cases, identity = select_cases(args)
    identity["sweep"] = {"base": base_path, "set": [c.label for c in combos]}
    controllers = [ControllerRun("off"), *controller_runs(args.controller, combos)]
    result = run_selection(args, spec, cases, controllers, identity, figures=False)
    ranked = rank(result.rows, args.controller, combos, len(cases), args.tolerance_pct / 100)
    md = args.out / "sweep.md"
    md.write_text(format_markdown(ranked, spec.source, args.controller))
    (args.out / "sweep.json").write_text(json.dumps(ranked, indent=2) + "\n")
    print(md.read_text().rstrip())
    print(f"wrote {md}")
    print(f"{result.runs_done_now} runs in {result.wall_s:.1f} s")
    best = ranked[0] if ranked and ranked[0]["feasible"] else None
    if best is None:
        print("no combination meets the constraints: no calibration file written")
        return 1
    combo = next(c for c in combos if c.label == best["calibration"])
    path = args.out / BEST_FILE
    path.write_text(best_calibration_text(combo, best, spec.source))
    print(f"wrote {path} (best: {combo.label})")
    return 0
