"""A run's recorded plant truth, sampled every record period, as numpy columns.

The in-process runner fills it from the plant; `wsp hil` and `wsp report` fill it
from decoded truth frames. Metrics and plots read only this, so a run gives the
same figures whichever way it was made (to the resolution of the CAN scaling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from can_dbc import N_BOGIES, N_WHEELSETS

N_AUX_RESERVOIRS = 2  # the plant's auxiliary reservoirs (plant_sim.plant.Plant.p_aux_g)
COLUMNS: tuple[tuple[str, int | None], ...] = (
    ("t", None),
    ("v", None),
    ("x", None),
    ("accel", None),
    ("wheel_speed", N_WHEELSETS),
    ("p_cyl", N_BOGIES),
    ("p_wv", N_BOGIES),
    ("p_aux", N_AUX_RESERVOIRS),
    ("mbp", None),
    ("no_cmd", N_BOGIES),
    ("nc_cmd", N_BOGIES),
    ("air_nl", None),
)
"""A row's fields in order, as SeriesBuilder.append writes them: (name, number of
columns, None for a single value)."""
N_COLUMNS = sum(1 if n is None else n for _, n in COLUMNS)


@dataclass
class SeriesBuilder:
    """Appends one row per record period; `build()` turns it into a Series."""

    rows: list[tuple[float, ...]] = field(default_factory=list)

    def append(
        self,
        t: float,
        v: float,
        x: float,
        accel: float,
        wheel: list[float],
        p_cyl: list[float],
        p_wv: list[float],
        p_aux: list[float],
        mbp: float,
        no_cmd: list[int],
        nc_cmd: list[int],
        air_nl: float,
    ) -> None:
        self.rows.append(
            (t, v, x, accel, *wheel, *p_cyl, *p_wv, *p_aux, mbp, *no_cmd, *nc_cmd, air_nl)
        )


@dataclass
class Series:
    """Columns of a run. Pressures in bar gauge; speeds in m/s."""

    t: np.ndarray
    v: np.ndarray
    x: np.ndarray
    accel: np.ndarray
    wheel_speed: np.ndarray  # (n, 6) peripheral speed omega R, m/s
    p_cyl: np.ndarray  # (n, 3) brake cylinder per bogie, bar gauge
    p_wv: np.ndarray  # (n, 3) distributor/weighing-valve output per bogie, bar gauge
    p_aux: np.ndarray  # (n, 2) auxiliary reservoirs, bar gauge
    mbp: np.ndarray  # main brake pipe, bar gauge
    no_cmd: np.ndarray  # (n, 3) NO solenoid commanded (1 energised)
    nc_cmd: np.ndarray  # (n, 3)
    air_nl: np.ndarray  # cumulative free air drawn from the reservoirs, NL
    t_brake: float = 0.0
    stopped: bool = False
    t_stop: float = float("nan")
    stopping_distance_m: float = float("nan")

    @classmethod
    def from_rows(cls, rows: list[tuple[float, ...]], **scalars: float | bool) -> Series:
        a = np.asarray(rows, dtype=float).reshape(-1, N_COLUMNS)
        columns: dict[str, np.ndarray] = {}
        i = 0
        for name, n in COLUMNS:
            columns[name] = a[:, i] if n is None else a[:, i : i + n]
            i += 1 if n is None else n
        columns["no_cmd"] = columns["no_cmd"].astype(int)
        columns["nc_cmd"] = columns["nc_cmd"].astype(int)
        return cls(**columns, **scalars)  # type: ignore[arg-type]

    def bogie_mode(self) -> np.ndarray:
        """(n, 3) WSP status per bogie: 0 fill, 1 hold, 2 release, 3 both open."""
        return np.where(
            self.no_cmd == 0, np.where(self.nc_cmd == 0, 0, 3), np.where(self.nc_cmd == 0, 1, 2)
        )
