"""The board adapter: latest-value encoder buffers in front of the pure core.

This is the input conversion every caller uses, the firmware process on a bus and
the in-process `wsp sim` loop alike: a decoded encoder reading goes into
`on_encoder`, and `tick()` copies the buffers into the core's inputs (valid = a
reading arrived since the previous tick), runs one core step and leaves the result
in `outputs`. It allocates nothing per tick. It does not check CRCs or counters:
the bus side does that and only hands over readings that passed.

`snapshot()` / `restore()` save and put back everything a tick changes (the core's
changing state and the encoder buffers), so that a caller can try a tick twice (the
replay's search for where a late board read its frames).
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware import core
from firmware.calibration import Calibration
from firmware.state import N_WHEELSETS, CoreInputs, CoreOutputs, CoreVars


@dataclass(slots=True)
class BoardSnapshot:
    """A board's changing state at one moment (``Board.snapshot``)."""

    core: CoreVars
    count: list[int]
    edge_us: list[int]
    sample_us: list[int]
    fresh: list[int]
    ticks: int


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

    def snapshot(self) -> BoardSnapshot:
        """A copy of everything ``on_encoder`` and ``tick`` change (not the outputs,
        which the next tick overwrites whole, nor the calibration's constants)."""
        saved = CoreVars()
        saved.copy_from(self.state)
        return BoardSnapshot(
            saved, self.count[:], self.edge_us[:], self.sample_us[:], self.fresh[:], self.ticks
        )

    def restore(self, snap: BoardSnapshot) -> None:
        """Put back the state of ``snap``, in place (the same lists stay)."""
        self.state.copy_from(snap.core)
        self.count[:] = snap.count
        self.edge_us[:] = snap.edge_us
        self.sample_us[:] = snap.sample_us
        self.fresh[:] = snap.fresh
        self.ticks = snap.ticks
