"""One matrix run into an output folder: the runs not yet in results.csv, then the
summary and the figures from results.csv.

`run.json` in the folder records which matrix, sample and cases it holds, so that
`--resume` continues the same selection (controllers may be added on resume).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from hil.matrix.cases import Case
from hil.matrix.errors import MatrixError
from hil.matrix.executors import Executor
from hil.matrix.progress import Progress
from hil.matrix.results import ResultsFile, key_of, read_results
from hil.matrix.runner import ControllerRun, RunRecord
from hil.matrix.schedule import execute, pending_runs, run_key
from hil.matrix.spec import MatrixSpec
from hil.matrix.summary import compute_summary, write_summary


@dataclass
class ProgrammeResult:
    rows: list[dict[str, Any]]  # the selection's rows of results.csv, parsed
    summary: dict[str, Any]
    written: list[Path]
    runs_done_now: int
    wall_s: float


def _check_run_file(out_dir: Path, identity: dict[str, Any], resume: bool) -> None:
    path = out_dir / "run.json"
    if resume and path.exists():
        before = json.loads(path.read_text())
        if before != identity:
            raise MatrixError(
                f"{path}: this folder holds {before}, not {identity}; --resume continues "
                "the same matrix, sample and cases: choose another --out"
            )
    out_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(identity, indent=2) + "\n")


def run_programme(
    spec: MatrixSpec,
    cases: Sequence[Case],
    controllers: Sequence[ControllerRun],
    out_dir: Path,
    make_executor: Callable[[], Executor],
    resume: bool = False,
    identity: dict[str, Any] | None = None,
    progress_stream: TextIO | None = None,
    on_record: Callable[[RunRecord], None] | None = None,
    figures: bool = True,
) -> ProgrammeResult:
    """Run what is missing, then summarise. `on_record` is called after each row is
    written (tests use it to interrupt a matrix)."""
    t0 = time.monotonic()
    results = ResultsFile(out_dir, resume)
    try:
        _check_run_file(out_dir, identity or {"matrix": spec.source}, resume)
        todo = pending_runs(cases, controllers, results.done)
        total = sum(len(v) for v in todo.values())
        done_now = 0
        if total:
            by_id = {c.id: c for c in cases}
            progress = Progress(total, spec.name, progress_stream)
            executor = make_executor()

            def record(rec: RunRecord) -> None:
                results.append(by_id[rec.case_id], rec)
                progress.update()
                if on_record is not None:
                    on_record(rec)

            try:
                done_now = execute(executor, cases, todo, spec.name, record)
            finally:
                executor.close()
                progress.close()
    finally:
        results.close()

    wanted = {run_key(c.id, ctl) for c in cases for ctl in controllers}
    rows = [r for r in read_results(results.path) if key_of(r) in wanted]
    summary = compute_summary(rows, spec.source)
    written = [results.path, *write_summary(summary, out_dir)]
    if figures and rows:
        from hil.matrix.figures import write_figures

        written += write_figures(rows, out_dir)
    return ProgrammeResult(rows, summary, written, done_now, time.monotonic() - t0)
