"""The replay's shift-and-mask decoding (hil.raw_layout, hil.replay) against the
codec's cantools decoding: for random raw values of every signal the replay reads,
both give the same integers, so the fast path cannot drift from the DBC."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from can_dbc import Codec
from hil.raw_layout import LayoutError, message_length, signal_field
from hil.replay import Replayer

CODEC = Codec()
REPLAYER = Replayer()
READ = {
    "EncoderReading3": ("AliveCounter", "PulseCount", "EdgeTime", "SampleTime"),
    "Sync": ("Tick",),
    "ValveCommand": ("AliveCounter", "Tick", "NO1", "NC1", "NO2", "NC2", "NO3", "NC3"),
    "WspStatus": ("VEst", "Mode1", "Mode2", "Mode3", "Faults", "Tick"),
}


def _raw_values(draw: st.DrawFn, name: str) -> dict[str, int]:
    msg = CODEC.db.get_message_by_name(name)
    values = {}
    for sig in msg.signals:
        if sig.name == "Crc":
            continue
        lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
        hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
        values[sig.name] = draw(st.integers(lo, hi))
    return values


@st.composite
def frames(draw: st.DrawFn) -> tuple[str, dict[str, int]]:
    name = draw(st.sampled_from([*READ, "WspCreep"]))
    return name, _raw_values(draw, name)


@settings(max_examples=400, deadline=None)
@given(frames())
def test_shift_and_mask_equals_cantools(frame: tuple[str, dict[str, int]]) -> None:
    name, values = frame
    data = CODEC.encode(name, values, scaling=False)
    assert len(data) == message_length(CODEC, name)
    decoded = CODEC.decode(CODEC.frame_id(name), data, scaling=False)[1]
    v = int.from_bytes(data, "little")
    if name == "WspCreep":
        for j, (start, mask, length) in enumerate(REPLAYER.f_creep):
            raw = (v >> start) & mask
            signed = raw - (1 << length) if raw >> (length - 1) else raw
            assert signed == decoded[f"Creep{j + 1}"] == values[f"Creep{j + 1}"]
        return
    for sig in READ[name]:
        start, mask = signal_field(CODEC, name, sig)
        assert (v >> start) & mask == decoded[sig] == values[sig], sig


def test_replayer_fields_are_the_dbc_positions() -> None:
    # the positions the replayer took at construction are the ones signal_field gives
    assert REPLAYER.f_count == signal_field(CODEC, "EncoderReading1", "PulseCount")
    assert REPLAYER.f_edge == signal_field(CODEC, "EncoderReading6", "EdgeTime")
    assert REPLAYER.f_vc_tick == signal_field(CODEC, "ValveCommand", "Tick")


def test_valve_bits_pack_in_bogie_order() -> None:
    values = {"NO1": 1, "NC1": 0, "NO2": 0, "NC2": 1, "NO3": 1, "NC3": 1, "Tick": 77}
    data = CODEC.encode("ValveCommand", {**values, "AliveCounter": 5}, scaling=False)
    bits, tick, counter = REPLAYER._vc_fields(data)
    # bit i: NO1, NC1, NO2, NC2, NO3, NC3
    assert bits == 0b111001 and tick == 77 and counter == 5


def test_a_signed_signal_is_refused_by_the_raw_decoder() -> None:
    with pytest.raises(LayoutError, match="WspCreep.Creep1"):
        signal_field(CODEC, "WspCreep", "Creep1")
