"""`wsp matrix` on the smoke matrix: the same results on a process pool and on a
local Dask cluster (loopback only), resume after an interruption, the summary
recomputed from results.csv here, the figures, and the reproduce command."""

from __future__ import annotations

import csv
import io
import json
import statistics
from pathlib import Path
from typing import Any

import pytest

from hil.cli import main as wsp_main
from hil.matrix.build import build_case
from hil.matrix.controllers import parse_controllers
from hil.matrix.executors import DaskExecutor, PoolExecutor, local_cluster
from hil.matrix.programme import ProgrammeResult, run_programme
from hil.matrix.progress import Progress
from hil.matrix.results import COLUMNS, read_results
from hil.matrix.spec import SampleSpec, load_matrix
from hil.offline import simulate

CONTROLLERS = "off,paper,ideal"
SPEC = load_matrix("smoke")


def _key(row: dict[str, Any]) -> tuple[str, str, str]:
    return (row["case"], row["controller"], row["calibration"])


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory) -> tuple[Path, ProgrammeResult]:
    out = tmp_path_factory.mktemp("pool")
    result = run_programme(
        SPEC,
        SPEC.cases(),
        parse_controllers(CONTROLLERS),
        out,
        lambda: PoolExecutor(2),
        identity={"matrix": "smoke", "sample": None},
    )
    return out, result


def test_every_case_and_controller_has_one_row(pool_run) -> None:
    out, result = pool_run
    rows = _csv_rows(out / "results.csv")
    cases = SPEC.cases()
    assert len(rows) == 3 * len(cases)
    assert sorted(_key(r) for r in rows) == sorted(
        (c.id, ctl, "") for c in cases for ctl in ("off", "paper", "ideal")
    )
    assert list(rows[0]) == list(COLUMNS)
    # the ideal reference is one run per case: every controller's row carries it
    by_case: dict[str, set[str]] = {}
    for r in rows:
        by_case.setdefault(r["case"], set()).add(r["ideal_stopping_distance_m"])
    assert all(len(v) == 1 for v in by_case.values())
    for r in rows:
        if r["controller"] == "ideal":
            assert r["stopping_distance_m"] == r["ideal_stopping_distance_m"]


def test_rows_are_the_runs_of_wsp_sim(pool_run) -> None:
    """Every key of `wsp sim --json` is a column, with the value `wsp sim` gives."""
    out, result = pool_run
    case = next(c for c in SPEC.cases() if c.radius_spread_pct != "0")
    sc, params = build_case(case, "smoke")
    _, metrics = simulate(sc, params, "paper")
    assert set(metrics) <= set(COLUMNS)
    row = next(r for r in result.rows if _key(r) == (case.id, "paper", ""))
    for key, value in metrics.items():
        assert row[key] == value, key


def test_dask_cluster_gives_the_pool_results_run_for_run(pool_run, tmp_path: Path) -> None:
    _, pool = pool_run
    with local_cluster(2) as address:
        assert address.startswith("tcp://127.0.0.1:")
        dask = run_programme(
            SPEC,
            SPEC.cases(),
            parse_controllers(CONTROLLERS),
            tmp_path,
            lambda: DaskExecutor(address),
            figures=False,
        )
    assert dask.runs_done_now == len(pool.rows)
    assert sorted(dask.rows, key=_key) == sorted(pool.rows, key=_key)


def test_one_worker_gives_the_same_results(pool_run, tmp_path: Path) -> None:
    _, pool = pool_run
    cases = SPEC.cases(SampleSpec(2, seed=5))
    one = run_programme(
        SPEC, cases, parse_controllers(CONTROLLERS), tmp_path, lambda: PoolExecutor(1)
    )
    want = {_key(r): r for r in pool.rows}
    assert len(one.rows) == 6
    for r in one.rows:
        assert r == want[_key(r)]


