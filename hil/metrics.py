"""The figures every run reports, computed from its Series alone."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from can_dbc import N_WHEELSETS
from hil.series import Series

LOCK_SPEED_MPS = 1.0  # a lock counts only while the vehicle is above this speed
LOCK_RATIO = 0.10  # a wheelset is locked when its peripheral speed < 10 % of v


def _finite_or_none(x: float) -> float | None:
    return None if (x is None or not math.isfinite(x)) else float(x)


METRIC_KEYS = (
    "stopped",
    "stopping_distance_m",
    "stopping_time_s",
    "ideal_stopping_distance_m",
    "adhesion_utilisation",
    "locked_time_s",
    "first_lock_s",
    "max_creep",
    "valve_cycles",
    "time_out_of_fill_s",
    "air_consumed_nl",
    "min_aux_reservoir_bar",
    "max_cylinder_bar",
)
"""The keys of `compute_metrics`, in order (the columns of a matrix's results.csv)."""


def compute_metrics(s: Series, ideal_stopping_distance_m: float) -> dict[str, Any]:
    """Stopping figures, lock figures, valve and air figures of one run.

    `locked_time_s`: time with v > 1 m/s during which some wheelset's peripheral
    speed is below 10 % of the vehicle's. `max_creep` per wheelset is the largest
    (v - omega R)/v while v > 1 m/s. `valve_cycles` counts, per bogie, commanded
    transitions out of fill. Times are from the brake command.
    """
    dt = float(np.median(np.diff(s.t))) if len(s.t) > 1 else 0.0
    moving = s.v > LOCK_SPEED_MPS
    after = s.t >= s.t_brake - 1e-9
    locked_any = (s.wheel_speed < LOCK_RATIO * s.v[:, None]).any(axis=1) & moving & after
    locked_time = float(locked_any.sum() * dt)
    first_lock = float(s.t[locked_any][0] - s.t_brake) if locked_any.any() else None
    with np.errstate(divide="ignore", invalid="ignore"):
        creep = np.where(moving[:, None], (s.v[:, None] - s.wheel_speed) / s.v[:, None], 0.0)
    max_creep = [round(float(c), 6) for c in creep.max(axis=0)] if len(s.t) else [0.0] * N_WHEELSETS
    mode_fill = (s.no_cmd == 0) & (s.nc_cmd == 0)
    leaving_fill = mode_fill[:-1] & ~mode_fill[1:]
    valve_cycles = [int(n) for n in leaving_fill.sum(axis=0)]
    first_not_fill = ~mode_fill[0]
    valve_cycles = [c + int(f) for c, f in zip(valve_cycles, first_not_fill, strict=True)]
    out_of_fill_s = [round(float(n * dt), 3) for n in (~mode_fill).sum(axis=0)]
    dist = s.stopping_distance_m
    stop_time = s.t_stop - s.t_brake if s.stopped else math.nan
    util = ideal_stopping_distance_m / dist if s.stopped and dist > 0 else None
    return {
        "stopped": bool(s.stopped),
        "stopping_distance_m": _finite_or_none(round(dist, 3)) if s.stopped else None,
        "stopping_time_s": _finite_or_none(round(stop_time, 3)),
        "ideal_stopping_distance_m": _finite_or_none(round(ideal_stopping_distance_m, 3)),
        "adhesion_utilisation": None if util is None else round(util, 4),
        "locked_time_s": round(locked_time, 3),
        "first_lock_s": None if first_lock is None else round(first_lock, 3),
        "max_creep": max_creep,
        "valve_cycles": valve_cycles,
        "time_out_of_fill_s": out_of_fill_s,
        "air_consumed_nl": round(float(s.air_nl[-1]), 2) if len(s.t) else 0.0,
        "min_aux_reservoir_bar": round(float(s.p_aux.min()), 4) if len(s.t) else None,
        "max_cylinder_bar": [round(float(p), 4) for p in s.p_cyl.max(axis=0)],
    }


SUMMARY_KEYS = (
    ("stopping_distance_m", "stopping distance [m]"),
    ("ideal_stopping_distance_m", "ideal stopping distance [m]"),
    ("adhesion_utilisation", "adhesion utilisation [-]"),
    ("stopping_time_s", "stopping time [s]"),
    ("locked_time_s", "locked time [s]"),
    ("first_lock_s", "first lock [s]"),
    ("valve_cycles", "valve cycles per bogie"),
    ("air_consumed_nl", "air consumed [NL]"),
    ("min_aux_reservoir_bar", "min aux reservoir [bar g]"),
)
"""(metrics key, row label with its unit) of the summary table, in table order."""


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """The summary table of one or more runs' metrics, one column per run name.

    A figure a run lacks (or holds as None) shows as `-`; per-bogie lists as
    comma-separated values."""
    names = list(results)
    width = max(len(label) for _, label in SUMMARY_KEYS)
    lines = [" " * width + "".join(f"{n:>18}" for n in names)]
    for key, label in SUMMARY_KEYS:
        cells = []
        for n in names:
            v = results[n].get(key)
            text = (
                "-"
                if v is None
                else (",".join(str(x) for x in v) if isinstance(v, list) else str(v))
            )
            cells.append(f"{text:>18}")
        lines.append(f"{label:<{width}}" + "".join(cells))
    return "\n".join(lines)
