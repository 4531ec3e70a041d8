"""The frames the controller board sends, from its fixed-point outputs and back.

``WSP_BOARD`` sends ``ValveCommand``, ``WspStatus`` and ``WspCreep`` once per tick, and
its diagnostics (``WspDiag1``, ``WspDiag2``: learned wheel factors, learned bits, the
NVM load result, the logic) at power-up and every ``diag_every_ticks`` ticks. The
firmware process encodes them from the core's outputs and the replay computes the
same raw values to compare with a recording; both go through ``BoardFrames``, so the
scaling (``VEst`` in 0.001 m/s, ``CreepN`` in steps of 0.002, ``WheelFactorN`` in
2**-16 from 0.5, each clamped to its signal's range) is the DBC's and is written
nowhere else. The core's fixed-point format is the caller's: ``frac_bits``
fractional bits (16 for Q16.16), ``factor_frac_bits`` for the wheel factors.

A valve command travels as one packed integer, the valve word: bit ``2*b`` the ``NO``
and bit ``2*b+1`` the ``NC`` solenoid of bogie ``b`` (0-based), ``NO1 NC1 NO2 NC2 ...``
from bit 0, the order of the DBC's signals; then from bit ``2*N_BOGIES`` each bogie's
``PulseN`` raw value, ``PULSE_BITS`` bits per bogie in bogie order; independent of
where the signals sit in the frame. ``PulseN`` is in ms (``pulse_step_ms`` per raw
count): 0 for a command that lasts the whole tick, else how long the fill or release
lasts before the bogie holds (the plant's valve driver, plant_sim.valve_driver).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import NamedTuple

from cantools.database.can import Database

from can_dbc._db import shared_database
from can_dbc.codec import Codec, e2e_ok, shared_codec
from can_dbc.raw import RawField, message, message_length, raw_field, unsigned_field
from can_dbc.scaling import fixed_to_raw, raw_to_fixed
from can_dbc.topology import N_BOGIES, N_WHEELSETS

_new = tuple.__new__
"""Builds a NamedTuple from a tuple without its Python-level ``__new__`` (3x faster)."""

VALVES = "ValveCommand"
STATUS = "WspStatus"
CREEP = "WspCreep"


class ValveFields(NamedTuple):
    """The fields of one ``ValveCommand`` payload."""

    bits: int
    """The valve word: bit 2b = NO, 2b+1 = NC of bogie b (0-based), then the PulseN raw
    values (module doc)."""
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


class DiagRaw(NamedTuple):
    """The board's diagnostics (both ``WspDiagN`` frames of one instant), raw."""

    startup: int
    """1 for the frames sent at power-up (the factors as loaded), else 0."""
    nvm_load: int
    """NvmLoad code (``BoardFrames.nvm_code`` of a name of the DBC's value table)."""
    logic: int
    """Logic code (``BoardFrames.logic_code``)."""
    learned: int
    """Learned bits, bit j = wheelset j (0-based)."""
    factors: tuple[int, ...]
    """WheelFactor1..N raw."""


class DiagFields(NamedTuple):
    """What one recorded ``WspDiagN`` payload carries (None: not in that message)."""

    startup: int | None
    nvm_load: int | None
    logic: int | None
    learned: int | None
    """Learned bits of the wheelsets this message carries, bit j = wheelset j."""
    factors: dict[int, int]
    """0-based wheelset -> raw WheelFactor, for the factors this message carries."""


DIAG_STATUS = ("Startup", "NvmLoad", "Logic")


def diag_messages(db: Database | None = None) -> tuple[str, ...]:
    """The diagnostic messages ``WspDiag1..N`` in order (sent together)."""
    names = [m.name for m in (db or shared_database()).messages]
    found = sorted((int(m.group(1)), n) for n in names if (m := re.fullmatch(r"WspDiag(\d+)", n)))
    return tuple(n for _, n in found)


def _valve_names() -> list[str]:
    return [f"N{k}{b + 1}" for b in range(N_BOGIES) for k in "OC"]


PULSE_BITS = 2
"""Width of each bogie's ``PulseN`` in the valve word (the DBC's signal length; checked)."""

