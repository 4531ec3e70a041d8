"""Raw signal positions from the DBC, for decoding a frame with shifts and masks.

`Codec.decode` goes through cantools (about 5 us a frame). A replay at 100 000 frames/s
cannot afford that, so it takes the few signals it needs straight from the payload:
`value = (int.from_bytes(data, "little") >> start) & mask`. The positions come from
the DBC itself (not from constants typed here), and only Intel (little-endian)
unsigned signals are accepted, which is what the WSP DBC uses for every signal
replay reads. tests/test_replay_raw.py pins this to `Codec.decode(scaling=False)`.
"""

from __future__ import annotations

from can_dbc import Codec


class LayoutError(ValueError):
    """The DBC has a signal this raw decoder cannot take apart with a shift and mask."""


def signal_field(codec: Codec, message: str, signal: str) -> tuple[int, int]:
    """(start bit, mask) of an unsigned little-endian signal, from the DBC."""
    msg = codec.db.get_message_by_name(message)
    sig = msg.get_signal_by_name(signal)
    if sig.byte_order != "little_endian" or sig.is_signed or sig.is_float:
        raise LayoutError(f"{message}.{signal}: raw decode needs an unsigned Intel signal")
    return int(sig.start), (1 << int(sig.length)) - 1


def message_length(codec: Codec, message: str) -> int:
    return int(codec.db.get_message_by_name(message).length)
