"""`wsp sweep`: combinations of calibration values run over a matrix, checked
against the calibration's ranges, ranked (recomputed here from results.csv), and
the best written as a calibration file that loads."""

from __future__ import annotations

import csv
import json
import statistics
import tomllib
from pathlib import Path

import pytest

from firmware.calibration import PAPER_PATH, load_calibration
from hil.cli import main as wsp_main

THRESHOLDS = ("[3.5,1.8,1.2,1.0]", "[0.05,0.05,0.05,0.05]")
A_MIN = (-1.5, -1.0)
MATRIX = """
[[block]]
speed_kmh = [30]
adhesion = ["dry", "dry*0.5"]
"""


@pytest.fixture(scope="module")
def sweep_out(tmp_path_factory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("sweep")
    matrix = out / "m.toml"
    matrix.write_text(MATRIX)
    code = wsp_main(
        [
            "sweep", "--matrix", str(matrix), "--controller", "paper",
            "--set", "logic.creep_threshold_pct=" + ",".join(THRESHOLDS),
            "--set", "estimator.a_min_mps2=" + ",".join(str(a) for a in A_MIN),
            "--out", str(out / "run"), "--workers", "2",
        ]
    )  # fmt: skip
    return out / "run", code


def test_sweep_ranks_combinations_and_writes_the_best(sweep_out) -> None:
    out, code = sweep_out
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    off = {r["case"]: r for r in rows if r["controller"] == "off"}
    assert len(off) == 2
    paper = [r for r in rows if r["controller"] == "paper"]
    labels = sorted({r["calibration"] for r in paper})
    assert len(labels) == 4 and len(paper) == 8
    # every combination of the two keys, each a complete calibration
    for t in THRESHOLDS:
        for a in A_MIN:
            t_text = t.replace("1.0]", "1]")
            a_text = repr(a).removesuffix(".0")
            assert f"logic.creep_threshold_pct={t_text};estimator.a_min_mps2={a_text}" in labels

    def figures(label: str) -> dict[str, object]:
        g = [r for r in paper if r["calibration"] == label]
        ratios = [
            float(r["stopping_distance_m"]) / float(off[r["case"]]["stopping_distance_m"])
            for r in g
        ]
        util = [float(r["adhesion_utilisation"]) for r in g]
        air = [float(r["air_consumed_nl"]) - float(off[r["case"]]["air_consumed_nl"]) for r in g]
        feasible = all(float(r["locked_time_s"]) == 0 for r in g) and max(ratios) <= 1.0
        feasible = feasible and all(r["stopped"] == "true" for r in g)
        feasible = feasible and all(float(r["min_aux_reservoir_bar"]) >= 3.0 for r in g)
        return {
            "feasible": feasible,
            "key": (statistics.median(util), min(util), -statistics.median(air)),
        }

    mine = {label: figures(label) for label in labels}
    feasible = [x for x in labels if mine[x]["feasible"]]
    # the sweep is built so that both outcomes occur: a 0.05 % creep threshold releases
    # on the creep of ordinary braking, so it stops longer than WSP-off
    assert feasible and len(feasible) < len(labels)
    assert all("0.05" not in x for x in feasible)
    ranked = json.loads((out / "sweep.json").read_text())
    assert [e["calibration"] for e in ranked][: len(feasible)] == sorted(
        feasible, key=lambda x: (tuple(-v for v in mine[x]["key"]), x)
    )
    assert [e["feasible"] for e in ranked] == [True] * len(feasible) + [False] * (
        len(labels) - len(feasible)
    )
    best = ranked[0]
    assert code == 0

    cal = load_calibration(out / "best_calibration.toml")
    default = load_calibration(PAPER_PATH)
    assert cal.a_min_mps2 == best["values"]["estimator.a_min_mps2"]
    assert list(cal.creep_threshold_pct) == best["values"]["logic.creep_threshold_pct"]
    with open(PAPER_PATH, "rb") as fh:
        base = tomllib.load(fh)
    with open(out / "best_calibration.toml", "rb") as fh:
        written = tomllib.load(fh)
    for section, body in base.items():
        for key, value in body.items():
            if f"{section}.{key}" not in best["values"]:
                assert written[section][key] == value, (section, key)
    assert cal.reference_rank == default.reference_rank


def _row(case: str, controller: str, calibration: str, **figures: object) -> dict[str, object]:
    row: dict[str, object] = {
        "case": case,
        "controller": controller,
        "calibration": calibration,
        "stopped": True,
        "stopping_distance_m": 100.0,
        "adhesion_utilisation": 0.95,
        "locked_time_s": 0.0,
        "air_consumed_nl": 200.0,
        "min_aux_reservoir_bar": 4.0,
    }
    return row | figures


def test_a_reservoir_below_3_bar_gauge_is_a_violation_of_its_own() -> None:
    """Hand-made rows: A has the higher median utilisation and one run whose auxiliary
    reservoir ends at 2.9 bar gauge; B none. B meets the constraints and ranks first;
    C, whose two runs are both low and one also longer than WSP-off, has 3 violations."""
    from hil.matrix.sweep import Combination, rank

    combos = [Combination(x, (("adaptive.k", i),), {}) for i, x in enumerate("ABC")]
    rows = [_row(c, "off", "", stopping_distance_m=120.0, air_consumed_nl=150.0) for c in "xy"]
    rows += [
        _row("x", "adaptive", "A", adhesion_utilisation=0.99, min_aux_reservoir_bar=2.9),
        _row("y", "adaptive", "A", adhesion_utilisation=0.99),
        _row("x", "adaptive", "B", adhesion_utilisation=0.96, min_aux_reservoir_bar=3.0),
        _row("y", "adaptive", "B", adhesion_utilisation=0.96),
        _row("x", "adaptive", "C", min_aux_reservoir_bar=1.0, stopping_distance_m=121.0),
        _row("y", "adaptive", "C", min_aux_reservoir_bar=2.0),
    ]
    ranked = rank(rows, "adaptive", combos, n_cases=2)
    assert [e["calibration"] for e in ranked] == ["B", "A", "C"]
    assert [e["runs_aux_below_min"] for e in ranked] == [0, 1, 2]
    assert [e["violations"] for e in ranked] == [0, 1, 3]
    assert [e["feasible"] for e in ranked] == [True, False, False]


@pytest.mark.parametrize(
    ("setting", "fragment"),
    [
        ("estimator.a_min_mps2=-20", "estimator.a_min_mps2"),
        ("estimator.a_min_mps2=-20", "allowed -10.0 .. -0.01"),
        ("logic.creep_threshold_pct=[1.0,1.0]", "4 bands"),
        ("estimator.nope=1", "not a key of"),
        ("a_min_mps2=1", "SECTION.KEY"),
        ("estimator.a_min_mps2=fast", "TOML numbers"),
        ("estimator.a_min_mps2=", "at least one value"),
    ],
)
def test_sweep_values_checked_against_the_calibration(
    tmp_path: Path, capsys, setting: str, fragment: str
) -> None:
    code = wsp_main(["sweep", "--matrix", "smoke", "--set", setting, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and fragment in err[0], err
    assert not (tmp_path / "o").exists()


def test_sweep_controller_must_have_a_calibration(tmp_path: Path, capsys) -> None:
    argv = [
        "sweep",
        "--matrix",
        "smoke",
        "--controller",
        "off",
        "--set",
        "timing.tick_period_s=0.1",
    ]
    assert wsp_main([*argv, "--out", str(tmp_path)]) == 2
    assert "has no calibration" in capsys.readouterr().err