SOLENOID_BITS = 2 * N_BOGIES
"""The valve word's solenoid bits, below the pulses."""


def valve_solenoids(bits: int) -> int:
    """The solenoid bits of a valve word (NO1 NC1 NO2 NC2 NO3 NC3)."""
    return bits & ((1 << SOLENOID_BITS) - 1)


def valve_pulse_raw(bits: int, b: int) -> int:
    """Bogie b's ``PulseN`` raw value in a valve word."""
    return (bits >> (SOLENOID_BITS + PULSE_BITS * b)) & ((1 << PULSE_BITS) - 1)


def pulse_step_ms(db: Database | None = None) -> int:
    """The ms of one ``PulseN`` raw count (the DBC's factor; every PulseN the same)."""
    steps = {message(VALVES, db).get_signal_by_name(f"Pulse{b + 1}").scale for b in range(N_BOGIES)}
    if len(steps) != 1:  # pragma: no cover - a DBC edit
        raise ValueError(f"{VALVES}: every PulseN must have the same factor")
    step = steps.pop()
    if step != int(step) or step <= 0:  # pragma: no cover - a DBC edit
        raise ValueError(f"{VALVES}: PulseN's factor must be a whole number of ms")
    return int(step)


def pulse_max_ms(db: Database | None = None) -> int:
    """The longest pulse ``PulseN`` carries, in ms."""
    return pulse_step_ms(db) * ((1 << PULSE_BITS) - 1)


