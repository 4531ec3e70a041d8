"""The acceptance verdict of summary.md / summary.json (hil.matrix.acceptance), on
hand-made results rows whose verdicts are worked out here."""

from __future__ import annotations

from typing import Any

from hil.matrix.acceptance import format_markdown
from hil.matrix.axes import AXIS_NAMES
from hil.matrix.summary import compute_summary
from hil.matrix.summary import format_markdown as summary_markdown


def row(case: str, controller: str, adhesion: str = "degraded", **metrics: Any) -> dict[str, Any]:
    r: dict[str, Any] = {a: "0" for a in AXIS_NAMES}
    r.update(
        case=case,
        controller=controller,
        calibration="",
        adhesion=adhesion,
        stopped=True,
        stopping_distance_m=1000.0,
        adhesion_utilisation=1.0,
        locked_time_s=0.0,
        air_consumed_nl=160.0,
        min_aux_reservoir_bar=4.0,
        max_creep=[0.001] * 6,
        valve_cycles=[0, 0, 0],
    )
    r.update(metrics)
    return r


def programme() -> list[dict[str, Any]]:
    """Three cases. `low1` and `low2`: WSP-off locks (low adhesion); `dry`: dry rail,
    WSP-off creeps 0.1 %; `dryslip`: dry*0.3, WSP-off creeps 2 % without locking."""
    off = {"locked_time_s": 10.0, "stopping_distance_m": 1000.0, "max_creep": [1.0] * 6}
    return [
        row("low1", "off", **off),
        row("low1", "paper", locked_time_s=2.0, air_consumed_nl=360.0, adhesion_utilisation=0.9),
        row(
            "low1",
            "adaptive",
            stopping_distance_m=1010.0,
            air_consumed_nl=240.0,
            adhesion_utilisation=0.96,
            min_aux_reservoir_bar=2.5,
        ),
        row("low1", "ideal"),
        row("low2", "off", **off),
        row("low2", "paper", air_consumed_nl=560.0, adhesion_utilisation=0.93),
        row(
            "low2",
            "adaptive",
            stopping_distance_m=900.0,
            air_consumed_nl=200.0,
            adhesion_utilisation=0.99,
            min_aux_reservoir_bar=3.2,
        ),
        row("low2", "ideal"),
        row("dry", "off", adhesion="dry"),
        row("dry", "paper", adhesion="dry", valve_cycles=[1, 0, 2]),
        row("dry", "adaptive", adhesion="dry"),
        row("dry", "ideal", adhesion="dry"),
        row("dryslip", "off", adhesion="dry*0.3", max_creep=[0.02] * 6),
        row("dryslip", "adaptive", adhesion="dry*0.3", valve_cycles=[3, 3, 3]),
        row("dryslip", "paper", adhesion="dry*0.3"),
        row("dryslip", "ideal", adhesion="dry*0.3"),
    ]


def criteria(acc: dict[str, Any], label: str) -> dict[str, dict[str, Any]]:
    return acc["controllers"][label]["criteria"]


def test_each_criterion_is_judged_on_its_own_runs() -> None:
    acc = compute_summary(programme(), "hand-made")["acceptance"]
    assert acc["low_adhesion_cases"] == 2  # low1, low2
    assert acc["dry_no_slide_cases"] == 1  # dry; dryslip's WSP-off creeps 2 %
    assert set(acc["controllers"]) == {"adaptive", "paper"}  # off and ideal: references
    a = criteria(acc, "adaptive")
    assert (a["runs_locked"]["value"], a["runs_locked"]["met"]) == (0, True)
    # low1 stops 1 % longer than WSP-off; the others equal or shorter.
    assert (a["runs_longer_than_off"]["value"], a["runs_longer_than_off"]["met"]) == (1, False)
    assert a["runs_longer_than_off"]["failing"] == [{"case": "low1", "value": 1.01}]
    # Utilisation over low1 and low2 only: 0.96 and 0.99 (dry's 1.0 not counted).
    assert a["utilisation_min_low"]["value"] == 0.96 and a["utilisation_min_low"]["met"]
    assert a["utilisation_median_low"]["value"] == 0.975
    assert a["utilisation_median_low"]["met"] is True
    # Air above WSP-off: adaptive 80 and 40 NL, paper 200 and 400: medians 60 / 300.
    assert abs(a["air_ratio_to_paper_low"]["value"] - 0.2) < 1e-12
    assert a["air_ratio_to_paper_low"]["met"] is True
    assert a["min_aux_reservoir_bar"]["value"] == 2.5
    assert a["min_aux_reservoir_bar"]["met"] is False
    assert a["min_aux_reservoir_bar"]["failing"] == [{"case": "low1", "value": 2.5}]
    # dryslip's valve cycles are not on dry rail without a slide.
    assert (a["dry_valve_cycles"]["value"], a["dry_valve_cycles"]["met"]) == (0, True)
    assert acc["controllers"]["adaptive"]["met"] is False
    p = criteria(acc, "paper")
    assert (p["runs_locked"]["value"], p["runs_locked"]["met"]) == (1, False)
    assert p["utilisation_min_low"]["value"] == 0.9 and p["utilisation_min_low"]["met"] is False
    assert p["utilisation_min_low"]["failing_runs"] == 2
    assert p["air_ratio_to_paper_low"]["met"] is None  # not against itself
    assert (p["dry_valve_cycles"]["value"], p["dry_valve_cycles"]["met"]) == (3, False)