def test_resume_after_an_interruption(pool_run, tmp_path: Path) -> None:
    _, pool = pool_run
    cases = SPEC.cases(SampleSpec(3, seed=11))
    controllers = parse_controllers(CONTROLLERS)
    seen: list[str] = []

    def interrupt(rec) -> None:
        seen.append(rec.case_id)
        if len(seen) == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_programme(
            SPEC, cases, controllers, tmp_path, lambda: PoolExecutor(2), on_record=interrupt
        )
    text = (tmp_path / "results.csv").read_text()
    assert len(_csv_rows(tmp_path / "results.csv")) == 4  # nothing lost
    # a row torn by a kill mid-write is dropped on resume
    (tmp_path / "results.csv").write_text(text + text.splitlines()[-1][:40])
    # without --resume the folder is refused
    with pytest.raises(ValueError, match="--resume"):
        run_programme(SPEC, cases, controllers, tmp_path, lambda: PoolExecutor(2))
    again = run_programme(SPEC, cases, controllers, tmp_path, lambda: PoolExecutor(2), resume=True)
    assert again.runs_done_now == 9 - 4
    rows = _csv_rows(tmp_path / "results.csv")
    assert len(rows) == 9 and len({_key(r) for r in rows}) == 9
    want = {_key(r): r for r in pool.rows}
    for r in again.rows:
        assert r == want[_key(r)]

    # nothing left: a second resume runs nothing and starts no executor
    def no_executor():
        raise AssertionError("an executor was started with nothing to run")

    assert (
        run_programme(SPEC, cases, controllers, tmp_path, no_executor, resume=True).runs_done_now
        == 0
    )


def _num(text: str) -> float | None:
    return None if text == "" else float(text)


def test_summary_recomputed_from_results_csv(pool_run) -> None:
    out, _ = pool_run
    summary = json.loads((out / "summary.json").read_text())
    rows = _csv_rows(out / "results.csv")
    off = {r["case"]: r for r in rows if r["controller"] == "off"}
    assert summary["cases"] == len(off) and summary["runs"] == len(rows)
    derived: dict[str, dict[str, list[tuple[float, dict[str, str]]]]] = {}
    for ctl in ("off", "paper", "ideal"):
        mine = [r for r in rows if r["controller"] == ctl]
        got = summary["controllers"][ctl]
        assert got["runs"] == len(mine)
        assert got["runs_not_stopped"] == sum(r["stopped"] != "true" for r in mine)
        assert got["runs_locked"] == sum(float(r["locked_time_s"]) > 0 for r in mine)
        ratio = [
            (float(r["stopping_distance_m"]) / float(off[r["case"]]["stopping_distance_m"]), r)
            for r in mine
        ]
        air = [
            (float(r["air_consumed_nl"]) - float(off[r["case"]]["air_consumed_nl"]), r)
            for r in mine
        ]
        util = [(float(r["adhesion_utilisation"]), r) for r in mine]
        aux = [(float(r["min_aux_reservoir_bar"]), r) for r in mine]
        derived[ctl] = {"ratio": ratio, "air": air, "util": util, "aux": aux}
        assert got["worst_distance_ratio_to_off"] == pytest.approx(max(x for x, _ in ratio))
        assert got["utilisation_min"] == pytest.approx(min(x for x, _ in util))
        assert got["utilisation_median"] == pytest.approx(statistics.median(x for x, _ in util))
        assert got["air_above_off_nl_median"] == pytest.approx(statistics.median(x for x, _ in air))
        assert got["air_above_off_nl_max"] == pytest.approx(max(x for x, _ in air))
        assert got["min_aux_reservoir_bar"] == pytest.approx(min(x for x, _ in aux))
    assert summary["controllers"]["off"]["worst_distance_ratio_to_off"] == 1.0
    assert summary["controllers"]["ideal"]["utilisation_min"] == 1.0

    # the ten worst runs by each criterion (ideal is the reference, never listed;
    # WSP-off not in the criteria measured against itself)
    def ranked(name: str, ctls: tuple[str, ...], reverse: bool) -> list[tuple[str, str]]:
        pts = [(x, r) for c in ctls for x, r in derived[c][name]]
        pts.sort(key=lambda p: ((-p[0] if reverse else p[0]), p[1]["case"], p[1]["controller"]))
        return [(r["case"], r["controller"]) for _, r in pts[:10]]

    def listed(key: str) -> list[tuple[str, str]]:
        return [(w["case"], w["controller"]) for w in summary["worst"][key]]

    assert listed("distance_ratio_to_off") == ranked("ratio", ("paper",), True)
    assert listed("air_above_off_nl") == ranked("air", ("paper",), True)
    assert listed("adhesion_utilisation") == ranked("util", ("off", "paper"), False)
    assert listed("min_aux_reservoir_bar") == ranked("aux", ("off", "paper"), False)
    locked = sorted(
        (r for r in rows if r["controller"] != "ideal" and float(r["locked_time_s"]) > 0),
        key=lambda r: (-float(r["locked_time_s"]), r["case"], r["controller"]),
    )
    assert listed("locked_time_s") == [(r["case"], r["controller"]) for r in locked[:10]]
    for w in summary["worst"]["locked_time_s"]:
        assert w["command"] == (
            f"wsp matrix --matrix smoke --case {w['case']} --controller {w['controller']} "
            f"--out out/case-{w['case']}"
        )
    md = (out / "summary.md").read_text()
    assert "| runs with locked time |" in md and md.count("## Worst runs") == 5


