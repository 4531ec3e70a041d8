"""The CAN contract of the WSP HIL rig: ``wsp.dbc`` and a codec built on it."""

from can_dbc._db import DBC_PATH, load_database
from can_dbc.codec import (
    AliveCounterChecker,
    BogieMode,
    Codec,
    CodecError,
    CounterCheck,
    CounterError,
    CounterStatus,
    CrcError,
    E2EError,
    FrameError,
    FrameFormatError,
    FrameLengthError,
    SignalError,
    UnknownFrameError,
    e2e_crc,
)
from can_dbc.topology import N_BOGIES, N_WHEELSETS, SYNC_PERIOD_S

__all__ = [
    "DBC_PATH",
    "N_BOGIES",
    "N_WHEELSETS",
    "SYNC_PERIOD_S",
    "AliveCounterChecker",
    "BogieMode",
    "Codec",
    "CodecError",
    "CounterCheck",
    "CounterError",
    "CounterStatus",
    "CrcError",
    "E2EError",
    "FrameError",
    "FrameFormatError",
    "FrameLengthError",
    "SignalError",
    "UnknownFrameError",
    "e2e_crc",
    "load_database",
]
