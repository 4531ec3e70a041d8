"""The board's service channel (firmware/c/m4/board_service.h): what the identifiers
are, what the counters are called, and what the frames say.

The header is the one owner of the identifiers and of the link counters' names; they
are read from it here. The glue's reject counters come in ``wsp_board_reject_t``
order (firmware/c/wsp_board.h) under the names the frame checks have in the Python
firmware (can_dbc.codec, written into the generated wsp_wire.h), the fault onset
counters under firmware.faults' names.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import can

from firmware.faults import N_FAULT_BITS, NAMES, describe

ROOT = Path(__file__).resolve().parents[2]
SERVICE_HEADER = ROOT / "firmware" / "c" / "m4" / "board_service.h"
BOARD_HEADER = ROOT / "firmware" / "c" / "wsp_board.h"
WIRE_HEADER = ROOT / "build" / "port" / "wire" / "wsp_wire.h"


def _defines(path: Path) -> dict[str, str]:
    """`#define NAME VALUE` of a header (continuation lines joined)."""
    text = path.read_text(encoding="ascii").replace("\\\n", " ")
    return {m[1]: m[2].strip() for m in re.finditer(r"^#define (\w+)[ \t]+(.*)$", text, re.M)}


def _int(text: str) -> int:
    return int(text.rstrip("uU"), 0)


@dataclass(frozen=True, slots=True)
class ServiceIds:
    """The service identifiers (29-bit) and the counters' end marker."""

    counters: int
    profile: int
    calibration: int
    end_index: int
    link_names: tuple[str, ...]

    def is_service(self, msg: can.Message) -> bool:
        return msg.is_extended_id and msg.arbitration_id in (
            self.counters,
            self.profile,
            self.calibration,
        )

    def request(self, service_id: int) -> can.Message:
        """The remote frame that asks the board for `service_id`."""
        return can.Message(
            arbitration_id=service_id, is_extended_id=True, is_remote_frame=True, dlc=8
        )


@cache
def service_ids() -> ServiceIds:
    d = _defines(SERVICE_HEADER)
    names = tuple(re.findall(r'"(\w+)"', d["BOARD_SERVICE_LINK_NAMES"]))
    if len(names) != _int(d["BOARD_SERVICE_N_LINK"]):
        raise RuntimeError(f"{SERVICE_HEADER}: BOARD_SERVICE_N_LINK does not match the names")
    return ServiceIds(
        counters=_int(d["BOARD_SERVICE_COUNTERS_ID"]),
        profile=_int(d["BOARD_SERVICE_PROFILE_ID"]),
        calibration=_int(d["BOARD_SERVICE_CALIBRATION_ID"]),
        end_index=_int(d["BOARD_SERVICE_END_INDEX"]),
        link_names=names,
    )


@cache
def reject_names() -> tuple[str, ...]:
    """Names of the glue's reject counters, in wsp_board_reject_t order."""
    text = BOARD_HEADER.read_text(encoding="ascii")
    kinds = sorted((int(m[2]), m[1]) for m in re.finditer(r"WSP_REJECT_(\w+) = (\d+),", text))
    wire = _defines(WIRE_HEADER)
    return tuple(wire[f"WSP_REJECT_{k}_NAME"].strip('"') for _, k in kinds)


def fault_name(bit: int) -> str:
    """A fault bit's name as the Python firmware's statistics write it."""
    return NAMES.get(1 << bit) or describe(1 << bit)[0]


@dataclass(slots=True)
class BoardCounters:
    """The counters one COUNTERS request returned, by name."""

    link: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    fault_counters: dict[str, int] = field(default_factory=dict)
    complete: bool = False


class CounterCollector:
    """Collects the answer to a COUNTERS request, frame by frame."""

    def __init__(self) -> None:
        self.ids = service_ids()
        self.rejects = reject_names()
        self.values: dict[int, int] = {}
        self.count: int | None = None

    def add(self, data: bytes) -> None:
        index, value = data[0], struct.unpack_from("<I", data, 4)[0]
        if index == self.ids.end_index:
            self.count = value
        else:
            self.values[index] = value

    def result(self) -> BoardCounters:
        out = BoardCounters(complete=self.count is not None and len(self.values) == self.count)
        n_link, n_rej = len(self.ids.link_names), len(self.rejects)
        for index, value in sorted(self.values.items()):
            if index < n_link:
                out.link[self.ids.link_names[index]] = value
            elif index < n_link + n_rej:
                if value:
                    out.rejected[self.rejects[index - n_link]] = value
            elif index < n_link + n_rej + N_FAULT_BITS and value:
                out.fault_counters[fault_name(index - n_link - n_rej)] = value
        return out


@dataclass(frozen=True, slots=True)
class ClockCalibration:
    """SysTick counts of an empty measurement and of `nops` nops, taken at boot."""

    overhead_counts: int
    nops_counts: int
    nops: int

    @property
    def counts_per_instruction(self) -> float:
        return (self.nops_counts - self.overhead_counts) / self.nops

    def instructions(self, counts: int) -> int:
        """Instructions of a measurement of `counts` (its overhead taken off)."""
        return round((counts - self.overhead_counts) / self.counts_per_instruction)


def calibration_from(data: bytes) -> ClockCalibration:
    nops, overhead, nops_counts = struct.unpack_from("<HHI", data)
    return ClockCalibration(overhead, nops_counts, nops)


class TickProfile:
    """One record per tick: SysTick counts of the tick, and from the start of its
    SysTick period to the tick's start (the realtime wake-up latency)."""

    def __init__(self) -> None:
        self.tick_counts: list[int] = []
        self.latency_counts: list[int] = []

    def add(self, data: bytes) -> None:
        counts, latency = struct.unpack_from("<II", data)
        self.tick_counts.append(counts)
        self.latency_counts.append(latency)


#: SysTick counts per microsecond of board time (BOARD_CPU_HZ / 1e6).
COUNTS_PER_US = _int(_defines(SERVICE_HEADER.parent / "board_regs.h")["BOARD_CPU_HZ"]) // 1_000_000
