"""The CAN contract of the WSP HIL rig: ``wsp.dbc`` and what is compiled from it.

``codec`` encodes and decodes frames with E2E protection; ``raw`` compiles signal
positions for shift-and-mask reading; ``scaling`` turns fixed-point values into raw
signal values; ``controller`` holds the board's frames; ``nodes`` the message
groups by sender and receiver; ``topology`` the wheelset and bogie counts and the tick.
"""

from can_dbc._db import DBC_PATH, load_database, shared_database
from can_dbc.codec import (
    CRC_BYTE,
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
    e2e_crc_rows,
    e2e_ok,
    shared_codec,
)
from can_dbc.controller import (
    BoardFrames,
    DiagFields,
    DiagRaw,
    StatusRaw,
    ValveFields,
    diag_messages,
    pulse_max_ms,
    pulse_step_ms,
    valve_pulse_raw,
    valve_solenoids,
)
from can_dbc.nodes import PLANT, RECORDER, WSP_BOARD, protected, received_by, sent_by
from can_dbc.raw import LayoutError, RawField, SyncReader, message_length, raw_field
from can_dbc.topology import ENCODER_MESSAGES, N_BOGIES, N_WHEELSETS, SYNC_PERIOD_S

__all__ = [
    "CRC_BYTE",
    "DBC_PATH",
    "ENCODER_MESSAGES",
    "N_BOGIES",
    "N_WHEELSETS",
    "PLANT",
    "RECORDER",
    "SYNC_PERIOD_S",
    "WSP_BOARD",
    "AliveCounterChecker",
    "BoardFrames",
    "BogieMode",
    "Codec",
    "CodecError",
    "CounterCheck",
    "CounterError",
    "CounterStatus",
    "CrcError",
    "DiagFields",
    "DiagRaw",
    "E2EError",
    "FrameError",
    "FrameFormatError",
    "FrameLengthError",
    "LayoutError",
    "RawField",
    "SignalError",
    "StatusRaw",
    "SyncReader",
    "UnknownFrameError",
    "ValveFields",
    "diag_messages",
    "pulse_max_ms",
    "pulse_step_ms",
    "valve_pulse_raw",
    "valve_solenoids",
    "e2e_crc",
    "e2e_crc_rows",
    "e2e_ok",
    "load_database",
    "message_length",
    "protected",
    "raw_field",
    "received_by",
    "sent_by",
    "shared_codec",
    "shared_database",
]
