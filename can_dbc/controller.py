"""The frames the controller board sends, from its fixed-point outputs and back.

``WSP_BOARD`` sends ``ValveCommand``, ``WspStatus`` and ``WspCreep`` once per tick. The
firmware process encodes them from the core's outputs and the replay computes the
same raw values to compare with a recording; both go through ``BoardFrames``, so the
scaling (``VEst`` in 0.001 m/s, ``CreepN`` in steps of 0.002, each clamped to its
signal's range) is the DBC's and is written nowhere else. The core's fixed-point
format is the caller's: ``frac_bits`` fractional bits (16 for Q16.16).

Valve solenoids travel as one packed integer, bit ``2*b`` the ``NO`` and bit ``2*b+1``
the ``NC`` solenoid of bogie ``b`` (0-based): ``NO1 NC1 NO2 NC2 ...`` from bit 0, the
order of the DBC's signals, independent of where they sit in the frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from cantools.database.can import Database

from can_dbc.codec import Codec, e2e_ok, shared_codec
from can_dbc.raw import RawField, message_length, raw_field, unsigned_field
from can_dbc.scaling import fixed_to_raw
from can_dbc.topology import N_BOGIES, N_WHEELSETS

_new = tuple.__new__
"""Builds a NamedTuple from a tuple without its Python-level ``__new__`` (3x faster)."""

VALVES = "ValveCommand"
STATUS = "WspStatus"
CREEP = "WspCreep"


class ValveFields(NamedTuple):
    """The fields of one ``ValveCommand`` payload."""

    bits: int
    """Packed solenoids, bit 2b = NO, 2b+1 = NC of bogie b (0-based)."""
    tick: int
    """Tick signal."""
    counter: int
    """E2E alive counter."""


class StatusRaw(NamedTuple):
    """The compared part of one ``WspStatus``, raw (Tick is compared on the command)."""

    v_est: int
    """VEst raw (0.001 m/s)."""
    modes: tuple[int, ...]
    """Mode1..ModeN, 0 OFF, 1 FILL, 2 HOLD, 3 RELEASE."""
    faults: int
    """Faults bit field as sent (bits 0..15 of the core's faults)."""


def _valve_names() -> list[str]:
    return [f"N{k}{b + 1}" for b in range(N_BOGIES) for k in "OC"]


class BoardFrames:
    """Raw values of the board's three frames, compiled once from the DBC."""

    def __init__(self, frac_bits: int, db: Database | None = None) -> None:
        self.valve_names = _valve_names()
        self.mode_names = [f"Mode{b + 1}" for b in range(N_BOGIES)]
        self.creep_names = [f"Creep{j + 1}" for j in range(N_WHEELSETS)]
        self.valve_length = message_length(VALVES, db)
        self.status_length = message_length(STATUS, db)
        self.creep_length = message_length(CREEP, db)
        self._valve_fields = [
            (f.start, f.mask) for f in (unsigned_field(VALVES, n, db) for n in self.valve_names)
        ]
        self._vc_tick = unsigned_field(VALVES, "Tick", db)
        self._vc_counter = unsigned_field(VALVES, "AliveCounter", db)
        self._st_vest = unsigned_field(STATUS, "VEst", db)
        self._st_modes = [unsigned_field(STATUS, n, db) for n in self.mode_names]
        self._st_faults = unsigned_field(STATUS, "Faults", db)
        self._st_tick = unsigned_field(STATUS, "Tick", db)
        self._creep_fields: list[RawField] = [raw_field(CREEP, n, db) for n in self.creep_names]
        self._vest = fixed_to_raw(STATUS, "VEst", frac_bits, db)
        creeps = [fixed_to_raw(CREEP, n, frac_bits, db) for n in self.creep_names]
        if not all(c.same_as(creeps[0]) for c in creeps):  # pragma: no cover - a DBC edit
            raise ValueError(f"{CREEP}: every CreepN must have the same factor and range")
        self._creep = creeps[0]
        codec = Codec(db) if db is not None else shared_codec()
        data_id = codec.data_id(VALVES)
        if data_id is None:  # pragma: no cover - a DBC edit gone wrong
            raise ValueError(f"{VALVES} must be E2E protected")
        self.valve_data_id: int = data_id

    # ---- from the core's outputs
    def valve_bits(self, no: Sequence[int], nc: Sequence[int]) -> int:
        """Packed solenoids of ``no[b]``, ``nc[b]`` (1 = energised)."""
        bits = 0
        for b in range(N_BOGIES):
            bits |= (no[b] & 1) << (2 * b) | (nc[b] & 1) << (2 * b + 1)
        return bits

    def status_raw(self, v_est: int, modes: Sequence[int], faults: int) -> StatusRaw:
        """``v_est`` in the core's fixed point; ``faults`` the core's whole bit field."""
        return _new(StatusRaw, (self._vest(v_est), tuple(modes), faults & self._st_faults.mask))

    def creep_raw(self, creep: Sequence[int]) -> tuple[int, ...]:
        """Creep per wheelset in the core's fixed point (1.0 = locked)."""
        return self._creep.many(creep)

    def tick_raw(self, tick: int) -> int:
        """A tick number as the Tick signals carry it (wrapping)."""
        return tick & self._vc_tick.mask

    # ---- signal dicts for ``Codec.encode(..., scaling=False)``
    def valve_signals(self, bits: int, tick: int) -> dict[str, int]:
        out = {n: (bits >> i) & 1 for i, n in enumerate(self.valve_names)}
        out["Tick"] = self.tick_raw(tick)
        return out

    def status_signals(self, status: StatusRaw, tick: int) -> dict[str, int]:
        out = {"VEst": status.v_est, "Faults": status.faults, "Tick": tick & self._st_tick.mask}
        for n, m in zip(self.mode_names, status.modes, strict=True):
            out[n] = m
        return out

    def creep_signals(self, creep: Sequence[int]) -> dict[str, int]:
        return dict(zip(self.creep_names, creep, strict=True))

    # ---- recorded payloads (length already checked by the caller)
    def read_valves(self, data: bytes | bytearray) -> ValveFields:
        v = int.from_bytes(data, "little")
        bits = 0
        for i, (start, mask) in enumerate(self._valve_fields):
            bits |= ((v >> start) & mask) << i
        t, c = self._vc_tick, self._vc_counter
        return _new(ValveFields, (bits, (v >> t.start) & t.mask, (v >> c.start) & c.mask))

    def read_valve_tick(self, data: bytes | bytearray) -> int:
        """Only the Tick of a ValveCommand payload."""
        return self._vc_tick.read(data)

    def valve_crc_ok(self, data: bytes | bytearray) -> bool:
        """The E2E CRC in byte 0 of a ValveCommand payload is right."""
        return e2e_ok(data, self.valve_data_id)

    def read_status(self, data: bytes | bytearray) -> StatusRaw:
        v = int.from_bytes(data, "little")
        modes = tuple([(v >> f.start) & f.mask for f in self._st_modes])
        return _new(StatusRaw, (self._st_vest.of(v), modes, self._st_faults.of(v)))

    def read_creep(self, data: bytes | bytearray) -> tuple[int, ...]:
        v = int.from_bytes(data, "little")
        out = []
        for start, mask, length, signed in self._creep_fields:
            x = (v >> start) & mask
            if signed and x >> (length - 1):
                x -= 1 << length
            out.append(x)
        return tuple(out)
