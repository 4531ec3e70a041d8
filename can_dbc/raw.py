"""Raw signal fields compiled from the DBC: a signal taken out with a shift and a mask.

``Codec.decode`` goes through cantools (about 5 us a frame). A replay at 100 000
frames/s cannot afford that, so it takes the few signals it needs straight from the
payload::

    v = int.from_bytes(data, "little")
    value = (v >> field.start) & field.mask      # then sign-extended if field.signed

The positions come from the DBC itself, once, when a field is compiled; only Intel
(little-endian) integer signals can be taken apart this way, which is what the WSP
DBC uses throughout. tests/test_replay_raw.py pins this to ``Codec.decode(scaling=False)``.
"""

from __future__ import annotations

from typing import NamedTuple

from cantools.database.can import Database, Message

from can_dbc._db import shared_database


class LayoutError(ValueError):
    """A DBC signal that a shift and a mask cannot take apart (Motorola order, float)."""


class RawField(NamedTuple):
    """Where one signal sits in the payload read as a little-endian integer."""

    start: int
    """Bit position of the signal's least significant bit (DBC start bit, Intel order)."""
    mask: int
    """``(1 << length) - 1``."""
    length: int
    """Width in bits."""
    signed: bool
    """Two's complement signal (``@1-`` in the DBC)."""

    def of(self, v: int) -> int:
        """The raw value in ``v = int.from_bytes(payload, "little")``, sign-extended."""
        x = (v >> self.start) & self.mask
        if self.signed and x >> (self.length - 1):
            x -= 1 << self.length
        return x

    def read(self, data: bytes | bytearray) -> int:
        """The raw value in one payload (``of`` on the whole payload)."""
        return self.of(int.from_bytes(data, "little"))


def message(name: str, db: Database | None = None) -> Message:
    """The DBC message ``name`` (of ``db``, default the shared ``wsp.dbc``)."""
    return (db or shared_database()).get_message_by_name(name)


def raw_field(message_name: str, signal: str, db: Database | None = None) -> RawField:
    """Compile the position of ``message_name.signal`` from the DBC."""
    sig = message(message_name, db).get_signal_by_name(signal)
    if sig.byte_order != "little_endian" or sig.is_float:
        raise LayoutError(
            f"{message_name}.{signal}: a raw field needs an Intel (little-endian) integer signal"
        )
    length = int(sig.length)
    return RawField(int(sig.start), (1 << length) - 1, length, bool(sig.is_signed))


def unsigned_field(message_name: str, signal: str, db: Database | None = None) -> RawField:
    """``raw_field``, refusing a signed signal (for the fast paths that only mask)."""
    f = raw_field(message_name, signal, db)
    if f.signed:
        raise LayoutError(f"{message_name}.{signal}: signed; this reader takes unsigned only")
    return f


def message_length(message_name: str, db: Database | None = None) -> int:
    """The DLC the DBC gives message ``message_name``, in bytes."""
    return int(message(message_name, db).length)


_PER_SECOND = {"s": 1, "ms": 1000, "us": 1_000_000}


class SyncReader:
    """The two fields of ``Sync``: the tick number and the plant time in seconds."""

    def __init__(self, db: Database | None = None) -> None:
        msg = message("Sync", db)
        self.frame_id: int = int(msg.frame_id)
        self.length: int = int(msg.length)
        self.tick_field = unsigned_field("Sync", "Tick", db)
        self.time_field = unsigned_field("Sync", "SimTime", db)
        sig = msg.get_signal_by_name("SimTime")
        unit = sig.unit or ""
        if unit not in _PER_SECOND:  # pragma: no cover - a DBC edit gone wrong
            raise LayoutError(f"Sync.SimTime: unit {unit!r} is not one of {sorted(_PER_SECOND)}")
        self._scale = sig.scale
        self._per_second = _PER_SECOND[unit]

    def tick(self, data: bytes | bytearray) -> int:
        """Sync.Tick of one payload."""
        return self.tick_field.read(data)

    def wrap_tick(self, k: int) -> int:
        """Tick number k as the Tick signal carries it (modulo its width)."""
        return k & self.tick_field.mask

    def signals(self, k: int, sim_time_s: float) -> dict[str, int]:
        """The signal values of the Sync for tick k at plant time ``sim_time_s`` (for
        ``Codec.encode``): Tick wrapped to its width, SimTime in the DBC's unit."""
        sim = int(round(sim_time_s * self._per_second / self._scale))
        return {"Tick": self.wrap_tick(k), "SimTime": sim & self.time_field.mask}

    def sim_time_s(self, data: bytes | bytearray) -> float | None:
        """Sync.SimTime of one payload in seconds; ``None`` for a payload too short."""
        if len(data) < self.length:
            return None
        return self.time_field.read(data) * self._scale / self._per_second