def test_a_controller_meeting_every_limit_passes_and_one_run_off_fails_it() -> None:
    rows = [r for r in programme() if r["case"] != "dryslip"]
    for r in rows:
        if r["controller"] == "adaptive" and r["case"] == "low1":
            r.update(stopping_distance_m=1000.0, min_aux_reservoir_bar=3.0)
    acc = compute_summary(rows, "hand-made")["acceptance"]
    assert acc["controllers"]["adaptive"]["met"] is True
    text = "\n".join(format_markdown(acc))
    assert "| **verdict** | | every criterion met | NOT MET |" in text
    for r in rows:
        if r["controller"] == "adaptive" and r["case"] == "low2":
            r["adhesion_utilisation"] = 0.975
    a = criteria(compute_summary(rows, "hand-made")["acceptance"], "adaptive")
    assert a["utilisation_min_low"]["met"] is True  # 0.96
    assert a["utilisation_median_low"]["met"] is False  # (0.96 + 0.975) / 2 < 0.97
    for r in rows:
        if r["controller"] == "adaptive" and r["case"] == "low2":
            r["adhesion_utilisation"] = 0.949
    acc = compute_summary(rows, "hand-made")["acceptance"]
    a = criteria(acc, "adaptive")
    assert a["utilisation_min_low"]["met"] is False
    assert a["utilisation_median_low"]["met"] is False  # (0.96 + 0.949) / 2 < 0.97
    assert acc["controllers"]["adaptive"]["met"] is False


def test_without_wsp_off_or_paper_runs_nothing_is_passed() -> None:
    rows = [r for r in programme() if r["controller"] == "adaptive"]
    acc = compute_summary(rows, "hand-made")["acceptance"]
    a = criteria(acc, "adaptive")
    assert acc["low_adhesion_cases"] == 0
    for key in ("runs_longer_than_off", "utilisation_min_low", "air_ratio_to_paper_low"):
        assert a[key]["value"] is None and a[key]["met"] is None
    assert acc["controllers"]["adaptive"]["met"] is False
    # Without paper's runs of the low-adhesion cases the air is not judged either.
    rows = [r for r in programme() if r["controller"] != "paper"]
    a = criteria(compute_summary(rows, "hand-made")["acceptance"], "adaptive")
    assert a["air_ratio_to_paper_low"]["met"] is None


def test_summary_md_has_the_acceptance_table_with_the_failing_runs() -> None:
    md = summary_markdown(compute_summary(programme(), "hand-made"))
    head, _, rest = md.partition("## Acceptance")
    assert rest, "no Acceptance section"
    assert "## Worst runs" not in head.split("\n## ")[0] and "## Worst runs" in rest
    section = rest.split("## Worst runs")[0]
    assert "| runs longer than WSP-off | <= 0 | 1 NOT MET | 0 met |" in section
    assert (
        "| air above WSP-off / paper's, median (low adhesion) | <= 0.5 | 0.2 met | not judged |"
        in section
    )
    assert "adaptive, lowest aux reservoir [bar g]: 1 runs fail, the worst low1 (2.5)" in section


def test_the_run_closest_to_a_lock_is_named_and_locked_runs_are_not_it() -> None:
    """closest_to_lock: among the runs without locked time, the one whose largest
    wheelset creep is highest (a locked run's creep of 1.0 does not count)."""
    rows = programme()
    for r in rows:
        if r["controller"] == "adaptive" and r["case"] == "low2":
            r["max_creep"] = [0.05, 0.76, 0.1, 0.1, 0.2, 0.3]
        if r["controller"] == "adaptive" and r["case"] == "dry":
            r["max_creep"] = [0.9] * 6
            r["locked_time_s"] = 0.5
    summary = compute_summary(rows, "hand-made")
    acc = summary["acceptance"]["controllers"]
    assert acc["adaptive"]["closest_to_lock"] == {"case": "low2", "value": 0.76}
    assert acc["paper"]["closest_to_lock"]["case"] != "low1"  # paper's low1 locks
    md = summary_markdown(summary)
    assert (
        "adaptive, closest to a lock without locked time: low2, largest creep 0.76 "
        "(a lock is above 0.9)" in md
    )
