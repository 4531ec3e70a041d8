"""`wsp matrix`: the WSP test programme, a matrix of cases x controllers, on a local
process pool or a Dask cluster (hil.matrix)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.matrix.cases import Case
from hil.matrix.controllers import parse_controllers
from hil.matrix.errors import MatrixError
from hil.matrix.executors import Executor, make_executor
from hil.matrix.programme import ProgrammeResult, run_programme
from hil.matrix.runner import ControllerRun
from hil.matrix.spec import MatrixSpec, SampleSpec, list_matrices, load_matrix
from hil.matrix.summary import format_markdown


def add_selection_arguments(p: argparse.ArgumentParser) -> None:
    """The options `wsp matrix` and `wsp sweep` share: matrix, selection, executor."""
    p.add_argument(
        "--matrix",
        required=True,
        help=f"shipped matrix ({', '.join(list_matrices())}) or path",
    )
    p.add_argument("--out", type=Path, help="output folder (results.csv, summary); required")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, help="local worker processes (default: CPU count)")
    ex.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--sample", type=int, help="a seeded random sample of N cases (0: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default 0)")
    p.add_argument("--case", help="run only these case ids (comma-separated)")
    p.add_argument("--resume", action="store_true", help="continue results.csv in --out")


def select_cases(args: argparse.Namespace) -> tuple[MatrixSpec, list[Case], dict[str, Any]]:
    """The matrix, the cases to run, and the identity of the selection (run.json)."""
    spec = load_matrix(args.matrix)
    if args.sample is not None and args.sample < 0:
        raise MatrixError(f"--sample must be >= 0, got {args.sample}")
    identity: dict[str, Any] = {"matrix": spec.source}
    if args.case:
        wanted = [c.strip() for c in args.case.split(",") if c.strip()]
        by_id = {c.id: c for c in spec.all_cases()}
        missing = [c for c in wanted if c not in by_id]
        if missing:
            raise MatrixError(
                f"--case: {', '.join(missing)} not a case of {spec.source} "
                "(ids are in results.csv's case column)"
            )
        identity["case"] = sorted(set(wanted))
        return spec, [by_id[c] for c in identity["case"]], identity
    sample = SampleSpec(args.sample, args.seed) if args.sample is not None else None
    cases = spec.cases(sample)
    chosen = sample or spec.sample
    identity["sample"] = None if chosen is None else [chosen.cases, chosen.seed]
    return spec, cases, identity


def executor_factory(args: argparse.Namespace) -> Callable[[], Executor]:
    """The executor the options ask for, started only when there is something to run."""
    if args.workers is not None and args.workers < 1:
        raise MatrixError(f"--workers must be >= 1, got {args.workers}")
    return lambda: make_executor(args.workers, args.dask)


def run_selection(
    args: argparse.Namespace,
    spec: MatrixSpec,
    cases: list[Case],
    controllers: list[ControllerRun],
    identity: dict[str, Any],
    figures: bool,
) -> ProgrammeResult:
    """The runs of ``controllers`` on ``cases`` into ``--out``, on the executor the
    arguments name, resumed if ``--resume``; progress on standard error."""
    if args.out is None:
        raise MatrixError("--out: missing; give the output folder")
    return run_programme(
        spec,
        cases,
        controllers,
        args.out,
        executor_factory(args),
        resume=args.resume,
        identity=identity,
        progress_stream=sys.stderr,
        figures=figures,
    )


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("matrix", help="run a scenario matrix on every controller")
    add_selection_arguments(p)
    p.add_argument(
        "--controller",
        default="off,paper,adaptive,ideal",
        help="comma-separated controllers (off, paper, adaptive, ideal, oracle), each NAME "
        "or, for paper and adaptive, NAME:CALIBRATION_FILE (default off,paper,adaptive,ideal)",
    )
    p.add_argument("--list-cases", action="store_true", help="print the cases and stop")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)


def report(result: ProgrammeResult) -> None:
    text = format_markdown(result.summary)
    print(text.split("\n## Worst runs", 1)[0].rstrip())
    for path in result.written:
        print(f"wrote {path}")
    print(f"{result.runs_done_now} runs in {result.wall_s:.1f} s")


def main(args: argparse.Namespace) -> int:
    spec, cases, identity = select_cases(args)
    if args.list_cases:
        for c in cases:
            print(f"{c.id}  {c.describe()}")
        return 0
    controllers = parse_controllers(args.controller)
    result = run_selection(args, spec, cases, controllers, identity, not args.no_figures)
    report(result)
    return 0
