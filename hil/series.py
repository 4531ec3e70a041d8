"""A run's recorded plant truth, sampled every record period, as numpy columns.

The in-process runner fills it from the plant; `wsp hil` and `wsp report` fill it
from decoded truth frames. Metrics and plots read only this, so a run gives the
same figures whichever way it was made (to the resolution of the CAN scaling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

N_COLUMNS = 26  # t, v, x, accel, 6 wheels, 3 cyl, 3 wv, 2 aux, mbp, 3 no, 3 nc, air
FIELDS = (
    "t",  # s, plant time
    "v",  # m/s, vehicle speed
    "x",  # m, distance since the brake command
    "accel",  # m/s^2, vehicle acceleration (negative when braking)
)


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
        return cls(
            t=a[:, 0],
            v=a[:, 1],
            x=a[:, 2],
            accel=a[:, 3],
            wheel_speed=a[:, 4:10],
            p_cyl=a[:, 10:13],
            p_wv=a[:, 13:16],
            p_aux=a[:, 16:18],
            mbp=a[:, 18],
            no_cmd=a[:, 19:22].astype(int),
            nc_cmd=a[:, 22:25].astype(int),
            air_nl=a[:, 25],
            **scalars,  # type: ignore[arg-type]
        )

    def bogie_mode(self) -> np.ndarray:
        """(n, 3) WSP status per bogie: 0 fill, 1 hold, 2 release, 3 both open."""
        return np.where(
            self.no_cmd == 0, np.where(self.nc_cmd == 0, 0, 3), np.where(self.nc_cmd == 0, 1, 2)
        )
