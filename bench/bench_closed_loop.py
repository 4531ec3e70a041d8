"""Closed-loop simulation speed of `wsp sim --controller paper`, per scenario.

Usage: .venv/bin/python bench/bench_closed_loop.py [scenario ...]   (default: all)

For each scenario, median of 3 runs of:
- `wsp sim`: hil.offline.simulate(scenario, params, "paper"), i.e. the ideal reference
  run plus the paper run, what the command does besides printing; the figure is the
  paper run's simulated seconds per wall second of the whole call;
- `paper run`: hil.offline.run with PaperController alone;
- the controller's share of the paper run: time inside firmware.core.step (the core,
  debug off, as `wsp sim` runs it), and inside PaperController.tick (core + board
  adapter + copying the readings), measured in separate timed runs (the timer wraps
  each call, about 0.2 us per call, a few hundred calls per run).
Times are wall-clock (perf_counter): a busy machine lowers the figures.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import firmware.core  # noqa: E402
from hil.offline import run, simulate  # noqa: E402
from hil.paper_controller import PaperController  # noqa: E402
from plant_sim.params import load_params  # noqa: E402
from plant_sim.scenario import list_scenarios, load_scenario  # noqa: E402

REPS = 3


def _timed(fn: Callable[..., Any], acc: list[float]) -> Callable[..., Any]:
    def wrapper(*args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            acc[0] += time.perf_counter() - t0

    return wrapper


def bench(name: str) -> dict[str, float]:
    sc = load_scenario(name)
    params = load_params(sc.wagon)
    sim_walls, run_walls, core_share, ctl_share, core_us = [], [], [], [], []
    sim_s = 0.0
    for _ in range(REPS):
        t0 = time.perf_counter()
        res, _ = simulate(sc, params, "paper")
        sim_walls.append(time.perf_counter() - t0)
        sim_s = res.plant.t
    for _ in range(REPS):
        pc = PaperController.from_scenario(sc)
        t0 = time.perf_counter()
        run(params, sc, pc)
        run_walls.append(time.perf_counter() - t0)
    step = firmware.core.step
    tick = PaperController.tick
    for _ in range(REPS):
        core_acc, ctl_acc = [0.0], [0.0]
        firmware.core.step = _timed(step, core_acc)  # type: ignore[assignment]
        PaperController.tick = _timed(tick, ctl_acc)  # type: ignore[method-assign]
        try:
            pc = PaperController.from_scenario(sc)
            t0 = time.perf_counter()
            res = run(params, sc, pc)
            wall = time.perf_counter() - t0
        finally:
            firmware.core.step = step
            PaperController.tick = tick  # type: ignore[method-assign]
        core_share.append(core_acc[0] / wall)
        ctl_share.append(ctl_acc[0] / wall)
        core_us.append(core_acc[0] / res.ticks * 1e6)
    return {
        "sim_s": sim_s,
        "wsp_sim_wall_s": statistics.median(sim_walls),
        "paper_run_wall_s": statistics.median(run_walls),
        "core_share": statistics.median(core_share),
        "controller_share": statistics.median(ctl_share),
        "core_us_per_tick": statistics.median(core_us),
    }


def main(names: list[str]) -> int:
    names = names or list_scenarios()
    print(f"closed loop, controller paper, median of {REPS} (Python {sys.version.split()[0]})")
    head = (
        f"{'scenario':<28}{'sim s':>7}{'wsp sim':>10}{'paper run':>11}"
        f"{'core':>7}{'ctl':>7}{'core/tick':>11}"
    )
    print(head)
    print(f"{'':<28}{'':>7}{'sim s/s':>10}{'sim s/s':>11}{'share':>7}{'share':>7}{'us':>11}")
    for name in names:
        r = bench(name)
        print(
            f"{name:<28}{r['sim_s']:>7.1f}{r['sim_s'] / r['wsp_sim_wall_s']:>10.0f}"
            f"{r['sim_s'] / r['paper_run_wall_s']:>11.0f}{100 * r['core_share']:>6.1f}%"
            f"{100 * r['controller_share']:>6.1f}%{r['core_us_per_tick']:>11.1f}"
        )
    print("wsp sim = ideal reference + paper run; share = of the paper run's wall time;")
    print("ctl = PaperController.tick (core + board adapter); core/tick = core time per tick")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
