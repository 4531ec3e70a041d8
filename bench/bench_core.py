"""Time the controller core's step (debug off) over realistic encoder readings.

Usage: .venv/bin/python bench/bench_core.py [n_steps] [repeats]

Both logics are timed, each from its calibration file: `paper` (paper.toml) and
`adaptive` (default.toml).  The wagon coasts for the first 20 s of the run (the
adaptive logic learns its factors there), then the braking cycles begin.

The readings come from a simple integer encoder model, computed once before any timing:
a wagon braking from 30 m/s at about 1 m/s^2 to 2 m/s, over and over, with wheelset 3
sliding (10 % slower) in every third second and wheelset 6 locked for a while each
cycle, so the core sees releases, fills, zero-pulse ticks and counter and clock wraps.
Only ``step`` sits between the two perf_counter_ns readings; the timer itself costs
about 0.1 us.

How the figures separate the code's cost from the machine's: one perf_counter sample
of one call also holds whatever the OS did meanwhile (a preemption, another process's
cache traffic), and on a shared machine those land on a few percent of the calls, which
is exactly where a p99 looks.  So the same run (the same readings from reset, hence the
same path through the code on every tick) is timed ``repeats`` times, and each tick's
cost is its minimum over the repeats: a disturbance would have to hit the same tick in
every repeat to stay in it.  The median and p99 over ticks of that minimum are the
code's own figures, and the target (p99 <= 50 us per logic) is judged on them.  The raw
figures (every call of every repeat) are printed beside them, with the machine's load
average, since they say what this machine gave at the time, not what the code costs.
What it cannot do: a tick whose cost varies from repeat to repeat for a reason in the
code (none does: the core has no cache, no allocation, no clock) would be reported at
its cheapest.
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from firmware.calibration import CALIBRATION_OF, Calibration, load_calibration  # noqa: E402
from firmware.core import CoreInputs, CoreOutputs, init, step  # noqa: E402

TARGET_P99_US = 50.0
N_WHEELSETS = 6


class Reading(NamedTuple):
    """One tick's encoder readings of the six wheelsets (CoreInputs' fields)."""

    pulse_count: list[int]
    edge_time_us: list[int]
    sample_time_us: list[int]
    valid: list[int]


class Figures(NamedTuple):
    """Median, p99 and max of a sample of step times, microseconds."""

    median_us: float
    p99_us: float
    max_us: float


def readings(cal: Calibration, n_steps: int) -> list[Reading]:
    """The run's readings, tick by tick (module doc)."""
    pitch = [2.0 * math.pi * r / cal.pulses_per_rev for r in cal.wheel_radius_m]
    dist = [0.0] * N_WHEELSETS  # m rolled by each wheelset
    clock0 = [(j * 377_113) & 0xFFFFF for j in range(N_WHEELSETS)]
    count0 = [(j * 911 + 4000) & 0xFFF for j in range(N_WHEELSETS)]
    edge = [0] * N_WHEELSETS  # the latest edge is held while a wheelset stands
    run: list[Reading] = []
    t_us = 0
    v = 30.0
    for k in range(n_steps):
        t_us += 100_000
        if k >= 200:  # 20 s of coasting first
            v -= 0.1
        if v < 2.0:
            v = 30.0
        sec = (k // 10) % 30
        counts = [0] * N_WHEELSETS
        samples = [0] * N_WHEELSETS
        for j in range(N_WHEELSETS):
            vj = v
            if j == 2 and sec % 3 == 0:
                vj = 0.9 * v
            if j == 5 and 10 <= sec < 13:
                vj = 0.0
            dist[j] += vj * 0.1
            pulses = int(dist[j] / pitch[j])
            sample = t_us - 2_000 - 97 * j
            if vj > 0.0:
                frac = dist[j] / pitch[j] - pulses
                edge[j] = (sample - int(frac * pitch[j] / vj * 1e6) + clock0[j]) & 0xFFFFF
            counts[j] = (pulses + count0[j]) & 0xFFF
            samples[j] = (sample + clock0[j]) & 0xFFFFF
        run.append(Reading(counts, list(edge), samples, [1] * N_WHEELSETS))
    return run


def time_run(cal: Calibration, run: list[Reading], times_ns: list[int]) -> int:
    """Step a core from init through ``run``, writing each call's ns into ``times_ns``;
    returns the ticks on which bogie 2 released (the run's path, the same every time)."""
    st = init(cal, debug=False)
    inp = CoreInputs()
    out = CoreOutputs()
    releases = 0
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for k, r in enumerate(run):
            inp.pulse_count[:] = r.pulse_count
            inp.edge_time_us[:] = r.edge_time_us
            inp.sample_time_us[:] = r.sample_time_us
            inp.valid[:] = r.valid
            t0 = clock()
            step(st, inp, out)
            t1 = clock()
            times_ns[k] = t1 - t0
            if out.bogie_state[1] == 3:
                releases += 1
    finally:
        gc.enable()
    return releases


def figures(times_ns: list[int]) -> Figures:
    """Median, p99 (nearest rank) and max of ``times_ns``, in us."""
    s = sorted(times_ns)
    n = len(s)
    return Figures(s[n // 2] / 1000.0, s[min(n - 1, (n * 99) // 100)] / 1000.0, s[-1] / 1000.0)


def bench(logic: str, n_steps: int, repeats: int) -> bool:
    """Time one logic (module doc); print its figures; True if its p99 met the target."""
    cal = load_calibration(CALIBRATION_OF[logic])
    run = readings(cal, n_steps)
    best = [0] * n_steps
    raw: list[int] = []
    paths = set()
    for rep in range(repeats):
        times = [0] * n_steps
        paths.add(time_run(cal, run, times))
        raw.extend(times)
        best = times if rep == 0 else [min(a, b) for a, b in zip(best, times, strict=True)]
    code = figures(best)
    machine = figures(raw)
    met = code.p99_us <= TARGET_P99_US
    print(
        f"{logic}: core step, {n_steps} ticks x {repeats} repeats "
        f"(debug off, Python {sys.version.split()[0]}):"
    )
    print(
        f"  per tick, min over repeats: median {code.median_us:.2f} us, "
        f"p99 {code.p99_us:.2f} us, max {code.max_us:.2f} us"
    )
    print(
        f"  raw, every call:            median {machine.median_us:.2f} us, "
        f"p99 {machine.p99_us:.2f} us, max {machine.max_us:.2f} us"
    )
    print(
        f"  target p99 (min over repeats) <= {TARGET_P99_US:.0f} us: {'met' if met else 'MISSED'}"
    )
    print(f"  (bogie 2 released on {sorted(paths)} ticks: one value = the same path each repeat)")
    return met


def main(n_steps: int = 30_000, repeats: int = 5) -> int:
    if n_steps < 1 or repeats < 1:
        print("error: n_steps and repeats must be at least 1", file=sys.stderr)
        return 2
    load = os.getloadavg()
    print(f"load average (1, 5, 15 min) at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    ok = True
    for logic in ("paper", "adaptive"):
        ok = bench(logic, n_steps, repeats) and ok
    return 0 if ok else 1


if __name__ == "__main__":
    args = sys.argv[1:]
    try:
        nums = [int(a) for a in args[:2]]
    except ValueError:
        print(
            "error: n_steps and repeats must be integers "
            "(usage: bench_core.py [n_steps] [repeats])",
            file=sys.stderr,
        )
        sys.exit(2)
    sys.exit(main(*nums))
