"""The WSP valve driver: valve commands on their way to the plant's solenoids.

A command takes effect ``valve_latency_s`` after it arrives (the board's output stage
and the cable; the solenoid's own lag is the plant's, eq 10). A bogie's command with a
pulse (ValveCommand ``PulseN`` > 0, in ms) lasts that long and then the bogie holds
(NO=1, NC=0) until its next command: the board's output stage times the pulse, so the
valve pair fills or vents for a fraction of a tick. A pulse is rounded to whole plant
steps, at least one. A pulse end still pending when the next command takes effect is
dropped: the newer command wins (a board that answers late, in real time).

The in-process loop (hil.offline) and the plant process (plant_sim.process) both drive
their plant through one ``ValveDriver``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

from plant_sim.plant import Plant

HOLD = (1, 0)
"""NO energised (fill path closed), NC de-energised (vent path closed)."""


class _Due(NamedTuple):
    n: int
    """Plant step at which it takes effect."""
    no: list[int]
    nc: list[int]
    pulse_end: bool
    """The end of an earlier command's pulse (dropped by a newer command)."""


class ValveDriver:
    """Commands queued by plant step; ``apply_due`` sets the plant's valves."""

    def __init__(self, h_s: float, latency_s: float) -> None:
        self.h_ms = h_s * 1000.0
        self.n_latency = int(round(latency_s / h_s))
        self.pending: deque[_Due] = deque()

    def command(
        self, n: int, no: Sequence[int], nc: Sequence[int], pulse_ms: Sequence[int] | None = None
    ) -> None:
        """A command that arrived at plant step ``n`` (1 = solenoid energised; pulse in ms
        per bogie, 0 or None = the whole tick)."""
        at = n + self.n_latency
        if self.pending and self.pending[-1].n >= at:
            self.pending = deque(d for d in self.pending if not (d.pulse_end and d.n >= at))
        no_l, nc_l = list(no), list(nc)
        self.pending.append(_Due(at, no_l, nc_l, False))
        if pulse_ms is None or not any(pulse_ms):
            return
        widths = sorted({w for w in pulse_ms if w > 0})
        for w in widths:
            steps = max(1, int(round(w / self.h_ms)))
            end_no = [HOLD[0] if 0 < pulse_ms[b] <= w else no_l[b] for b in range(len(no_l))]
            end_nc = [HOLD[1] if 0 < pulse_ms[b] <= w else nc_l[b] for b in range(len(nc_l))]
            self.pending.append(_Due(at + steps, end_no, end_nc, True))

    def apply_due(self, plant: Plant) -> bool:
        """Set the valves of every command due by the plant's step; True if any was."""
        applied = False
        pending = self.pending
        while pending and pending[0].n <= plant.n:
            d = pending.popleft()
            plant.set_valves(d.no, d.nc)
            applied = True
        return applied

    def clear(self) -> None:
        """Forget every command not yet applied."""
        self.pending.clear()
