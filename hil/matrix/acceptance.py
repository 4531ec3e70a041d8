"""The acceptance verdict of a matrix run: the qualification criteria of a WSP logic,
judged per controller from the rows of results.csv alone (summary.md, "Acceptance";
summary.json, "acceptance").

Two sets of runs are named by their WSP-off twin (the `off` run of the same case):
- low-adhesion runs: WSP-off locks a wheelset (some locked time), so the rail takes
  less than the brake asks and a WSP has work to do;
- dry runs without a slide: the rail is Table 1's dry set everywhere (`dry` or
  `dry*S`) and WSP-off's largest creep stays at or below NO_SLIDE_CREEP, so a WSP
  has nothing to do.

The criteria (key: what is measured, over which runs, the limit):
- `runs_locked`: runs with any locked time, every run: 0 (a locked wheel is a flat);
- `runs_longer_than_off`: runs whose stopping distance is above WSP-off's on the case,
  every run with both stopped: 0 (a WSP must never cost stopping distance; EN 15595
  judges the distance against a reference);
- `utilisation_min_low` / `utilisation_median_low`: adhesion utilisation (the ideal's
  distance over the run's) on the low-adhesion runs: at least UTILISATION_MIN and
  UTILISATION_MEDIAN;
- `air_ratio_to_paper_low`: the median over the low-adhesion runs of the air drawn
  above WSP-off, over the paper logic's median on the same cases: at most AIR_RATIO_MAX
  (air consumption is an EN 15595 qualification item); judged only beside a `paper`
  run of those cases, and not for `paper` itself;
- `min_aux_reservoir_bar`: the lowest auxiliary reservoir pressure (bar gauge) of any
  run: at least AUX_MIN_BAR_G;
- `dry_valve_cycles`: valve cycles (commanded transitions out of fill, all bogies) on
  the dry runs without a slide: 0.

Beside the criteria, `closest_to_lock` is not judged: the run without locked time whose
largest creep (any wheelset, `max_creep`) came nearest to a lock, that is to
1 - LOCK_RATIO (a wheelset turning at under 10 % of the vehicle's speed). "No locked
time" met with a run at 0.8 is met with little margin.

A criterion with no run to judge (no low-adhesion case, no `off` run) is `met` None:
not judged, which is not a pass. `ideal` and `off` are references, not judged.
What it cannot say: only what the matrix ran; a criterion met on it is met on those
cases.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from hil.matrix.axes import parse_adhesion
from hil.metrics import LOCK_RATIO

# Limits of the adaptive logic's qualification programme (README, "Acceptance").
UTILISATION_MIN = 0.95  # every low-adhesion run
UTILISATION_MEDIAN = 0.97  # median over the low-adhesion runs
# Air above WSP-off against the paper logic's: at most half (the paper's release-only
# bang-bang vents the reservoirs to about 2.4 bar gauge on degraded rail).
AIR_RATIO_MAX = 0.5
# Lowest auxiliary reservoir (bar gauge). The cylinder cannot be filled above its
# reservoir: at 3.0 bar gauge 83 % of the full application (3.6 bar gauge) is left.
AUX_MIN_BAR_G = 3.0
# Largest creep of a rolling wheelset (fraction): the paper's lowest release threshold
# (Table 2, 1.0 % above 70 km/h). WSP-off runs on dry rail creep at most about 0.1 %.
NO_SLIDE_CREEP = 0.01
# Runs named per criterion that is not met, worst first.
FAILING_N = 5
REFERENCES = ("ideal", "off")


class Criterion(NamedTuple):
    key: str
    title: str
    limit: float
    at_least: bool  # the value must be >= limit (else <= limit)


CRITERIA = (
    Criterion("runs_locked", "runs with locked time", 0, False),
    Criterion("runs_longer_than_off", "runs longer than WSP-off", 0, False),
    Criterion("utilisation_min_low", "utilisation, lowest (low adhesion)", UTILISATION_MIN, True),
    Criterion(
        "utilisation_median_low", "utilisation, median (low adhesion)", UTILISATION_MEDIAN, True
    ),
    Criterion(
        "air_ratio_to_paper_low",
        "air above WSP-off / paper's, median (low adhesion)",
        AIR_RATIO_MAX,
        False,
    ),
    Criterion("min_aux_reservoir_bar", "lowest aux reservoir [bar g]", AUX_MIN_BAR_G, True),
    Criterion("dry_valve_cycles", "valve cycles on dry rail without a slide", 0, False),
)


def _off_runs(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {r["case"]: r for r in rows if r["controller"] == "off" and not r["calibration"]}


def low_adhesion_cases(rows: Sequence[dict[str, Any]]) -> set[str]:
    """Cases whose WSP-off run locks a wheelset."""
    return {c for c, r in _off_runs(rows).items() if (r["locked_time_s"] or 0) > 0}


def dry_no_slide_cases(rows: Sequence[dict[str, Any]]) -> set[str]:
    """Cases on the dry set everywhere whose WSP-off run creeps at most NO_SLIDE_CREEP."""
    out = set()
    for c, r in _off_runs(rows).items():
        if parse_adhesion(r["adhesion"]).kind != "dry":
            continue
        creep = r["max_creep"] or []
        if creep and max(creep) <= NO_SLIDE_CREEP:
            out.add(c)
    return out


def _run(r: dict[str, Any], value: float) -> dict[str, Any]:
    return {"case": r["case"], "value": value}


def _worst(
    rows: Sequence[dict[str, Any]],
    value: Callable[[dict[str, Any]], Any],
    bad: Callable[[Any], bool],
    high_first: bool,
) -> list[dict[str, Any]]:
    pool = [(value(r), r) for r in rows]
    pool = [(v, r) for v, r in pool if v is not None and bad(v)]
    pool.sort(key=lambda vr: (-vr[0] if high_first else vr[0], vr[1]["case"]))
    return [_run(r, v) for v, r in pool]


def _verdict(crit: Criterion, value: float | None) -> bool | None:
    if value is None:
        return None
    return value >= crit.limit if crit.at_least else value <= crit.limit


def judge(
    rows: Sequence[dict[str, Any]],
    paper_air: dict[str, float],
    low: set[str],
    dry: set[str],
    is_paper: bool,
) -> dict[str, Any]:
    """The criteria for one controller's rows (with_off_figures applied): each with its
    value, limit, `met`, the number of failing runs and the worst FAILING_N of them;
    `met` overall is True only when every criterion is met."""
    low_rows = [r for r in rows if r["case"] in low]
    util = [r["adhesion_utilisation"] for r in low_rows if r["adhesion_utilisation"] is not None]
    ratios = [r for r in rows if r["distance_ratio_to_off"] is not None]
    aux = [r for r in rows if r["min_aux_reservoir_bar"] is not None]
    dry_rows = [r for r in rows if r["case"] in dry]
    air_ratio = None
    if not is_paper:
        pairs = [
            (r["air_above_off_nl"], paper_air[r["case"]])
            for r in low_rows
            if r["air_above_off_nl"] is not None and r["case"] in paper_air
        ]
        if pairs and len(pairs) == len(low_rows):
            ref = statistics.median(p for _, p in pairs)
            if ref > 0:
                air_ratio = statistics.median(a for a, _ in pairs) / ref
    values: dict[str, tuple[float | None, list[dict[str, Any]]]] = {
        "runs_locked": (
            sum(1 for r in rows if r["locked_time_s"] > 0) if rows else None,
            _worst(rows, lambda r: r["locked_time_s"], lambda v: v > 0, True),
        ),
        "runs_longer_than_off": (
            sum(1 for r in ratios if r["distance_ratio_to_off"] > 1.0) if ratios else None,
            _worst(ratios, lambda r: r["distance_ratio_to_off"], lambda v: v > 1.0, True),
        ),
        "utilisation_min_low": (
            min(util) if util else None,
            _worst(
                low_rows, lambda r: r["adhesion_utilisation"], lambda v: v < UTILISATION_MIN, False
            ),
        ),
        "utilisation_median_low": (statistics.median(util) if util else None, []),
        "air_ratio_to_paper_low": (air_ratio, []),
        "min_aux_reservoir_bar": (
            min(r["min_aux_reservoir_bar"] for r in aux) if aux else None,
            _worst(aux, lambda r: r["min_aux_reservoir_bar"], lambda v: v < AUX_MIN_BAR_G, False),
        ),
        "dry_valve_cycles": (
            sum(sum(r["valve_cycles"]) for r in dry_rows) if dry_rows else None,
            _worst(dry_rows, lambda r: sum(r["valve_cycles"]), lambda v: v > 0, True),
        ),
    }
    criteria = {}
    for crit in CRITERIA:
        value, failing = values[crit.key]
        met = _verdict(crit, value)
        criteria[crit.key] = {
            "value": value,
            "limit": crit.limit,
            "met": met,
            "failing_runs": len(failing) if met is False else 0,
            "failing": failing[:FAILING_N] if met is False else [],
        }
    return {
        "criteria": criteria,
        "met": all(c["met"] is True for c in criteria.values()),
        "closest_to_lock": closest_to_lock(rows),
    }


def closest_to_lock(rows: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The run without locked time whose largest wheelset creep is the highest: its case
    and that creep (fraction; a lock is above 1 - LOCK_RATIO); None without such a run."""
    best: dict[str, Any] | None = None
    for r in sorted(rows, key=lambda r: r["case"]):
        if r["locked_time_s"] > 0 or not r["max_creep"]:
            continue
        c = max(r["max_creep"])
        if best is None or c > best["value"]:
            best = {"case": r["case"], "value": c}
    return best