class BoardFrames:
    """Raw values of the board's three frames, compiled once from the DBC."""

    def __init__(
        self, frac_bits: int, db: Database | None = None, factor_frac_bits: int | None = None
    ) -> None:
        self.valve_names = _valve_names()
        self.pulse_names = [f"Pulse{b + 1}" for b in range(N_BOGIES)]
        self.pulse_step_ms = pulse_step_ms(db)
        self.mode_names = [f"Mode{b + 1}" for b in range(N_BOGIES)]
        self.creep_names = [f"Creep{j + 1}" for j in range(N_WHEELSETS)]
        self.valve_length = message_length(VALVES, db)
        self.status_length = message_length(STATUS, db)
        self.creep_length = message_length(CREEP, db)
        self._valve_fields = [
            (f.start, f.mask) for f in (unsigned_field(VALVES, n, db) for n in self.valve_names)
        ]
        self._pulse_fields = [
            (f.start, f.mask) for f in (unsigned_field(VALVES, n, db) for n in self.pulse_names)
        ]
        if any(m != (1 << PULSE_BITS) - 1 for _, m in self._pulse_fields):  # pragma: no cover
            raise ValueError(f"{VALVES}: every PulseN must be {PULSE_BITS} bits wide")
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
        self._init_diag(db, frac_bits if factor_frac_bits is None else factor_frac_bits)

    def _init_diag(self, db: Database | None, factor_frac_bits: int) -> None:
        """Where each diagnostic signal sits, in which ``WspDiagN``; the factor scaling."""
        self.diag_names = diag_messages(db)
        if not self.diag_names:  # pragma: no cover - a DBC edit gone wrong
            raise ValueError("wsp.dbc has no WspDiagN message")
        self.diag_lengths = {n: message_length(n, db) for n in self.diag_names}
        where: dict[str, tuple[str, RawField]] = {}
        for name in self.diag_names:
            for s in message(name, db).signals:
                where[s.name] = (name, unsigned_field(name, s.name, db))
        self.factor_names = [f"WheelFactor{j + 1}" for j in range(N_WHEELSETS)]
        self.learned_names = [f"Learned{j + 1}" for j in range(N_WHEELSETS)]
        missing = [
            n for n in (*DIAG_STATUS, *self.factor_names, *self.learned_names) if n not in where
        ]
        if missing:  # pragma: no cover - a DBC edit gone wrong
            raise ValueError(f"the WspDiagN messages lack {', '.join(missing)}")
        self._diag_where = where
        # per message: (signal, field) in DBC order, for reading a payload
        self._diag_fields = {
            name: [(s.name, where[s.name][1]) for s in message(name, db).signals]
            for name in self.diag_names
        }
        self._diag_ids = {name: message(name, db).frame_id for name in self.diag_names}
        to_raw = [fixed_to_raw(where[n][0], n, factor_frac_bits, db) for n in self.factor_names]
        if not all(c.same_as(to_raw[0]) for c in to_raw):  # pragma: no cover - a DBC edit
            raise ValueError("every WheelFactorN must have the same factor and range")
        self._factor = to_raw[0]
        self._factor_back = raw_to_fixed(
            where[self.factor_names[0]][0], self.factor_names[0], factor_frac_bits, db
        )
        first = message(self.diag_names[0], db)
        sync_ms = int(message("Sync", db).cycle_time or 0)
        diag_ms = int(first.cycle_time or 0)
        if sync_ms <= 0 or diag_ms % sync_ms or diag_ms < sync_ms:  # pragma: no cover
            raise ValueError(f"{first.name}: its cycle time must be a whole number of Sync periods")
        self.diag_every_ticks: int = diag_ms // sync_ms
        """The diagnostics go out after every this many ticks (10: 1 s at 100 ms)."""
        self._nvm_codes = self._choices(where["NvmLoad"][0], "NvmLoad", db)
        self._logic_codes = self._choices(where["Logic"][0], "Logic", db)

    @staticmethod
    def _choices(message_name: str, signal: str, db: Database | None) -> dict[str, int]:
        choices = message(message_name, db).get_signal_by_name(signal).choices
        return {str(label): int(code) for code, label in (choices or {}).items()}

    # ---- the diagnostics
    @property
    def nvm_load_names(self) -> tuple[str, ...]:
        """The names of the NvmLoad value table, in code order."""
        return tuple(sorted(self._nvm_codes, key=self._nvm_codes.__getitem__))

    def nvm_code(self, name: str) -> int:
        """The NvmLoad code of ``name`` (a label of the DBC's value table, e.g. LOADED)."""
        try:
            return self._nvm_codes[name]
        except KeyError:
            raise ValueError(
                f"NvmLoad has no value {name!r}; it has {self.nvm_load_names}"
            ) from None

    def nvm_name(self, code: int) -> str:
        """The label of NvmLoad code ``code`` (``?N`` for a code the table lacks)."""
        return next((n for n, c in self._nvm_codes.items() if c == code), f"?{code}")

    def logic_code(self, name: str) -> int:
        """The Logic code of a calibration's logic mode (``paper`` or ``adaptive``)."""
        try:
            return self._logic_codes[name.upper()]
        except KeyError:
            raise ValueError(f"Logic has no value {name.upper()!r}") from None

    def logic_name(self, code: int) -> str | None:
        """The logic mode (lower case) of Logic code ``code``; None for an unknown code."""
        return next((n.lower() for n, c in self._logic_codes.items() if c == code), None)

    def diag_due(self, ticks: int) -> bool:
        """The diagnostics go out after the tick that makes ``ticks`` ticks since start."""
        return ticks > 0 and ticks % self.diag_every_ticks == 0

    def diag_raw(
        self,
        startup: int,
        nvm_load: int,
        logic: int,
        learned: Sequence[int],
        factors: Sequence[int],
    ) -> DiagRaw:
        """``learned[j]`` nonzero for a learned wheelset; ``factors`` in the core's
        fixed point (``factor_frac_bits``); the codes from ``nvm_code``/``logic_code``."""
        bits = 0
        for j in range(N_WHEELSETS):
            if learned[j]:
                bits |= 1 << j
        return _new(DiagRaw, (startup & 1, nvm_load, logic, bits, self._factor.many(factors)))

    def factor_on_wire(self, factor: int) -> int:
        """A fixed-point factor as the diagnostics carry it: rounded to the signal's
        resolution and clamped to its range, back in the core's fixed point."""
        return self._factor_back(self._factor(factor))

    def factor_fixed(self, raw: int) -> int:
        """A WheelFactor raw value in the core's fixed point (exact when
        ``factors_exact``: the DBC's 2**-16 and the core's format agree)."""
        return self._factor_back(raw)

    @property
    def factors_exact(self) -> bool:
        """Every WheelFactor raw value is one fixed-point factor exactly, both ways."""
        return self._factor_back.exact

    def diag_signals(self, d: DiagRaw) -> dict[str, dict[str, int]]:
        """Per ``WspDiagN`` message, the raw signal dict for ``Codec.encode``."""
        values: dict[str, int] = {"Startup": d.startup, "NvmLoad": d.nvm_load, "Logic": d.logic}
        for j in range(N_WHEELSETS):
            values[self.learned_names[j]] = (d.learned >> j) & 1
            values[self.factor_names[j]] = d.factors[j]
        return {
            name: {s: values[s] for s, _f in self._diag_fields[name]} for name in self.diag_names
        }

    def diag_message_at(self, arbitration_id: int) -> str | None:
        """The WspDiagN message with this id, or None."""
        return next((n for n, i in self._diag_ids.items() if i == arbitration_id), None)

    def read_diag(self, message_name: str, data: bytes | bytearray) -> DiagFields:
        """The fields of one recorded ``WspDiagN`` payload (length checked by the caller)."""
        v = int.from_bytes(data, "little")
        got: dict[str, int] = {s: f.of(v) for s, f in self._diag_fields[message_name]}
        learned: int | None = None
        factors: dict[int, int] = {}
        for j in range(N_WHEELSETS):
            if self.learned_names[j] in got:
                learned = (learned or 0) | (got[self.learned_names[j]] << j)
            if self.factor_names[j] in got:
                factors[j] = got[self.factor_names[j]]
        return DiagFields(
            got.get("Startup"), got.get("NvmLoad"), got.get("Logic"), learned, factors
        )

    def read_diag_signals(self, message_name: str, data: bytes | bytearray) -> dict[str, int]:
        """Every raw signal of one recorded ``WspDiagN`` payload (as ``diag_signals``)."""
        v = int.from_bytes(data, "little")
        return {s: f.of(v) for s, f in self._diag_fields[message_name]}

    def join_diag(self, parts: Sequence[DiagFields]) -> DiagRaw | None:
        """The frames of one instant (one of each ``WspDiagN``) as one ``DiagRaw``;
        None when a field is missing."""
        startup = nvm = logic = learned = None
        factors: dict[int, int] = {}
        for p in parts:
            startup = p.startup if p.startup is not None else startup
            nvm = p.nvm_load if p.nvm_load is not None else nvm
            logic = p.logic if p.logic is not None else logic
            learned = p.learned if p.learned is not None else learned
            factors.update(p.factors)
        if None in (startup, nvm, logic, learned) or len(factors) != N_WHEELSETS:
            return None
        assert startup is not None and nvm is not None and logic is not None
        assert learned is not None
        return _new(
            DiagRaw, (startup, nvm, logic, learned, tuple(factors[j] for j in range(N_WHEELSETS)))
        )

    # ---- from the core's outputs
    def valve_bits(
        self, no: Sequence[int], nc: Sequence[int], pulse_ms: Sequence[int] | None = None
    ) -> int:
        """The valve word of ``no[b]``, ``nc[b]`` (1 = energised) and ``pulse_ms[b]`` (ms,
        0 = the whole tick; a multiple of ``pulse_step_ms`` up to ``pulse_max_ms``, as
        the calibration ensures; more saturates)."""
        bits = 0
        top = (1 << PULSE_BITS) - 1
        for b in range(N_BOGIES):
            bits |= (no[b] & 1) << (2 * b) | (nc[b] & 1) << (2 * b + 1)
            if pulse_ms is not None:
                raw = min(top, max(0, pulse_ms[b]) // self.pulse_step_ms)
                bits |= raw << (SOLENOID_BITS + PULSE_BITS * b)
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
        for b, n in enumerate(self.pulse_names):
            out[n] = valve_pulse_raw(bits, b)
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
        for b, (start, mask) in enumerate(self._pulse_fields):
            bits |= ((v >> start) & mask) << (SOLENOID_BITS + PULSE_BITS * b)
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
