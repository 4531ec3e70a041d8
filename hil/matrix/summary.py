"""summary.md and summary.json: per controller figures and the worst runs, computed
from the rows of results.csv alone.

Per controller (a controller with its calibration): runs; runs that did not stop
within the run's max time; runs with any locked time; the worst stopping distance
as a ratio of WSP-off's on the same case (over the cases where both stopped);
adhesion utilisation min and median; air consumed above WSP-off's on the same case
(median, max, NL); the lowest auxiliary reservoir pressure (bar gauge). Figures
that need WSP-off are null without an `off` run of the case. Then the acceptance
verdict of each judged controller (hil.matrix.acceptance).
"""

from __future__ import annotations

import json
import shlex
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from hil.matrix import acceptance
from hil.matrix.axes import AXIS_NAMES

WORST_N = 10


class Criterion(NamedTuple):
    key: str
    title: str
    worst_first: str  # "high" or "low"
    needs_off: bool


CRITERIA = (
    Criterion("locked_time_s", "locked time [s]", "high", False),
    Criterion("distance_ratio_to_off", "stopping distance / WSP-off's", "high", True),
    Criterion("adhesion_utilisation", "adhesion utilisation", "low", False),
    Criterion("air_above_off_nl", "air consumed above WSP-off [NL]", "high", True),
    Criterion("min_aux_reservoir_bar", "lowest aux reservoir [bar g]", "low", False),
)


def label_of(controller: str, calibration: str) -> str:
    return controller if not calibration else f"{controller} [{calibration}]"


