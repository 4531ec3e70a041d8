"""Calibration sweeps: combinations of calibration values, and their ranking.

`--set SECTION.KEY=V1,V2,...` lists the values of one key of the calibration file
(the text after '=' is the body of a TOML array: numbers, or arrays for keys such
as logic.creep_threshold_pct: `--set 'logic.creep_threshold_pct=[3.5,1.8,1.2,1.0]'`).
Every combination is a complete calibration, checked by
firmware.calibration.calibration_from_mapping (types, ranges, consistency) before
anything runs.

Ranking: a combination meets the hard constraints when every run of it stopped, no
run had any locked time, no run stopped longer than WSP-off on its case (ratio
above 1 + tolerance), and no run's auxiliary reservoir fell below the acceptance's
3.0 bar gauge (hil.matrix.acceptance.AUX_MIN_BAR_G). Those are ranked by median
adhesion utilisation (higher first), then the lowest utilisation (higher first), then
the median air consumed above WSP-off (lower first); the rest follow, fewest
violations (runs failing a constraint, counted once per constraint) first, then by
the same figures.
"""

from __future__ import annotations

import copy
import itertools
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from firmware.calibration import DEFAULT_PATH, calibration_from_mapping
from hil.matrix.acceptance import AUX_MIN_BAR_G
from hil.matrix.axes import fmt_number
from hil.matrix.errors import MatrixError
from hil.matrix.runner import ControllerRun
from hil.matrix.summary import median_or_none, with_off_figures
from hil.matrix.tomlwrite import dumps_sections


class SweepKey(NamedTuple):
    section: str
    key: str
    values: tuple[Any, ...]

    @property
    def name(self) -> str:
        return f"{self.section}.{self.key}"


class Combination(NamedTuple):
    label: str  # KEY=VALUE;KEY=VALUE, as results.csv's calibration column
    values: tuple[tuple[str, Any], ...]  # (section.key, value)
    mapping: dict[str, dict[str, Any]]  # the full calibration file's content


