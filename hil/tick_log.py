"""A per-tick log of the firmware core beside the plant's truth (`wsp sim --ticks`).

One CSV row per controller tick: what the core read and decided (v_est, creep per
wheelset, bogie state and pulse, fault bits; for the adaptive logic also its cylinder
pressure estimate, the pressure of the last runaway and the creep target per bogie)
next to what the plant knows and the core cannot (vehicle speed, true creep, cylinder
and auxiliary reservoir pressures, and how much of the rail's adhesion each bogie
uses: its wheelsets' braking force at the rail over the peak of their creep-force
curves at the current speed, 1.0 at the peak, as the ideal reference brakes). It is
how a run of the matrix is read tick by tick: why a bogie released there, how far the
estimate is from the cylinder, what the rail would have taken.

Timing: a row is the plant's state at the instant the core latched its readings, and
the core's outputs of that tick; the command the row shows reaches the valves after the
scenario's valve latency, so its effect on the cylinder appears in later rows.
Pressures are gauge (bar g), as everywhere in the plant's truth.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from can_dbc import N_BOGIES
from firmware.faults import describe
from firmware.fixed import PRESS_ONE_BAR, Q16_ONE
from firmware.state import N_WHEELSETS
from hil.paper_controller import PaperController
from plant_sim.encoder import EncoderBank
from plant_sim.plant import BAR, Plant

STATE_NAMES = ("OFF", "FILL", "HOLD", "RELEASE")
"""firmware.slide_logic's bogie states by value."""


def columns(adaptive: bool, n_aux: int) -> list[str]:
    """The CSV header: the adaptive logic's pressure-model columns only when it runs
    (the calibration's `[logic] mode`);
    `n_aux` auxiliary reservoirs (one per distributor of the wagon)."""
    cols = ["tick", "t_s", "v_mps", "v_est_mps"]
    for j in range(1, N_WHEELSETS + 1):
        cols += [f"creep_pct_{j}", f"true_creep_pct_{j}"]
    for b in range(1, N_BOGIES + 1):
        cols += [f"state_{b}", f"pulse_ms_{b}", f"cylinder_bar_g_{b}", f"adhesion_use_{b}"]
        if adaptive:
            cols += [f"p_est_bar_g_{b}", f"p_slip_bar_g_{b}", f"creep_target_pct_{b}"]
    cols += [f"aux_bar_g_{d}" for d in range(1, n_aux + 1)]
    cols.append("faults")
    return cols


class TickLog:
    """A core controller (paper or adaptive) that also logs each of its ticks.

    hil.offline.run calls `attach` with the plant before the first step, so that the
    log sees it; ticks before that are not logged. `rows` holds one dict per tick."""

    def __init__(self, controller: PaperController) -> None:
        self.controller = controller
        self.adaptive = controller.board.calibration.mode == "adaptive"
        self.plant: Plant | None = None
        self.rows: list[dict[str, Any]] = []

    def attach(self, plant: Plant) -> None:
        """The plant whose truth the log records beside the core's readings."""
        self.plant = plant

    @property
    def tick_period_s(self) -> float:
        return self.controller.tick_period_s

    @property
    def pulse_ms(self) -> list[int]:
        return self.controller.pulse_ms

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        self.controller.tick(k, encoders, no_cmd, nc_cmd)
        if self.plant is not None:
            self.rows.append(self.row(k, self.plant))

    def row(self, k: int, plant: Plant) -> dict[str, Any]:
        """Tick k's row: the core's outputs and state now, the plant's truth now."""
        out = self.controller.board.outputs
        st = self.controller.board.state
        v = plant.v
        row: dict[str, Any] = {
            "tick": k,
            "t_s": round(plant.t, 4),
            "v_mps": round(v, 4),
            "v_est_mps": round(out.v_est / Q16_ONE, 4),
        }
        for j in range(N_WHEELSETS):
            true_creep = (v - plant.omega[j] * plant.radius[j]) / v if v > 0 else 0.0
            row[f"creep_pct_{j + 1}"] = round(100.0 * out.creep[j] / Q16_ONE, 3)
            row[f"true_creep_pct_{j + 1}"] = round(100.0 * true_creep, 3)
        for b in range(N_BOGIES):
            n = b + 1
            row[f"state_{n}"] = STATE_NAMES[out.bogie_state[b]]
            row[f"pulse_ms_{n}"] = out.pulse_ms[b]
            row[f"cylinder_bar_g_{n}"] = round(plant.p_cyl_g(b) / BAR, 4)
            peak = plant.peak_adhesion_n(2 * b) + plant.peak_adhesion_n(2 * b + 1)
            force = plant.force[2 * b] + plant.force[2 * b + 1]
            row[f"adhesion_use_{n}"] = round(force / peak, 4) if peak > 0 else 0.0
            if self.adaptive:
                row[f"p_est_bar_g_{n}"] = round(st.p_est[b] / PRESS_ONE_BAR, 4)
                row[f"p_slip_bar_g_{n}"] = round(st.p_slip[b] / PRESS_ONE_BAR, 4)
                row[f"creep_target_pct_{n}"] = round(100.0 * st.target[b] / Q16_ONE, 3)
        for d in range(len(plant.m_aux)):
            row[f"aux_bar_g_{d + 1}"] = round(plant.p_aux_g(d) / BAR, 4)
        row["faults"] = " ".join(describe(out.faults))
        return row

    def write_csv(self, path: Path) -> None:
        """Write the rows to `path` (its folder created), header first."""
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as fh:
            n_aux = len(self.plant.m_aux) if self.plant is not None else 0
            w = csv.DictWriter(fh, fieldnames=columns(self.adaptive, n_aux))
            w.writeheader()
            w.writerows(self.rows)