def with_off_figures(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows with `distance_ratio_to_off` and `air_above_off_nl` added (None where the
    case has no stopped `off` run, or, for the ratio, this run did not stop)."""
    off = {r["case"]: r for r in rows if r["controller"] == "off" and not r["calibration"]}
    out = []
    for r in rows:
        ref = off.get(r["case"])
        ratio = air = None
        if ref is not None:
            air = r["air_consumed_nl"] - ref["air_consumed_nl"]
            if r["stopped"] and ref["stopped"]:
                ratio = r["stopping_distance_m"] / ref["stopping_distance_m"]
        out.append({**r, "distance_ratio_to_off": ratio, "air_above_off_nl": air})
    return out


def _values(rows: Sequence[dict[str, Any]], key: str) -> list[float]:
    return [r[key] for r in rows if r[key] is not None]


def _min(xs: list[float]) -> float | None:
    return min(xs) if xs else None


def _max(xs: list[float]) -> float | None:
    return max(xs) if xs else None


def median_or_none(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def controller_figures(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {
        "runs": len(rows),
        "runs_not_stopped": sum(1 for r in rows if not r["stopped"]),
        "runs_locked": sum(1 for r in rows if r["locked_time_s"] > 0),
        "worst_distance_ratio_to_off": _max(_values(rows, "distance_ratio_to_off")),
        "utilisation_min": _min(_values(rows, "adhesion_utilisation")),
        "utilisation_median": median_or_none(_values(rows, "adhesion_utilisation")),
        "air_above_off_nl_median": median_or_none(_values(rows, "air_above_off_nl")),
        "air_above_off_nl_max": _max(_values(rows, "air_above_off_nl")),
        "min_aux_reservoir_bar": _min(_values(rows, "min_aux_reservoir_bar")),
    }


def reproduce_command(matrix_source: str, row: dict[str, Any]) -> str:
    """The command that runs this run alone (its own results.csv and summary)."""
    ctl, cal = row["controller"], row["calibration"]
    out = f"out/case-{row['case']}"
    if cal and "=" in cal:  # a sweep's combination: KEY=VALUE;KEY=VALUE
        sets = " ".join(f"--set {shlex.quote(item)}" for item in cal.split(";"))
        return (
            f"wsp sweep --matrix {shlex.quote(matrix_source)} --case {row['case']} "
            f"--controller {ctl} {sets} --out {out}"
        )
    spec = ctl if not cal else f"{ctl}:{cal}"
    return (
        f"wsp matrix --matrix {shlex.quote(matrix_source)} --case {row['case']} "
        f"--controller {shlex.quote(spec)} --out {out}"
    )


def worst_runs(
    rows: Sequence[dict[str, Any]], crit: Criterion, matrix_source: str, n: int = WORST_N
) -> list[dict[str, Any]]:
    """The `n` worst runs by one criterion (ties in case id order). `ideal` is the
    reference and never listed; WSP-off is not listed by the criteria measured
    against WSP-off; locked time lists only runs that locked."""
    pool = [r for r in rows if r[crit.key] is not None and r["controller"] != "ideal"]
    if crit.needs_off:
        pool = [r for r in pool if r["controller"] != "off"]
    if crit.key == "locked_time_s":
        pool = [r for r in pool if r["locked_time_s"] > 0]
    sign = -1.0 if crit.worst_first == "high" else 1.0
    pool.sort(key=lambda r: (sign * r[crit.key], r["case"], r["controller"], r["calibration"]))
    return [
        {
            "case": r["case"],
            "controller": r["controller"],
            "calibration": r["calibration"],
            "value": r[crit.key],
            **{a: r[a] for a in AXIS_NAMES},
            "command": reproduce_command(matrix_source, r),
        }
        for r in pool[:n]
    ]


def compute_summary(rows: Sequence[dict[str, Any]], matrix_source: str) -> dict[str, Any]:
    rows = with_off_figures(rows)
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: (r["controller"], r["calibration"], r["case"])):
        groups.setdefault(label_of(r["controller"], r["calibration"]), []).append(r)
    return {
        "matrix": matrix_source,
        "cases": len({r["case"] for r in rows}),
        "runs": len(rows),
        "controllers": {label: controller_figures(g) for label, g in groups.items()},
        "acceptance": acceptance.compute_acceptance(groups, rows),
        "worst": {c.key: worst_runs(rows, c, matrix_source) for c in CRITERIA},
    }


FIGURE_LABELS = (
    ("runs", "runs"),
    ("runs_not_stopped", "runs not stopped"),
    ("runs_locked", "runs with locked time"),
    ("worst_distance_ratio_to_off", "worst distance / WSP-off"),
    ("utilisation_min", "utilisation min"),
    ("utilisation_median", "utilisation median"),
    ("air_above_off_nl_median", "air above WSP-off, median [NL]"),
    ("air_above_off_nl_max", "air above WSP-off, max [NL]"),
    ("min_aux_reservoir_bar", "lowest aux reservoir [bar g]"),
)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1000 else f"{v:.1f}"
    return str(v)


def format_markdown(summary: dict[str, Any]) -> str:
    ctls = list(summary["controllers"])
    lines = [
        f"# Matrix `{summary['matrix']}`: {summary['cases']} cases, {summary['runs']} runs",
        "",
        "| | " + " | ".join(ctls) + " |",
        "|---|" + "---|" * len(ctls),
    ]
    for key, label in FIGURE_LABELS:
        cells = [_fmt(summary["controllers"][c][key]) for c in ctls]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if "acceptance" in summary:
        lines += ["", *acceptance.format_markdown(summary["acceptance"])]
    for crit in CRITERIA:
        worst = summary["worst"][crit.key]
        lines += ["", f"## Worst runs: {crit.title}", ""]
        if not worst:
            lines.append("none")
            continue
        lines += [
            "| # | value | controller | case | " + " | ".join(AXIS_NAMES) + " | reproduce |",
            "|---|---|---|---|" + "---|" * len(AXIS_NAMES) + "---|",
        ]
        for i, w in enumerate(worst, 1):
            axes = " | ".join(str(w[a]) for a in AXIS_NAMES)
            ctl = label_of(w["controller"], w["calibration"])
            lines.append(
                f"| {i} | {_fmt(w['value'])} | {ctl} | {w['case']} | {axes} | `{w['command']}` |"
            )
    return "\n".join(lines) + "\n"


def write_summary(summary: dict[str, Any], out_dir: Path) -> list[Path]:
    md, js = out_dir / "summary.md", out_dir / "summary.json"
    md.write_text(format_markdown(summary))
    js.write_text(json.dumps(summary, indent=2) + "\n")
    return [md, js]
