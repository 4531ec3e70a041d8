"""What the DBC says about the rig's shape and its clock.

These are read from ``wsp.dbc`` once, at import, so that nothing above ``can_dbc``
types them again: the number of wheelsets is the number of ``EncoderReadingN``
messages, the number of bogies the number of ``NOn``/``NCn`` valve pairs in
``ValveCommand``, and the tick period the ``GenMsgCycleTime`` of ``Sync`` (the
board's 10 Hz tick, in the DBC in milliseconds).

The controller core keeps its own ``N_WHEELSETS`` (``firmware.state``): the core is
portable and must not depend on the wire format; a test holds the two equal.
"""

from __future__ import annotations

import re

from can_dbc._db import shared_database


def _numbered(names: list[str], pattern: str) -> tuple[str, ...]:
    """The names matching ``pattern`` (one group: the number), ordered 1..N."""
    found = sorted((int(m.group(1)), n) for n in names if (m := re.fullmatch(pattern, n)))
    numbers = [k for k, _ in found]
    if numbers != list(range(1, len(found) + 1)):  # pragma: no cover - a DBC edit gone wrong
        raise ValueError(f"wsp.dbc: {pattern} must be numbered 1..N without gaps, got {numbers}")
    return tuple(n for _, n in found)


_db = shared_database()
ENCODER_MESSAGES: tuple[str, ...] = _numbered(
    [m.name for m in _db.messages], r"EncoderReading(\d+)"
)
"""The encoder reading messages in wheelset order: index j is wheelset j + 1."""
N_WHEELSETS: int = len(ENCODER_MESSAGES)
"""Wheelsets on the wagon: one ``EncoderReadingN`` message each."""
N_BOGIES: int = len(
    _numbered([s.name for s in _db.get_message_by_name("ValveCommand").signals], r"NO(\d+)")
)
"""Bogies on the wagon: one ``NOn``/``NCn`` valve pair each in ``ValveCommand``."""
SYNC_PERIOD_S: float = int(_db.get_message_by_name("Sync").cycle_time or 0) / 1000.0
"""The tick period in seconds: the cycle time of ``Sync`` (100 ms)."""
if SYNC_PERIOD_S <= 0:  # pragma: no cover - a DBC edit gone wrong
    raise ValueError("wsp.dbc: Sync needs a GenMsgCycleTime attribute (the tick period in ms)")
del _db
