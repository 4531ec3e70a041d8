"""Matrix throughput: runs per second on the process pool and on a local Dask
cluster, with 1 and 2 workers each, in one run.

Usage: .venv/bin/python bench/bench_matrix.py [--matrix en15595-like] [--sample 12]
       [--repeats 3] [--controllers off,paper,ideal]

Each of `--repeats` rounds runs the matrix once on each of the four executors (pool
and Dask, 1 and 2 workers), in an order rotated from round to round, so that a change
of the machine's speed falls on all four alike; each executor is started and warmed
(every worker has imported the runner) before its timed run and closed after it
(hil.matrix.schedule.execute, the ideal reference first, then the controllers, as
`wsp matrix` does; no CSV is written). The figure is runs per wall second, median of
the rounds, and the scaling is the 2-worker figure over the 1-worker one. The Dask
cluster listens on loopback only. Wall-clock: another load on the machine lowers the
figures and the scaling (with other processes on both cores, 2 workers cannot get
2 cores): each repeat prints the 1-minute load average beside its time, and the CPU
time all processes of the executor used (psutil), which load does not change. CPU
seconds per run that stay the same from 1 to 2 workers mean no cost of parallelism;
the "CPU-bound scaling" is what two free cores would then give.

`--cpu-sample N`: instead, CPU seconds per run over N sampled cases run one after
another in this process, and the whole matrix's CPU time projected from them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import psutil  # noqa: E402  (a dependency of distributed)

from hil.matrix.controllers import parse_controllers  # noqa: E402
from hil.matrix.executors import DaskExecutor, Executor, PoolExecutor, local_cluster  # noqa: E402
from hil.matrix.schedule import execute, pending_runs  # noqa: E402
from hil.matrix.spec import SampleSpec, load_matrix  # noqa: E402


def _warm(_: object) -> int:
    import hil.matrix.runner  # noqa: F401

    time.sleep(0.2)  # long enough that every worker gets one
    return 0


class Figures(NamedTuple):
    runs_per_s: float  # wall clock
    cpu_s_per_run: float  # every process of the executor and this one, user + system
    cores: float  # CPU seconds per wall second the machine gave the executor


def _cpu_s() -> float:
    """CPU time so far of this process and every process below it (pool workers under
    the fork server, Dask nannies and workers; the local scheduler is a thread here)."""
    me = psutil.Process()
    total = 0.0
    for p in [me, *me.children(recursive=True)]:
        try:
            t = p.cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += t.user + t.system
    return total


class Setup(NamedTuple):
    label: str  # executor kind
    workers: int
    executor: Executor


@contextlib.contextmanager
def started(label: str, workers: int) -> Iterator[Setup]:
    """One executor, started and warmed (every worker has imported the runner), closed
    (its processes gone) on leaving."""
    with contextlib.ExitStack() as stack:
        if label == "process pool":
            ex: Executor = PoolExecutor(workers)
        else:
            ex = DaskExecutor(stack.enter_context(local_cluster(workers)))
        stack.callback(ex.close)
        for f in [ex.submit(_warm, None) for _ in range(2 * workers)]:
            f.result()
        yield Setup(label, workers, ex)


def run_once(setup: Setup, args: argparse.Namespace) -> tuple[float, float]:
    """The matrix's runs once on `setup`: (wall s, CPU s of every process)."""
    spec = load_matrix(args.matrix)
    cases = spec.cases(SampleSpec(args.sample, 0) if args.sample else None)
    todo = pending_runs(cases, parse_controllers(args.controllers), ())
    n_runs = sum(len(v) for v in todo.values())
    c0, t0 = _cpu_s(), time.perf_counter()
    done = execute(setup.executor, cases, todo, spec.name, lambda rec: None)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    if done != n_runs:
        raise SystemExit(f"error: {setup.executor.description} finished {done} of {n_runs} runs")
    print(
        f"  {setup.executor.description}: {n_runs} runs in {wall:.1f} s, {cpu:.1f} CPU s "
        f"({cpu / wall:.2f} cores; load average {os.getloadavg()[0]:.1f})",
        flush=True,
    )
    return wall, cpu