def compute_acceptance(
    groups: dict[str, list[dict[str, Any]]], rows: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """The verdict of every judged controller (`groups`: label -> its rows, with
    with_off_figures applied; `rows`: all of them)."""
    low = low_adhesion_cases(rows)
    dry = dry_no_slide_cases(rows)
    paper_air = {
        r["case"]: r["air_above_off_nl"]
        for r in rows
        if r["controller"] == "paper" and not r["calibration"] and r["air_above_off_nl"] is not None
    }
    judged = {}
    for label, g in groups.items():
        ctl = g[0]["controller"] if g else ""
        if ctl in REFERENCES:
            continue
        is_paper = ctl == "paper" and not g[0]["calibration"]
        judged[label] = judge(g, paper_air, low, dry, is_paper)
    return {
        "low_adhesion_cases": len(low),
        "dry_no_slide_cases": len(dry),
        "controllers": judged,
    }


def _cell(value: Any, met: bool | None) -> str:
    if value is None:
        return "not judged"
    text = f"{value:.4g}" if isinstance(value, float) else str(value)
    return f"{text} {'met' if met else 'NOT MET'}"


def format_markdown(acceptance: dict[str, Any]) -> list[str]:
    """The "Acceptance" section of summary.md (lines)."""
    ctls = list(acceptance["controllers"])
    lines = [
        "## Acceptance",
        "",
        f"{acceptance['low_adhesion_cases']} low-adhesion cases (WSP-off locks a wheelset), "
        f"{acceptance['dry_no_slide_cases']} dry cases without a slide.",
        "",
    ]
    if not ctls:
        return lines + ["no controller to judge"]
    lines += [
        "| criterion | limit | " + " | ".join(ctls) + " |",
        "|---|---|" + "---|" * len(ctls),
    ]
    for crit in CRITERIA:
        cells = []
        for c in ctls:
            got = acceptance["controllers"][c]["criteria"][crit.key]
            cells.append(_cell(got["value"], got["met"]))
        limit = f"{'>=' if crit.at_least else '<='} {crit.limit:g}"
        lines.append(f"| {crit.title} | {limit} | " + " | ".join(cells) + " |")
    verdicts = [
        "every criterion met" if acceptance["controllers"][c]["met"] else "NOT MET" for c in ctls
    ]
    lines.append("| **verdict** | | " + " | ".join(verdicts) + " |")
    for c in ctls:
        near = acceptance["controllers"][c].get("closest_to_lock")
        if near is not None:
            lines.append("")
            lines.append(
                f"{c}, closest to a lock without locked time: {near['case']}, largest creep "
                f"{near['value']:.3g} (a lock is above {1 - LOCK_RATIO:.2g})"
            )
    for c in ctls:
        for crit in CRITERIA:
            failing = acceptance["controllers"][c]["criteria"][crit.key]["failing"]
            if failing:
                n = acceptance["controllers"][c]["criteria"][crit.key]["failing_runs"]
                runs = ", ".join(f"{f['case']} ({f['value']:.4g})" for f in failing)
                lines.append("")
                lines.append(f"{c}, {crit.title}: {n} runs fail, the worst {runs}")
    return lines