def read_base(path: Path | None) -> tuple[str, dict[str, Any]]:
    p = DEFAULT_PATH if path is None else path
    try:
        with open(p, "rb") as fh:
            return str(p), tomllib.load(fh)
    except OSError as exc:
        raise MatrixError(f"{p}: cannot read the calibration: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise MatrixError(f"{p}: not valid TOML: {exc}") from None


def _value_text(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "[" + ",".join(_value_text(x) for x in v) + "]"
    return fmt_number(v) if isinstance(v, float) else str(v)


def parse_set(text: str, base: dict[str, Any], base_path: str) -> SweepKey:
    name, sep, rhs = text.partition("=")
    section, dot, key = name.strip().partition(".")
    known = [f"{s}.{k}" for s, body in base.items() if isinstance(body, dict) for k in body]
    if not sep or not dot:
        raise MatrixError(f"--set {text!r}: write SECTION.KEY=V1,V2,... (keys: {', '.join(known)})")
    if key not in base.get(section, {}):
        raise MatrixError(
            f"--set {text!r}: {name.strip()} is not a key of {base_path}; keys: {', '.join(known)}"
        )
    try:
        values = tomllib.loads(f"v = [{rhs}]")["v"]
    except tomllib.TOMLDecodeError as exc:
        raise MatrixError(
            f"--set {text!r}: values must be TOML numbers or arrays separated by ',': {exc}"
        ) from None
    if not values:
        raise MatrixError(f"--set {text!r}: give at least one value after '='")
    return SweepKey(section, key, tuple(values))


def combinations(keys: Sequence[SweepKey], base: dict[str, Any]) -> list[Combination]:
    """Every combination, each checked as a whole calibration (raises MatrixError)."""
    names = [k.name for k in keys]
    if len(set(names)) != len(names):
        raise MatrixError("--set: a key is given twice; list all its values in one --set")
    out = []
    for combo in itertools.product(*(k.values for k in keys)):
        mapping = copy.deepcopy(base)
        for k, v in zip(keys, combo, strict=True):
            mapping[k.section][k.key] = v
        label = ";".join(f"{k.name}={_value_text(v)}" for k, v in zip(keys, combo, strict=True))
        try:
            calibration_from_mapping(mapping, f"--set {label}")
        except ValueError as exc:
            raise MatrixError(str(exc)) from None
        values = tuple((k.name, v) for k, v in zip(keys, combo, strict=True))
        out.append(Combination(label, values, mapping))
    return out


def controller_runs(name: str, combos: Sequence[Combination]) -> list[ControllerRun]:
    return [
        ControllerRun(name, c.label, calibration_from_mapping(c.mapping, f"--set {c.label}"))
        for c in combos
    ]


def rank(
    rows: Sequence[dict[str, Any]],
    controller: str,
    combos: Sequence[Combination],
    n_cases: int,
    tolerance: float = 0.0,
) -> list[dict[str, Any]]:
    """One entry per combination (figures and `feasible`), best first."""
    rows = with_off_figures(rows)
    table = []
    for c in combos:
        g = [r for r in rows if r["controller"] == controller and r["calibration"] == c.label]
        ratios = [r["distance_ratio_to_off"] for r in g if r["distance_ratio_to_off"] is not None]
        util = [r["adhesion_utilisation"] for r in g if r["adhesion_utilisation"] is not None]
        air = [r["air_above_off_nl"] for r in g if r["air_above_off_nl"] is not None]
        not_stopped = sum(1 for r in g if not r["stopped"])
        locked = sum(1 for r in g if r["locked_time_s"] > 0)
        longer = sum(1 for x in ratios if x > 1.0 + tolerance)
        low_aux = sum(
            1
            for r in g
            if r["min_aux_reservoir_bar"] is not None and r["min_aux_reservoir_bar"] < AUX_MIN_BAR_G
        )
        violations = not_stopped + locked + longer + low_aux
        entry: dict[str, Any] = {
            "calibration": c.label,
            "values": dict(c.values),
            "runs": len(g),
            "runs_not_stopped": not_stopped,
            "runs_locked": locked,
            "runs_longer_than_off": longer,
            "runs_aux_below_min": low_aux,
            "worst_distance_ratio_to_off": max(ratios) if ratios else None,
            "utilisation_median": median_or_none(util),
            "utilisation_min": min(util) if util else None,
            "air_above_off_nl_median": median_or_none(air),
        }
        entry["violations"] = violations
        entry["feasible"] = violations == 0 and len(g) == n_cases and len(ratios) == n_cases
        table.append(entry)

    def key(e: dict[str, Any]) -> tuple[Any, ...]:
        return (
            not e["feasible"],
            e["violations"],
            -(e["utilisation_median"] or 0.0),
            -(e["utilisation_min"] or 0.0),
            e["air_above_off_nl_median"] if e["air_above_off_nl_median"] is not None else 1e300,
            e["calibration"],
        )

    return sorted(table, key=key)


def best_calibration_text(best: Combination, entry: dict[str, Any], matrix: str) -> str:
    header = [
        "Calibration of the WSP controller core (firmware/calibration.py reads it),",
        f"the best combination of a `wsp sweep` over matrix {matrix}:",
        f"  {best.label}",
        f"median adhesion utilisation {entry['utilisation_median']}, lowest "
        f"{entry['utilisation_min']}, median air above WSP-off {entry['air_above_off_nl_median']}"
        " NL;",
        "no locked time, never longer than WSP-off and no auxiliary reservoir below",
        f"{AUX_MIN_BAR_G} bar gauge on any case of that matrix.",
        "Every other value is the base calibration's; see firmware/calibration/default.toml",
        "for their sources.",
    ]
    return dumps_sections(best.mapping, header)


def format_markdown(ranked: Sequence[dict[str, Any]], matrix: str, controller: str) -> str:
    cols = (
        ("feasible", "meets constraints"),
        ("runs", "runs"),
        ("runs_locked", "locked"),
        ("runs_longer_than_off", "longer than off"),
        ("runs_aux_below_min", f"aux < {AUX_MIN_BAR_G:g} bar g"),
        ("runs_not_stopped", "not stopped"),
        ("worst_distance_ratio_to_off", "worst dist / off"),
        ("utilisation_median", "util median"),
        ("utilisation_min", "util min"),
        ("air_above_off_nl_median", "air above off median [NL]"),
    )
    lines = [
        f"# Sweep of `{controller}` over matrix `{matrix}`: {len(ranked)} combinations",
        "",
        "| rank | calibration | " + " | ".join(c[1] for c in cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for i, e in enumerate(ranked, 1):
        cells = []
        for key, _ in cols:
            v = e[key]
            cells.append(
                "yes"
                if v is True
                else "no"
                if v is False
                else "-"
                if v is None
                else f"{v:.4g}"
                if isinstance(v, float)
                else str(v)
            )
        lines.append(f"| {i} | `{e['calibration']}` | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
