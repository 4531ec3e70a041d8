"""Reading a recorded CAN trace: raw frames for replay and play, a decoded run for reports.

Any format python-can reads (candump .log, .asc, .blf, .trc, .csv, and each of them
gzipped, e.g. .log.gz) can be read. Two levels:

* `iter_raw` / `read_raw`: the frames as plain tuples `RawFrame` = (timestamp, id,
  data, flags, channel, where), where `where` is the line number (candump) or the
  frame number (other formats). Candump logs are parsed here directly (can-utils'
  `candump -L` grammar, which is what python-can writes too), several times faster
  than python-can's reader; every other format goes through `can.LogReader`.
* `read_trace`: every frame decoded with the DBC codec into a `TraceRun`: truth rows
  (a `Series`), valve commands, WSP status and creep frames, the board's diagnostics
  (learned wheel factors, NVM load result, logic), syncs, the stop frame.
  Frames the DBC does not know are counted and skipped; frames that fail their checks
  are counted by kind.

A file that is not a trace (missing, empty, unknown extension, garbage lines, a
truncated BLF) raises `TraceError`, a ValueError, naming the file and the line or frame.
"""

from __future__ import annotations

import gzip
import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can
import numpy as np

from can_dbc import (
    N_BOGIES,
    N_WHEELSETS,
    BoardFrames,
    Codec,
    FrameError,
    UnknownFrameError,
    diag_messages,
)
from hil.series import Series

FLAG_EXTENDED = 1
FLAG_REMOTE = 2
FLAG_ERROR = 4
FLAG_FD = 8

RawFrame = tuple[float, int, bytes, int, str, int]
"""(timestamp s, arbitration id, data, FLAG_* bits, channel, line or frame number)."""

TRACE_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".csv", ".mf4")
_CAN_ERR_FLAG = 0x20000000
_CAN_EFF_MASK = 0x1FFFFFFF


class TraceError(ValueError):
    """A trace file cannot be read as a trace."""


# --------------------------------------------------------------------------- raw frames