def measure_all(args: argparse.Namespace) -> dict[str, dict[int, Figures]]:
    """The repeats interleaved: each round runs the matrix once on each of the four
    executors, in an order rotated by one from the last round, so that a change of the
    machine's speed during the bench falls on all four alike. Only the executor being
    measured is alive (an idle Dask cluster's heartbeats take CPU from the busy one);
    starting and warming it is not timed."""
    spec = load_matrix(args.matrix)
    cases = spec.cases(SampleSpec(args.sample, 0) if args.sample else None)
    todo = pending_runs(cases, parse_controllers(args.controllers), ())
    n_runs = sum(len(v) for v in todo.values())
    kinds = [("process pool", 1), ("process pool", 2), ("Dask (local)", 1), ("Dask (local)", 2)]
    samples: dict[tuple[str, int], list[tuple[float, float]]] = {k: [] for k in kinds}
    for r in range(args.repeats):
        for i in range(len(kinds)):
            kind = kinds[(i + r) % len(kinds)]
            with started(*kind) as setup:
                samples[kind].append(run_once(setup, args))
    results: dict[str, dict[int, Figures]] = {"process pool": {}, "Dask (local)": {}}
    for (label, workers), got in samples.items():
        results[label][workers] = Figures(
            statistics.median(n_runs / w for w, _ in got),
            statistics.median(c / n_runs for _, c in got),
            statistics.median(c / w for w, c in got),
        )
    return results


def cpu_estimate(args: argparse.Namespace) -> None:
    """CPU seconds per run (process_time, in this process, one run after another) over
    a seeded sample of the matrix, and what the whole matrix then needs on 2 workers
    of an otherwise idle machine: the CPU time is what load on the machine does not
    change, the wall time is."""
    from hil.matrix.runner import ControllerRun, IdealTask, RunTask, run_controller, run_ideal

    spec = load_matrix(args.matrix)
    everything = spec.cases()
    cases = spec.cases(SampleSpec(args.cpu_sample, 1))
    names = [c.name for c in parse_controllers(args.controllers)]
    cpu = 0.0
    runs = 0
    for case in cases:
        c0 = time.process_time()
        ideal = run_ideal(IdealTask(case, spec.name))
        for name in names:
            if name != "ideal":
                run_controller(
                    RunTask(case, spec.name, ControllerRun(name), ideal.stopping_distance_m)
                )
        cpu += time.process_time() - c0
        runs += len(names)
    per_case = cpu / len(cases)
    total = per_case * len(everything)
    print(
        f"CPU: {cpu:.1f} s for {runs} runs of {len(cases)} sampled cases "
        f"({cpu / runs:.3f} s per run); the {len(everything)} cases of {args.matrix}: "
        f"{total:.0f} CPU s, {total / 2 / 60:.1f} min on 2 idle cores"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # 12 cases of the default matrix: runs of the lengths a real programme has (the
    # smoke matrix's short runs leave the last one alone on a worker for a larger
    # share of the time), three rounds in about two minutes
    p.add_argument("--matrix", default="en15595-like")
    p.add_argument("--sample", type=int, default=12, help="a sample of N cases (0: all)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--controllers", default="off,paper,ideal")
    p.add_argument(
        "--cpu-sample",
        type=int,
        default=0,
        help="instead: CPU time per run over N sampled cases, and the matrix's projection",
    )
    args = p.parse_args()
    if args.cpu_sample:
        cpu_estimate(args)
        return 0
    results = measure_all(args)
    print(f"\nmatrix {args.matrix}, controllers {args.controllers}, median of {args.repeats}")
    print(
        f"{'executor':<14}{'1 worker':>14}{'2 workers':>14}{'scaling':>9}"
        f"{'CPU s/run 1, 2':>17}{'cores got 1, 2':>16}{'CPU-bound scaling':>19}"
    )
    for name, r in results.items():
        one, two = r[1], r[2]
        print(
            f"{name:<14}{one.runs_per_s:>10.2f} r/s{two.runs_per_s:>10.2f} r/s"
            f"{two.runs_per_s / one.runs_per_s:>8.2f}x"
            f"{one.cpu_s_per_run:>10.3f}, {two.cpu_s_per_run:.3f}"
            f"{one.cores:>10.2f}, {two.cores:.2f}"
            f"{2.0 * one.cpu_s_per_run / two.cpu_s_per_run:>18.2f}x"
        )
    print(
        "scaling: 2-worker runs/s over 1-worker runs/s on this machine as loaded; CPU-bound\n"
        "scaling: 2 x (CPU s per run with 1 worker) / (with 2), what 2 free cores would give\n"
        "(less the wait for the last run)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
