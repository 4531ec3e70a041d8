"""`wsp sim --ticks` and matrix cases as `wsp sim` scenarios (hil.tick_log,
hil.matrix.build.case_scenario)."""

from __future__ import annotations

import csv
import json

import pytest

from hil.matrix.build import build_case, case_scenario
from hil.matrix.errors import MatrixError
from hil.matrix.runner import ControllerRun, IdealTask, RunTask, run_controller, run_ideal
from hil.matrix.spec import load_matrix
from hil.offline import make_controller, simulate
from hil.tick_log import TickLog
from tests.test_cli_sim import _wsp

# A smoke-matrix case where the adhesion drops under a loaded wagon at 25 km/h: the WSP
# has to act (hil/matrix/matrices/smoke.toml).
DROP_CASE = "4358024e60f8"


def _case(case_id: str):
    spec = load_matrix("smoke")
    case = next(c for c in spec.all_cases() if c.id == case_id)
    return spec, case


def test_a_matrix_case_as_a_sim_scenario_gives_the_matrix_runs_figures(tmp_path) -> None:
    spec, case = _case(DROP_CASE)
    assert case.adhesion.startswith("drop@")
    ideal = run_ideal(IdealTask(case, spec.name))
    row = run_controller(
        RunTask(case, spec.name, ControllerRun("adaptive"), ideal.stopping_distance_m)
    ).metrics
    out = tmp_path / "m.json"
    res = _wsp(
        "sim", "--scenario", f"smoke:{DROP_CASE}", "--controller", "adaptive",
        "--json", str(out),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    m = json.loads(out.read_text())
    assert m["scenario"] == f"smoke:{DROP_CASE}"  # as results.csv names it
    for key in ("stopping_distance_m", "adhesion_utilisation", "valve_cycles", "air_consumed_nl"):
        assert m[key] == row[key], key
    assert sum(m["valve_cycles"]) > 0  # the case makes the WSP act


def test_case_scenario_names_a_bad_reference() -> None:
    with pytest.raises(MatrixError, match="MATRIX:CASE"):
        case_scenario("smoke:")
    with pytest.raises(MatrixError, match="'000000000000' is not a case of matrix"):
        case_scenario("smoke:000000000000")
    with pytest.raises(MatrixError, match="no such matrix file"):
        case_scenario("no-such-matrix:abc")
    assert case_scenario(f"smoke:{DROP_CASE}") == build_case(_case(DROP_CASE)[1], "smoke")


def test_the_cli_rejects_ticks_without_a_core_and_unknown_cases(tmp_path) -> None:
    res = _wsp(
        "sim", "--scenario", f"smoke:{DROP_CASE}", "--controller", "off",
        "--ticks", str(tmp_path / "t.csv"),
    )  # fmt: skip
    assert res.returncode == 2
    assert "--ticks" in res.stderr and "paper or adaptive" in res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "t.csv").exists()
    res = _wsp("sim", "--scenario", "smoke:000000000000")
    assert res.returncode == 2
    assert "not a case of matrix" in res.stderr and "--list-cases" in res.stderr
    assert "Traceback" not in res.stderr


def _logged_run(controller: str):
    sc, params = case_scenario(f"smoke:{DROP_CASE}")
    log = TickLog(make_controller(controller, sc))  # type: ignore[arg-type]
    res, _ = simulate(sc, params, controller, instance=log)
    return sc, res, log


