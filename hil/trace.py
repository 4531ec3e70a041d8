"""Reading a recorded CAN trace back into a run: truth series, valve commands, stop.

Any format python-can reads (candump .log, .asc, .blf, .trc, .csv) goes through
`can.LogReader`; every frame is decoded with the DBC codec. Frames the DBC does not
know are counted and skipped; frames that fail their checks are counted by kind.
A file that is not a trace raises TraceError naming the file and the frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from can_dbc import Codec, FrameError, UnknownFrameError
from hil.series import Series

N_WHEELSETS = 6
N_BOGIES = 3


class TraceError(ValueError):
    """A trace file cannot be read as a trace."""


@dataclass
class ValveFrame:
    timestamp: float
    tick: int
    no: tuple[int, int, int]
    nc: tuple[int, int, int]


@dataclass
class TraceRun:
    path: str
    frames: int = 0
    unknown_frames: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    rows: list[tuple[float, ...]] = field(default_factory=list)
    valve_commands: list[ValveFrame] = field(default_factory=list)
    syncs: int = 0
    stop: dict[str, float] | None = None

    @property
    def has_truth(self) -> bool:
        return bool(self.rows)

    def series(self) -> Series:
        """The truth frames as a Series (NaN where the bus carries no such value)."""
        if not self.rows:
            raise TraceError(f"{self.path}: no plant truth frames in this trace")
        s = Series.from_rows(self.rows)
        if len(s.t) > 2:
            s.accel = np.gradient(s.v, s.t)
        s.stopped = self.stop is not None
        if self.stop is not None:
            s.t_brake = self.stop["BrakeTime"]
            s.t_stop = self.stop["StopTime"]
            s.stopping_distance_m = self.stop["StopDistance"]
        else:
            s.stopped = False
            moving = np.nonzero(s.x > 0)[0]
            s.t_brake = float(s.t[moving[0]] - 0.01) if len(moving) else 0.0
            s.t_stop = math.nan
            s.stopping_distance_m = math.nan
        return s


def _open_reader(path: Path) -> Any:
    if not path.exists():
        raise TraceError(f"{path}: no such file")
    try:
        return can.LogReader(str(path))
    except ValueError as exc:
        raise TraceError(
            f"{path}: not a trace format python-can reads ({exc}); "
            "use .log (candump), .asc, .blf, .trc or .csv"
        ) from None
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        raise TraceError(f"{path}: cannot open as a trace: {exc}") from None


def iter_frames(path: Path) -> Iterator[can.Message]:
    """Yield the frames of a trace; a reader failure becomes TraceError naming the frame."""
    reader = _open_reader(path)
    n = 0
    it: Iterator[can.Message] = iter(reader)
    while True:
        try:
            msg = next(it)
        except StopIteration:
            break
        except Exception as exc:  # noqa: BLE001 - the readers raise many kinds
            raise TraceError(
                f"{path}: unreadable after frame {n} (line/record {n + 1}): {exc}"
            ) from None
        n += 1
        yield msg
    stop = getattr(reader, "stop", None)
    if stop is not None:
        stop()


def read_trace(path: str | Path, codec: Codec | None = None) -> TraceRun:
    """Decode a trace's truth, valve-command, sync and stop frames."""
    path = Path(path)
    codec = codec or Codec()
    run = TraceRun(path=str(path))
    motion: dict[str, float] | None = None
    pressure: dict[str, float] | None = None
    reservoir: dict[str, float] | None = None
    wheels1: dict[str, float] | None = None
    for msg in iter_frames(path):
        run.frames += 1
        try:
            name, sig = codec.decode_message(msg)
        except UnknownFrameError:
            run.unknown_frames += 1
            continue
        except FrameError as exc:
            kind = type(exc).__name__
            run.rejected[kind] = run.rejected.get(kind, 0) + 1
            continue
        if name == "PlantTruthMotion":
            motion = sig  # type: ignore[assignment]
        elif name == "PlantTruthPressure":
            pressure = sig  # type: ignore[assignment]
        elif name == "PlantTruthReservoir":
            reservoir = sig  # type: ignore[assignment]
        elif name == "PlantTruthWheels1":
            wheels1 = sig  # type: ignore[assignment]
        elif name == "PlantTruthWheels2":
            if motion and pressure and reservoir and wheels1:
                w = [float(wheels1[f"WheelSpeed{j + 1}"]) for j in range(4)]
                w += [float(sig[f"WheelSpeed{j + 1}"]) for j in (4, 5)]
                run.rows.append(
                    (
                        float(motion["SimTime"]) / 1000.0,
                        float(motion["VehicleSpeed"]),
                        float(motion["Distance"]),
                        math.nan,
                        *w,
                        *(float(pressure[f"BcPressure{b + 1}"]) for b in range(N_BOGIES)),
                        *(math.nan,) * N_BOGIES,
                        float(reservoir["AuxResPressure1"]),
                        float(reservoir["AuxResPressure2"]),
                        float(pressure["MbpPressure"]),
                        *(int(reservoir[f"AppliedNO{b + 1}"]) for b in range(N_BOGIES)),
                        *(int(reservoir[f"AppliedNC{b + 1}"]) for b in range(N_BOGIES)),
                        float(reservoir["AirConsumed"]),
                    )
                )
            motion = pressure = reservoir = wheels1 = None
        elif name == "ValveCommand":
            run.valve_commands.append(
                ValveFrame(
                    timestamp=msg.timestamp,
                    tick=int(sig["Tick"]),
                    no=tuple(int(sig[f"NO{b + 1}"]) for b in range(N_BOGIES)),  # type: ignore[arg-type]
                    nc=tuple(int(sig[f"NC{b + 1}"]) for b in range(N_BOGIES)),  # type: ignore[arg-type]
                )
            )
        elif name == "Sync":
            run.syncs += 1
        elif name == "PlantTruthStop":
            run.stop = {k: float(v) for k, v in sig.items()}
    return run
