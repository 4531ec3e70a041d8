"""What a replay found: its divergences and its summary (`ReplayResult`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from can_dbc import N_BOGIES, pulse_step_ms, valve_pulse_raw

MODE_NAMES = {(0, 0): "fill", (1, 0): "hold", (1, 1): "release", (0, 1): "vent (both open)"}
"""A bogie's (NO, NC) solenoid pair, named."""
DIVERGENCES_KEPT = 100
"""`ReplayResult.all_divergences` keeps the first this many."""


class TickInputs(NamedTuple):
    """The core's inputs of one tick, per wheelset, and where each reading came from."""

    pulse_count: tuple[int, ...]
    edge_time_us: tuple[int, ...]
    sample_time_us: tuple[int, ...]
    valid: tuple[int, ...]
    encoder_frame_at: tuple[int, ...]
    """Line (candump) or frame number of the reading fed on this tick, 0 for none."""

    def to_dict(self) -> dict[str, list[int]]:
        return {k: list(v) for k, v in self._asdict().items()}


def valve_modes(bits: int) -> dict[str, Any]:
    """A valve word (NO1 NC1 NO2 NC2 NO3 NC3 from bit 0, then the PulseN raw values;
    `can_dbc.BoardFrames`) as per-bogie fields; ``pulse_ms`` 0 = the whole tick."""
    no = [(bits >> (2 * b)) & 1 for b in range(N_BOGIES)]
    nc = [(bits >> (2 * b + 1)) & 1 for b in range(N_BOGIES)]
    step = pulse_step_ms()
    return {
        "NO": no,
        "NC": nc,
        "mode": [MODE_NAMES[(no[b], nc[b])] for b in range(N_BOGIES)],
        "pulse_ms": [valve_pulse_raw(bits, b) * step for b in range(N_BOGIES)],
    }


def valve_bogie_differs(a: int, b_word: int, b: int) -> bool:
    """Bogie b's solenoids or pulse differ between two valve words."""
    return ((a ^ b_word) >> (2 * b)) & 3 != 0 or valve_pulse_raw(a, b) != valve_pulse_raw(b_word, b)


@dataclass
class Divergence:
    """One recorded ValveCommand the replay does not reproduce (or a missing one)."""

    kind: str  # valves | tick | alive_counter | crc | missing | unexpected | safe_state
    tick: int  # the tick it belongs to (recorded Tick, or the replayed tick)
    time_s: float | None  # recorded time since the first frame of the trace
    where: int | None  # line (candump) or frame number of the ValveCommand
    detail: str
    bogies: list[int] = field(default_factory=list)  # 1-based, where valves differ
    expected: dict[str, Any] | None = None  # what the trace recorded
    got: dict[str, Any] | None = None  # what the core produced
    inputs: dict[str, list[int]] | None = None  # the core's inputs of that tick

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class ReplayResult:
    """Counts and findings of one replay; `identical` is the verdict."""

    trace: str
    mode: str
    controller: str
    frames: int = 0
    elapsed_s: float = 0.0
    ticks: int = 0
    valve_commands: int = 0
    compared: int = 0
    divergences: int = 0
    divergent_ticks: list[int] = field(default_factory=list)
    first_divergence: Divergence | None = None
    all_divergences: list[Divergence] = field(default_factory=list)
    safe_state: dict[str, Any] | None = None
    unanswered_syncs: int = 0
    unknown_frames: int = 0
    unknown_ids: dict[str, int] = field(default_factory=dict)
    skipped_frames: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    status_compared: int = 0
    status_mismatches: int = 0
    creep_mismatches: int = 0
    diag_compared: int = 0
    diag_mismatches: int = 0
    """Diagnostic frames (WspDiagN) that differ, are not due, or are missing."""
    logic: str = ""
    """The logic replayed (paper or adaptive)."""
    power_up: dict[str, Any] | None = None
    """The recorded board's power-up diagnostics: NVM result and factors (raw)."""
    first_status_mismatch: dict[str, Any] | None = None
    realigned_ticks: int = 0
    strict: bool = False
    read_s: float = 0.0  # of elapsed_s, the time spent reading the file

    def diverge(self, d: Divergence) -> None:
        self.divergences += 1
        if not self.divergent_ticks or self.divergent_ticks[-1] != d.tick:
            self.divergent_ticks.append(d.tick)
        if self.first_divergence is None:
            self.first_divergence = d
        if len(self.all_divergences) < DIVERGENCES_KEPT:
            self.all_divergences.append(d)

    def reject(self, kind: str) -> None:
        """Count one frame that failed the firmware's checks (by exception name)."""
        self.rejected[kind] = self.rejected.get(kind, 0) + 1

    def unknown(self, arbitration_id: int) -> None:
        """Count one frame whose id the DBC does not know."""
        self.unknown_frames += 1
        key = f"0x{arbitration_id:X}"
        self.unknown_ids[key] = self.unknown_ids.get(key, 0) + 1

    @property
    def identical(self) -> bool:
        mismatches = self.status_mismatches + self.creep_mismatches + self.diag_mismatches
        extra = mismatches if self.strict else 0
        return self.divergences == 0 and extra == 0 and self.compared > 0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        d = {
            k: v
            for k, v in dataclasses.asdict(self).items()
            if k not in ("first_divergence", "all_divergences")
        }
        d["identical"] = self.identical
        d["frames_per_s"] = round(self.frames_per_s)
        d["elapsed_s"] = round(self.elapsed_s, 4)
        d["read_s"] = round(self.read_s, 4)
        d["first_divergence"] = (
            None if self.first_divergence is None else self.first_divergence.to_json()
        )
        d["divergent_ticks"] = self.divergent_ticks[:1000]
        return d