def test_the_tick_log_has_every_tick_and_the_plants_truth_at_it() -> None:
    sc, res, log = _logged_run("adaptive")
    rows = log.rows
    assert len(rows) == res.ticks
    t = res.series.t
    for r in rows[::7]:
        i = int(abs(t - r["t_s"]).argmin())
        assert abs(t[i] - r["t_s"]) < 1e-9
        for b in range(3):
            assert r[f"cylinder_bar_g_{b + 1}"] == pytest.approx(res.series.p_cyl[i, b], abs=1e-4)
        assert r["v_mps"] == pytest.approx(res.series.v[i], abs=1e-4)
    # Before the brake the wagon coasts: no wheel creeps, every bogie fills.
    before = [r for r in rows if r["t_s"] < sc.brake.start_s]
    assert before
    for r in before:
        assert all(abs(r[f"true_creep_pct_{j}"]) < 0.05 for j in range(1, 7))
        assert all(r[f"state_{b}"] == "FILL" for b in (1, 2, 3))


def test_adhesion_use_is_the_force_over_the_curves_peak() -> None:
    """No creep-force curve gives more than its peak: the use never exceeds 1; a
    coasting wagon brakes with nothing; a WSP on low rail drives its bogies near the
    peak at some tick."""
    sc, _, log = _logged_run("adaptive")
    uses = [r[f"adhesion_use_{b}"] for r in log.rows for b in (1, 2, 3)]
    assert max(uses) <= 1.0 + 1e-3
    assert max(uses) > 0.9
    for r in log.rows:
        if r["t_s"] < sc.brake.start_s:
            assert all(abs(r[f"adhesion_use_{b}"]) < 0.01 for b in (1, 2, 3))


def test_the_adaptive_estimate_falls_on_release_and_stays_on_hold() -> None:
    _, _, log = _logged_run("adaptive")
    rows = log.rows
    released = held = 0
    for prev, r in zip(rows, rows[1:], strict=False):
        for b in (1, 2, 3):
            p0, p1 = prev[f"p_est_bar_g_{b}"], r[f"p_est_bar_g_{b}"]
            if r[f"state_{b}"] == "RELEASE" and p0 > 0:
                assert p1 < p0
                released += 1
            elif r[f"state_{b}"] == "HOLD":
                assert p1 == p0
                held += 1
    assert released > 0 and held > 0


def test_the_csv_has_the_logics_columns(tmp_path) -> None:
    for controller, has_model in (("paper", False), ("adaptive", True)):
        _, _, log = _logged_run(controller)
        path = tmp_path / controller / "ticks.csv"
        log.write_csv(path)
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            rows = list(reader)
        assert len(rows) == len(log.rows)
        assert ("p_est_bar_g_1" in header) is has_model
        assert {
            "v_est_mps",
            "state_3",
            "cylinder_bar_g_2",
            "adhesion_use_1",
            "aux_bar_g_2",
            "faults",
        } <= set(header)
        assert any("RELEASE" in (r["state_1"], r["state_2"], r["state_3"]) for r in rows)


def test_the_calibration_file_picks_the_logic_and_its_columns(tmp_path) -> None:
    """`--calibration paper.toml` under `--controller adaptive` runs the paper's logic:
    the paper's figures, and a tick log without the pressure model's columns."""
    common = ("sim", "--scenario", f"smoke:{DROP_CASE}")
    paper = _wsp(*common, "--controller", "paper", "--json", str(tmp_path / "p.json"))
    assert paper.returncode == 0, paper.stderr
    res = _wsp(
        *common, "--controller", "adaptive",
        "--calibration", "firmware/calibration/paper.toml",
        "--json", str(tmp_path / "a.json"), "--ticks", str(tmp_path / "a.csv"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    p = json.loads((tmp_path / "p.json").read_text())
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["stopping_distance_m"] == p["stopping_distance_m"]
    assert a["valve_cycles"] == p["valve_cycles"]
    with open(tmp_path / "a.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert "p_est_bar_g_1" not in header and "state_1" in header
    bad = _wsp(*common, "--calibration", str(tmp_path / "none.toml"))
    assert bad.returncode == 2 and "none.toml" in bad.stderr
    assert "Traceback" not in bad.stderr
    off = _wsp(*common, "--controller", "off", "--calibration", "firmware/calibration/paper.toml")
    assert off.returncode == 2 and "--calibration" in off.stderr
