"""The board adapter: latest-value encoder buffers in front of the pure core.

This is the input conversion every caller uses, the firmware process on a bus and
the in-process `wsp sim` loop alike: a decoded encoder reading goes into
`on_encoder`, and `tick()` copies the buffers into the core's inputs (valid = a
reading arrived since the previous tick), runs one core step and leaves the result
in `outputs`. It allocates nothing per tick. It does not check CRCs or counters:
the bus side does that and only hands over readings that passed.
"""

from __future__ import annotations

from firmware import core
from firmware.calibration import Calibration
from firmware.state import N_WHEELSETS, CoreInputs, CoreOutputs


class Board:
    """One WSP board: core state, preallocated inputs/outputs and encoder buffers."""

    def __init__(self, calibration: Calibration, debug: bool = False) -> None:
        self.calibration = calibration
        self.state = core.init(calibration, debug=debug)
        self.inputs = CoreInputs()
        self.outputs = CoreOutputs()
        self.count = [0] * N_WHEELSETS
        self.edge_us = [0] * N_WHEELSETS
        self.sample_us = [0] * N_WHEELSETS
        self.fresh = [0] * N_WHEELSETS
        self.ticks = 0

    def reset(self) -> None:
        core.reset(self.state)
        for j in range(N_WHEELSETS):
            self.fresh[j] = 0
        self.ticks = 0

    def on_encoder(self, wheelset: int, count: int, edge_us: int, sample_us: int) -> None:
        """Store the latest reading of one encoder (0-based wheelset index)."""
        self.count[wheelset] = count
        self.edge_us[wheelset] = edge_us
        self.sample_us[wheelset] = sample_us
        self.fresh[wheelset] = 1

    def tick(self) -> CoreOutputs:
        """Run one 100 ms core step on the buffered readings."""
        inp = self.inputs
        for j in range(N_WHEELSETS):
            inp.pulse_count[j] = self.count[j]
            inp.edge_time_us[j] = self.edge_us[j]
            inp.sample_time_us[j] = self.sample_us[j]
            inp.valid[j] = self.fresh[j]
            self.fresh[j] = 0
        core.step(self.state, inp, self.outputs)
        self.ticks += 1
        return self.outputs
