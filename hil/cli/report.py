"""`wsp report`: the metrics JSON and plots of `wsp hil`, made from a trace alone."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_subparser(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        help="metrics and plots from a trace (or a `wsp hil` run folder) alone",
        description=(
            "Metrics JSON and figures of a run, from its trace: from the plant truth "
            "frames where present, else from the controller's frames (saying what could "
            "not be computed)."
        ),
    )
    p.add_argument("trace", type=Path, help="trace file, or a `wsp hil` run folder")
    p.add_argument("--scenario", help="scenario name or file, for ideal_stopping_distance_m")
    p.add_argument(
        "--out", type=Path, help="folder for metrics.json and plots/ (default: beside the trace)"
    )
    p.add_argument("--json", type=Path, help="also write the metrics JSON here")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from hil.metrics import format_table
    from hil.report import make_report

    metrics, written = make_report(
        args.trace, scenario=args.scenario, out=args.out, plots=not args.no_plots
    )
    print(f"report of {metrics['trace']} ({metrics['source']})")
    print(format_table({"trace": metrics}))
    extra = {k: v for k, v in metrics.items() if k.startswith("estimated_")}
    for key, value in extra.items():
        print(f"{key}: {value}")
    for note in metrics["notes"]:
        print(f"note: {note}")
    for path in written:
        print(f"wrote {path}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics, indent=2) + "\n")
    return 0