def test_figures_are_png(pool_run) -> None:
    out, _ = pool_run
    for name in (
        "utilisation_speed_adhesion.png",
        "distance_ratio_to_off.png",
        "air_vs_utilisation.png",
    ):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name


def test_reproduce_command_runs_the_case_alone(pool_run, tmp_path: Path, capsys) -> None:
    _, pool = pool_run
    worst = pool.summary["worst"]["distance_ratio_to_off"][0]
    argv = worst["command"].split()[1:]
    argv[argv.index("--out") + 1] = str(tmp_path / "case")
    assert wsp_main([*argv, "--workers", "1", "--no-figures"]) == 0
    rows = _csv_rows(tmp_path / "case" / "results.csv")
    assert len(rows) == 1
    want = next(r for r in pool.rows if _key(r) == (worst["case"], worst["controller"], ""))
    got = next(r for r in pool.rows if _key(r) == _key(rows[0]))
    assert got == want
    assert rows[0]["stopping_distance_m"] == repr(want["stopping_distance_m"])
    assert "1 runs in" in capsys.readouterr().out


def test_progress_lines_without_a_terminal() -> None:
    stream = io.StringIO()
    p = Progress(4, "smoke", stream, every_s=0.0)
    for _ in range(4):
        p.update()
    p.close()
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("smoke: 1/4 runs, ") and "left" in lines[0]
    assert lines[-1].startswith("smoke: 4/4 runs, ") and "left" not in lines[-1]


def test_ctrl_c_stops_the_command_cleanly_and_resume_finishes(pool_run, tmp_path: Path) -> None:
    """SIGINT to `wsp matrix`: exit 130, one line, no traceback, no process left;
    the rows written stay, and --resume completes the selection."""
    import signal
    import subprocess
    import sys
    import time

    import psutil

    out = tmp_path / "run"
    # The whole smoke matrix: after its second row, far more runs are left than the
    # 50 ms poll below takes, so the signal always finds the command still running.
    argv = ["matrix", "--matrix", "smoke", "--out", str(out), "--controller", CONTROLLERS]
    n_runs = 3 * len(SPEC.cases())
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", *argv, "--workers", "2", "--no-figures"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    children: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            children = psutil.Process(proc.pid).children(recursive=True) or children
            csv_path = out / "results.csv"
            if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the matrix finished before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "interrupted"
    assert children  # the pool's processes were seen, and are gone
    _, alive = psutil.wait_procs(children, timeout=30)
    assert not alive
    rows_before = _csv_rows(out / "results.csv")
    assert 2 <= len(rows_before) < n_runs
    assert wsp_main([*argv, "--workers", "2", "--no-figures", "--resume"]) == 0
    rows = _csv_rows(out / "results.csv")
    assert rows[: len(rows_before)] == rows_before and len(rows) == n_runs
    want = {_key(r): r for r in pool_run[1].rows}
    for r in read_results(out / "results.csv"):
        assert r == want[_key(r)]