def _format_of(path: Path) -> tuple[str, bool]:
    """(real suffix, gzipped) of a trace file name, or TraceError."""
    suffixes = [s.lower() for s in path.suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    real = suffixes[-2] if gz and len(suffixes) >= 2 else (suffixes[-1] if suffixes else "")
    if real not in TRACE_SUFFIXES:
        shown = "".join(path.suffixes) or "no extension"
        raise TraceError(
            f"{path}: not a trace format python-can reads ({shown}); "
            "use .log (candump -L), .asc, .blf, .trc or .csv (optionally .gz)"
        )
    return real, gz


def _check_file(path: Path) -> None:
    if not path.exists():
        raise TraceError(f"{path}: no such file")
    if path.is_dir():
        raise TraceError(f"{path}: is a folder, not a trace file")
    if path.stat().st_size == 0:
        raise TraceError(f"{path}: empty file, no CAN frames")


_BLF_HEADER = struct.Struct("<4sLBBBBBBBBQQLL")


def _check_blf(path: Path) -> None:
    """A BLF's header states the file size its writer closed it with: a shorter file
    was cut off (python-can's reader would silently stop early)."""
    with open(path, "rb") as f:
        head = f.read(_BLF_HEADER.size)
    size = path.stat().st_size
    if len(head) < _BLF_HEADER.size or head[:4] != b"LOGG":
        if head[:4] == b"LOGG":
            raise TraceError(f"{path}: truncated BLF file ({size} bytes, not even a header)")
        raise TraceError(f"{path}: not a BLF file (no LOGG signature)")
    header = _BLF_HEADER.unpack(head)
    file_size = header[10]
    if file_size and size < file_size:
        raise TraceError(
            f"{path}: truncated BLF file: its header says {file_size} bytes, "
            f"the file has {size} (after about {header[12]} objects were written)"
        )


def _candump_error(path: Path, lineno: int, line: str, why: str) -> TraceError:
    shown = line.strip()
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return TraceError(f"{path}:{lineno}: not a candump -L line ({why}): {shown!r}")


def _iter_candump(path: Path, f: IO[str]) -> Iterator[RawFrame]:
    """can-utils' `candump -L` lines: `(1700000000.000000) vcan0 101#0011223344556677`,
    optionally followed by ` R`/` T` (python-can's rx/tx mark). Also `123#R` (remote,
    optionally `123#R8`), `123##1...` (CAN FD with its flags nibble), 8-digit ids
    (extended; with CAN_ERR_FLAG an error frame) and a `_X` raw-DLC suffix."""
    fromhex = bytes.fromhex
    lineno = 0
    try:
        for lineno, line in enumerate(f, 1):  # lineno is used after the loop
            parts = line.split()
            n = len(parts)
            if n != 3:
                if n == 0:
                    continue
                if n != 4 or parts[3] not in ("R", "T", "r", "t"):
                    raise _candump_error(path, lineno, line, "expected (time) channel id#data")
            ts_s, channel, frame = parts[0], parts[1], parts[2]
            if ts_s[0] != "(" or ts_s[-1] != ")":
                raise _candump_error(path, lineno, line, "no (timestamp)")
            try:
                ts = float(ts_s[1:-1])
            except ValueError:
                raise _candump_error(path, lineno, line, "bad timestamp") from None
            id_s, sep, data_s = frame.partition("#")
            if not sep or len(id_s) not in (3, 8):
                raise _candump_error(path, lineno, line, "no 3- or 8-digit id before #")
            try:
                aid = int(id_s, 16)
            except ValueError:
                raise _candump_error(path, lineno, line, "id is not hex") from None
            flags = 0
            if len(id_s) == 8:
                if aid & _CAN_ERR_FLAG:
                    flags = FLAG_ERROR
                else:
                    flags = FLAG_EXTENDED
                aid &= _CAN_EFF_MASK
            if data_s:
                c = data_s[0]
                if c == "#":  # CAN FD: ##<flags nibble><data>
                    flags |= FLAG_FD
                    data_s = data_s[2:]
                elif c in "Rr":
                    yield ts, aid, b"", flags | FLAG_REMOTE, channel, lineno
                    continue
                if "_" in data_s:  # len8_dlc suffix
                    data_s = data_s.partition("_")[0]
            try:
                data = fromhex(data_s)
            except ValueError:
                raise _candump_error(path, lineno, line, "data is not hex bytes") from None
            if len(data) > (64 if flags & FLAG_FD else 8):
                raise _candump_error(path, lineno, line, f"{len(data)} data bytes")
            yield ts, aid, data, flags, channel, lineno
    except (UnicodeDecodeError, EOFError, OSError, gzip.BadGzipFile) as exc:
        raise TraceError(f"{path}:{lineno + 1}: unreadable: {exc}") from None


def _iter_python_can(path: Path) -> Iterator[RawFrame]:
    try:
        reader: Any = can.LogReader(str(path))
    except ValueError as exc:
        raise TraceError(f"{path}: not a trace python-can reads ({exc})") from None
    except Exception as exc:  # any reader failure is a bad file
        raise TraceError(f"{path}: cannot open as a trace: {exc}") from None
    n = 0
    it: Iterator[can.Message] = iter(reader)
    try:
        while True:
            try:
                msg = next(it)
            except StopIteration:
                break
            except Exception as exc:  # the readers raise many kinds
                raise TraceError(
                    f"{path}: unreadable after frame {n} (frame {n + 1}): {exc}"
                ) from None
            n += 1
            flags = (
                (FLAG_EXTENDED if msg.is_extended_id else 0)
                | (FLAG_REMOTE if msg.is_remote_frame else 0)
                | (FLAG_ERROR if msg.is_error_frame else 0)
                | (FLAG_FD if msg.is_fd else 0)
            )
            channel = "" if msg.channel is None else str(msg.channel)
            yield float(msg.timestamp), msg.arbitration_id, bytes(msg.data), flags, channel, n
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()


def iter_raw(path: str | Path) -> Iterator[RawFrame]:
    """Yield the frames of a trace as `RawFrame` tuples; TraceError on a bad file."""
    path = Path(path)
    real, gz = _format_of(path)
    _check_file(path)
    if real == ".blf" and not gz:
        _check_blf(path)
    if real == ".log":
        try:
            f: IO[str] = (
                gzip.open(path, "rt", encoding="ascii") if gz else open(path, encoding="ascii")
            )
        except OSError as exc:
            raise TraceError(f"{path}: cannot open: {exc}") from None
        with f:
            yield from _iter_candump(path, f)
    else:
        yield from _iter_python_can(path)


def read_raw(path: str | Path) -> list[RawFrame]:
    """All frames of a trace; TraceError if it has none."""
    frames = list(iter_raw(path))
    if not frames:
        raise TraceError(f"{path}: no CAN frames in this trace")
    return frames


def trace_in(path: str | Path) -> Path:
    """A trace file itself, or the trace of a `wsp hil` run folder (trace.log, trace.blf)."""
    p = Path(path)
    if p.is_dir():
        for name in ("trace.log", "trace.log.gz", "trace.blf", "trace.asc"):
            if (p / name).is_file():
                return p / name
        raise TraceError(f"{p}: a folder without a trace (trace.log or trace.blf)")
    return p


def decode_raw(codec: Codec, frame: RawFrame, *, scaling: bool = True) -> tuple[str, Any]:
    """`Codec.decode` of a RawFrame (all checks, FrameError on failure)."""
    _ts, aid, data, flags, _ch, _where = frame
    return codec.decode(
        aid,
        data,
        is_extended_id=bool(flags & FLAG_EXTENDED),
        is_remote_frame=bool(flags & FLAG_REMOTE),
        is_error_frame=bool(flags & FLAG_ERROR),
        is_fd=bool(flags & FLAG_FD),
        scaling=scaling,
    )


# --------------------------------------------------------------------------- decoded run


@dataclass
class ValveFrame:
    timestamp: float
    tick: int
    no: tuple[int, int, int]
    nc: tuple[int, int, int]
    pulse_ms: tuple[int, int, int] = (0, 0, 0)
    """Per bogie, ms of the fill or release before the bogie holds (0: the tick)."""


@dataclass
class StatusFrame:
    """A WspStatus frame, with the WspCreep frame of the same cycle when there is one."""

    timestamp: float
    tick: int
    v_est: float  # m/s
    modes: tuple[int, int, int]  # 0 OFF, 1 FILL, 2 HOLD, 3 RELEASE
    faults: int
    creep: tuple[float, ...] | None = None  # 6 values, dimensionless


@dataclass
class DiagFrame:
    """The board's diagnostics of one instant (its WspDiag1..N frames together)."""

    timestamp: float
    startup: bool  # sent at power-up, before the first tick
    nvm_load: str  # NvmLoad label: LOADED, NO_NVM, MISSING, ...
    logic: str | None  # paper, adaptive (None: a code the DBC does not name)
    learned: tuple[bool, ...]  # per wheelset
    factors: tuple[float, ...]  # per wheelset, dimensionless (1.0 = calibrated radius)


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
    status: list[StatusFrame] = field(default_factory=list)
    diagnostics: list[DiagFrame] = field(default_factory=list)
    sync_times: list[tuple[float, int, int]] = field(default_factory=list)  # (ts, tick, ms)
    longest_out_of_fill_s: tuple[float, ...] | None = None
    """Per bogie, from the last PlantTruthValves frame (None: the trace has none)."""
    first_timestamp: float = math.nan
    last_timestamp: float = math.nan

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


def read_trace(path: str | Path, codec: Codec | None = None) -> TraceRun:
    """Decode a trace's truth, valve-command, status, creep, sync and stop frames.

    An empty file gives an empty run (a recorder that saw nothing); anything else that
    is not a trace raises TraceError."""
    path = Path(path)
    codec = codec or Codec()
    run = TraceRun(path=str(path))
    if path.is_file() and path.stat().st_size == 0:
        return run
    motion: dict[str, float] | None = None
    pressure: dict[str, float] | None = None
    reservoir: dict[str, float] | None = None
    wheels1: dict[str, float] | None = None
    pending_creep: tuple[float, ...] | None = None
    board = BoardFrames(16, codec.db)
    diag_names = diag_messages(codec.db)
    diag_parts: dict[str, dict[str, Any]] = {}
    for frame in iter_raw(path):
        run.frames += 1
        ts = frame[0]
        if run.frames == 1:
            run.first_timestamp = ts
        run.last_timestamp = ts
        try:
            name, sig = decode_raw(codec, frame)
        except UnknownFrameError:
            run.unknown_frames += 1
            continue
        except FrameError as exc:
            kind = type(exc).__name__
            run.rejected[kind] = run.rejected.get(kind, 0) + 1
            continue
        if name == "PlantTruthMotion":
            motion = sig
        elif name == "PlantTruthPressure":
            pressure = sig
        elif name == "PlantTruthReservoir":
            reservoir = sig
        elif name == "PlantTruthWheels1":
            wheels1 = sig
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
                    timestamp=ts,
                    tick=int(sig["Tick"]),
                    no=(int(sig["NO1"]), int(sig["NO2"]), int(sig["NO3"])),
                    nc=(int(sig["NC1"]), int(sig["NC2"]), int(sig["NC3"])),
                    pulse_ms=(
                        int(sig.get("Pulse1", 0)),
                        int(sig.get("Pulse2", 0)),
                        int(sig.get("Pulse3", 0)),
                    ),
                )
            )
        elif name == "WspStatus":
            run.status.append(
                StatusFrame(
                    timestamp=ts,
                    tick=int(sig["Tick"]),
                    v_est=float(sig["VEst"]),
                    modes=(int(sig["Mode1"]), int(sig["Mode2"]), int(sig["Mode3"])),
                    faults=int(sig["Faults"]),
                    creep=pending_creep,
                )
            )
            pending_creep = None
        elif name == "WspCreep":
            creep = tuple(float(sig[f"Creep{j + 1}"]) for j in range(N_WHEELSETS))
            # The firmware sends WspStatus then WspCreep of the same tick.
            if run.status and run.status[-1].creep is None:
                run.status[-1].creep = creep
            else:
                pending_creep = creep
        elif name in diag_names:
            if name == diag_names[0]:
                diag_parts = {}
            diag_parts[name] = sig
            if len(diag_parts) == len(diag_names):
                run.diagnostics.append(_diag_frame(ts, diag_parts, board))
                diag_parts = {}
        elif name == "Sync":
            run.syncs += 1
            run.sync_times.append((ts, int(sig["Tick"]), int(sig["SimTime"])))
        elif name == "PlantTruthValves":
            run.longest_out_of_fill_s = tuple(
                float(sig[f"LongestOutOfFill{b + 1}"]) for b in range(N_BOGIES)
            )
        elif name == "PlantTruthStop":
            run.stop = {k: float(v) for k, v in sig.items()}
    return run


def _diag_frame(ts: float, parts: dict[str, dict[str, Any]], board: BoardFrames) -> DiagFrame:
    """One instant's WspDiagN signals (physical values) as a DiagFrame."""
    sig: dict[str, Any] = {}
    for p in parts.values():
        sig.update(p)
    return DiagFrame(
        timestamp=ts,
        startup=bool(sig["Startup"]),
        nvm_load=board.nvm_name(int(sig["NvmLoad"])),
        logic=board.logic_name(int(sig["Logic"])),
        learned=tuple(bool(sig[f"Learned{j + 1}"]) for j in range(N_WHEELSETS)),
        factors=tuple(float(sig[f"WheelFactor{j + 1}"]) for j in range(N_WHEELSETS)),
    )
