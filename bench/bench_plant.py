"""How fast the plant simulates: simulated seconds per wall-clock second.

Usage: .venv/bin/python bench/bench_plant.py [scenario] [repeats]

Times paper-degraded-loaded (by default) with the controller off, two ways:
- the bare plant: Plant(...) then `step()` until done, nothing else;
- the full in-process run, hil.offline.run, with its tick loop and recording.
Each is the median over `repeats` runs (5 by default) on one core. Then a cProfile
breakdown of one full run shows where the time goes. Target: >= 200x real time.
"""

from __future__ import annotations

import cProfile
import gc
import io
import pstats
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.offline import run  # noqa: E402
from plant_sim.params import load_params  # noqa: E402
from plant_sim.plant import Plant  # noqa: E402
from plant_sim.scenario import load_scenario  # noqa: E402

TARGET_X = 200.0


def _bare(params, sc) -> float:  # type: ignore[no-untyped-def]
    plant = Plant(params, sc)
    while not plant.done:
        plant.step()
    return plant.t


def _full(params, sc) -> float:  # type: ignore[no-untyped-def]
    return run(params, sc, None).plant.t


def _time(fn: Callable[[], float], repeats: int) -> tuple[float, float, list[float]]:
    """Median wall time and the simulated time of one run; all wall times."""
    walls = []
    sim_t = 0.0
    for _ in range(repeats):
        gc.collect()
        gc.disable()
        try:
            t0 = time.perf_counter()
            sim_t = fn()
            walls.append(time.perf_counter() - t0)
        finally:
            gc.enable()
    return statistics.median(walls), sim_t, walls


def main(scenario: str = "paper-degraded-loaded", repeats: int = 5) -> int:
    sc = load_scenario(scenario)
    params = load_params(sc.wagon)
    print(f"scenario {sc.name}, controller off, step {sc.run.time_step_s} s, {repeats} repeats")
    ok = True
    for label, fn in (
        ("bare Plant.step loop", lambda: _bare(params, sc)),
        ("hil.offline.run (recording)", lambda: _full(params, sc)),
    ):
        wall, sim_t, walls = _time(fn, repeats)
        speed = sim_t / wall
        steps = sim_t / sc.run.time_step_s
        best = sim_t / min(walls)
        print(
            f"  {label:<28} {sim_t:6.2f} s simulated in {wall:.3f} s (median): "
            f"{speed:6.1f}x real time (best {best:.1f}x), {wall / steps * 1e6:.1f} us/step"
            f"  [{'ok' if speed >= TARGET_X else 'below target'}]"
        )
        ok &= speed >= TARGET_X
    print(f"target >= {TARGET_X:.0f}x real time (median, both): {'met' if ok else 'NOT met'}")

    prof = cProfile.Profile()
    prof.enable()
    res = run(params, sc, None)
    prof.disable()
    plant = res.plant
    print(
        f"\nprofile of one hil.offline.run ({plant.n} steps, "
        f"{plant.newton_iterations / max(1, plant.n * 6):.2f} Newton iterations per wheelset-step;"
        " cProfile slows it down):"
    )
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(12)
    lines = buf.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if "ncalls" in line)
    print("\n".join(line for line in lines[start:] if line.strip()))
    return 0 if ok else 1


if __name__ == "__main__":
    args = sys.argv[1:]
    sys.exit(
        main(args[0] if args else "paper-degraded-loaded", int(args[1]) if len(args) > 1 else 5)
    )
