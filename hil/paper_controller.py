"""Controllers `paper` and `adaptive` for the in-process loop: the firmware board fed
by the plant's latched encoder readings, exactly as the firmware process feeds it from
CAN frames. The two differ only in their calibration file, whose `[logic] mode` picks
the core's logic: `paper` runs firmware/calibration/paper.toml, `adaptive` the
default calibration (firmware/calibration/default.toml)."""

from __future__ import annotations

import dataclasses

from firmware.board import Board
from firmware.calibration import Calibration, calibration_path, load_calibration
from firmware.state import N_BOGIES, N_WHEELSETS
from plant_sim.encoder import EncoderBank
from plant_sim.scenario import Scenario


def calibration_for(
    sc: Scenario, path: str | None = None, controller: str = "paper"
) -> Calibration:
    """The board's calibration for a scenario: the calibration file (default: the
    `controller`'s, firmware.calibration.CALIBRATION_OF), with the encoders' pulses per
    revolution (a property of the fitted hardware). The wheel radii stay the calibrated ones: the
    board does not know worn diameters (the adaptive logic learns them)."""
    cal = load_calibration(calibration_path(controller, path))
    if cal.pulses_per_rev != sc.encoders.pulses_per_rev:
        cal = dataclasses.replace(cal, pulses_per_rev=sc.encoders.pulses_per_rev)
    return cal


class PaperController:
    """The firmware core behind the board adapter; from_scenario gives the paper's logic
    (paper.toml) unless a calibration file is named. `AdaptiveController` is the same
    with the default calibration."""

    controller = "paper"

    def __init__(self, board: Board) -> None:
        self.board = board
        self.log: list[tuple[int, ...]] | None = None

    @classmethod
    def from_scenario(
        cls, sc: Scenario, calibration: str | None = None, debug: bool = False
    ) -> PaperController:
        return cls(Board(calibration_for(sc, calibration, cls.controller), debug=debug))

    @property
    def tick_period_s(self) -> float:
        """The calibrated tick: the loop calls `tick` this often (plant time)."""
        return self.board.calibration.tick_period_s

    @property
    def pulse_ms(self) -> list[int]:
        """Per bogie, the ms the last command's fill or release lasts (0: the tick)."""
        return self.board.outputs.pulse_ms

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


class AdaptiveController(PaperController):
    """The adaptive logic: the firmware core with the default calibration."""

    controller = "adaptive"


def core_controller(
    name: str, sc: Scenario, calibration: Calibration | None = None
) -> PaperController:
    """Controller `name` ("paper" or "adaptive") for `sc`: its default calibration file,
    or `calibration` as a value (with the scenario's encoders' pulses per revolution,
    as calibration_for)."""
    cls = AdaptiveController if name == "adaptive" else PaperController
    if calibration is None:
        return cls.from_scenario(sc)
    cal = calibration
    if cal.pulses_per_rev != sc.encoders.pulses_per_rev:
        cal = dataclasses.replace(cal, pulses_per_rev=sc.encoders.pulses_per_rev)
    return cls(Board(cal))
