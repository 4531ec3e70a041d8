"""Run matrix cases under the truth oracle (hil/truth_oracle.py): what the wagon's
valves and the safety timer cost a WSP that knows the rail and the cylinder pressures.

    .venv/bin/python tools/truth_oracle_runs.py --matrix en15595-like \\
        [--case ID ...] [--results DIR/results.csv] [--no-safety-timer] [--margin 0.97] \\
        [--pulses]

One markdown row per case: the oracle's adhesion utilisation, distance against
WSP-off, lowest auxiliary reservoir (bar gauge) and air drawn (NL); with --results
(a `wsp matrix` results.csv that has off and adaptive rows for the cases) the
adaptive logic's figures beside them. Without --case, every case of the matrix.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.matrix.build import build_case  # noqa: E402
from hil.matrix.errors import MatrixError  # noqa: E402
from hil.matrix.spec import load_matrix  # noqa: E402
from hil.metrics import compute_metrics  # noqa: E402
from hil.offline import run  # noqa: E402
from hil.truth_oracle import MARGIN, run_oracle  # noqa: E402


def _rows(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    try:
        with open(path, newline="") as f:
            return {(r["case"], r["controller"]): r for r in csv.DictReader(f)}
    except (OSError, KeyError) as e:
        raise SystemExit(f"--results {path}: not a readable matrix results.csv ({e})") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--matrix", default="en15595-like", help="matrix name or file")
    ap.add_argument("--case", action="append", default=[], help="case id (repeat)")
    ap.add_argument("--results", type=Path, help="a wsp matrix results.csv, for off/adaptive")
    ap.add_argument("--no-safety-timer", action="store_true", help="holds without limit")
    ap.add_argument("--margin", type=float, default=MARGIN, help="fraction of p* held below")
    ap.add_argument(
        "--pulses", action="store_true", help="fills may end after 10-30 ms (ValveCommand PulseN)"
    )
    args = ap.parse_args(argv)
    if not 0.5 <= args.margin <= 1.0:
        raise SystemExit(f"--margin {args.margin}: give a fraction from 0.5 to 1.0")
    try:
        spec = load_matrix(args.matrix)
    except MatrixError as e:
        raise SystemExit(f"--matrix {args.matrix}: {e}") from None
    by_id = {c.id: c for c in spec.all_cases()}
    unknown = [c for c in args.case if c not in by_id]
    if unknown:
        raise SystemExit(f"--case {', '.join(unknown)}: not in matrix {args.matrix}")
    rows = _rows(args.results) if args.results else {}
    timer = not args.no_safety_timer
    head = ["case", "adhesion", "load", "km/h", "utilisation", "/ WSP-off", "aux min [bar g]"]
    head.append("air [NL]")
    if rows:
        head.append("adaptive (the same four)")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for cid in args.case or list(by_id):
        case = by_id[cid]
        sc, params = build_case(case, spec.name)
        ideal = run(params, sc, None, ideal=True).series.stopping_distance_m
        off = rows.get((cid, "off"))
        off_m = float(off["stopping_distance_m"]) if off else None
        if off_m is None:
            off_m = run(params, sc, None).series.stopping_distance_m
        m = compute_metrics(run_oracle(params, sc, args.margin, timer, args.pulses).series, ideal)
        cells = [
            cid,
            case.adhesion,
            case.load,
            str(case.speed_kmh),
            f"{m['adhesion_utilisation']}",
            f"{m['stopping_distance_m'] / off_m:.3f}" if m["stopped"] else "not stopped",
            f"{m['min_aux_reservoir_bar']:.2f}",
            f"{m['air_consumed_nl']:.0f}",
        ]
        ad = rows.get((cid, "adaptive"))
        if ad:
            cells.append(
                f"adaptive: {ad['adhesion_utilisation']}, "
                f"{float(ad['stopping_distance_m']) / off_m:.3f}, "
                f"{float(ad['min_aux_reservoir_bar']):.2f}, {float(ad['air_consumed_nl']):.0f}"
            )
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
