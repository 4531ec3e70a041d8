"""Controller `paper` for the in-process loop: the firmware board fed by the plant's
latched encoder readings, exactly as the firmware process feeds it from CAN frames."""

from __future__ import annotations

import dataclasses

from firmware.board import Board
from firmware.calibration import Calibration, load_calibration
from firmware.state import N_BOGIES, N_WHEELSETS
from plant_sim.encoder import EncoderBank
from plant_sim.scenario import Scenario


def calibration_for(sc: Scenario, path: str | None = None) -> Calibration:
    """The board's calibration for a scenario: the calibration file, with the
    encoders' pulses per revolution (a property of the fitted hardware). The wheel
    radii stay the calibrated ones: the board does not know worn diameters."""
    cal = load_calibration(path)
    if cal.pulses_per_rev != sc.encoders.pulses_per_rev:
        cal = dataclasses.replace(cal, pulses_per_rev=sc.encoders.pulses_per_rev)
    return cal


class PaperController:
    """The paper's WSP logic (firmware core) behind the board adapter."""

    def __init__(self, board: Board) -> None:
        self.board = board
        self.log: list[tuple[int, ...]] | None = None

    @classmethod
    def from_scenario(
        cls, sc: Scenario, calibration: str | None = None, debug: bool = False
    ) -> PaperController:
        return cls(Board(calibration_for(sc, calibration), debug=debug))

    @property
    def tick_period_s(self) -> float:
        """The calibrated tick: the loop calls `tick` this often (plant time)."""
        return self.board.calibration.tick_period_s

    def tick(self, k: int, encoders: EncoderBank, no_cmd: list[int], nc_cmd: list[int]) -> None:
        b = self.board
        for j in range(N_WHEELSETS):
            b.on_encoder(
                j, encoders.pulse_count[j], encoders.edge_time_us[j], encoders.sample_time_us[j]
            )
        out = b.tick()
        for i in range(N_BOGIES):
            no_cmd[i] = out.no_cmd[i]
            nc_cmd[i] = out.nc_cmd[i]
        if self.log is not None:
            inp = b.inputs
            self.log.append(
                (
                    k,
                    *inp.pulse_count,
                    *inp.edge_time_us,
                    *inp.sample_time_us,
                    *inp.valid,
                    *out.no_cmd,
                    *out.nc_cmd,
                    out.v_est,
                    *out.wheel_speed,
                    *out.creep,
                    *out.bogie_state,
                    out.faults,
                    out.tick,
                )
            )
