"""The shift-and-mask fields compiled from the DBC (can_dbc.raw, can_dbc.controller)
against the codec's cantools decoding: for random raw values of every signal the
replay reads, both give the same integers, so the fast path cannot drift from the DBC."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from can_dbc import BoardFrames, Codec, LayoutError, SyncReader, message_length, raw_field
from can_dbc.raw import unsigned_field
from firmware.fixed import Q16_SHIFT
from hil.replay import Replayer

CODEC = Codec()
BOARD = BoardFrames(Q16_SHIFT)
SYNC = SyncReader()
READ = {
    "EncoderReading3": ("AliveCounter", "PulseCount", "EdgeTime", "SampleTime"),
    "Sync": ("Tick", "SimTime"),
    "ValveCommand": ("AliveCounter", "Tick", "NO1", "NC1", "NO2", "NC2", "NO3", "NC3"),
    "WspStatus": ("VEst", "Mode1", "Mode2", "Mode3", "Faults", "Tick"),
    "WspCreep": tuple(f"Creep{j}" for j in range(1, 7)),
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
    name = draw(st.sampled_from(list(READ)))
    return name, _raw_values(draw, name)


@settings(max_examples=400, deadline=None)
@given(frames())
def test_shift_and_mask_equals_cantools(frame: tuple[str, dict[str, int]]) -> None:
    name, values = frame
    data = CODEC.encode(name, values, scaling=False)
    assert len(data) == message_length(name)
    decoded = CODEC.decode(CODEC.frame_id(name), data, scaling=False)[1]
    for sig in READ[name]:
        assert raw_field(name, sig).read(data) == decoded[sig] == values[sig], sig
    if name == "ValveCommand":
        rec = BOARD.read_valves(data)
        assert (rec.tick, rec.counter) == (values["Tick"], values["AliveCounter"])
        pulses = sum(values[f"Pulse{b + 1}"] << (6 + 2 * b) for b in range(3))
        assert rec.bits == sum(values[n] << i for i, n in enumerate(BOARD.valve_names)) + pulses
        assert BOARD.valve_crc_ok(data)
        assert not BOARD.valve_crc_ok(bytes([data[0] ^ 1]) + data[1:])
    elif name == "WspStatus":
        status = BOARD.read_status(data)
        assert status.v_est == values["VEst"] and status.faults == values["Faults"]
        assert status.modes == tuple(values[f"Mode{b}"] for b in range(1, 4))
    elif name == "WspCreep":
        assert BOARD.read_creep(data) == tuple(values[f"Creep{j}"] for j in range(1, 7))
    elif name == "Sync":
        assert SYNC.tick(data) == values["Tick"]
        assert SYNC.sim_time_s(data) == values["SimTime"] / 1000.0  # SimTime is in ms


def test_replayer_fields_are_the_dbc_positions() -> None:
    lay = Replayer().layout
    # the positions the replayer took at construction are the ones the DBC gives:
    # EncoderReadingN: PulseCount 12|12, EdgeTime 24|20; ValveCommand Tick 24|16
    assert lay.f_count == raw_field("EncoderReading1", "PulseCount") == (12, 4095, 12, False)
    assert lay.f_edge == raw_field("EncoderReading6", "EdgeTime") == (24, (1 << 20) - 1, 20, False)
    assert raw_field("ValveCommand", "Tick") == (24, 0xFFFF, 16, False)


def test_valve_bits_pack_in_bogie_order() -> None:
    values = {"NO1": 1, "NC1": 0, "NO2": 0, "NC2": 1, "NO3": 1, "NC3": 1, "Tick": 77}
    values |= {"Pulse1": 3, "Pulse2": 0, "Pulse3": 1}  # raw: 30 ms, the tick, 10 ms
    data = CODEC.encode("ValveCommand", {**values, "AliveCounter": 5}, scaling=False)
    rec = BOARD.read_valves(data)
    # bit i: NO1, NC1, NO2, NC2, NO3, NC3, then 2 bits of pulse per bogie
    word = 0b01_00_11_111001
    assert rec.bits == word and rec.tick == 77 and rec.counter == 5
    assert BOARD.valve_bits([1, 0, 1], [0, 1, 1], [30, 0, 10]) == word
    assert BOARD.valve_bits([1, 0, 1], [0, 1, 1]) == 0b111001
    assert BOARD.valve_signals(word, 77 + 65536) == values


def test_sync_time_needs_a_whole_frame() -> None:
    data = CODEC.encode("Sync", {"Tick": 3, "SimTime": 300}, scaling=False)
    assert SYNC.sim_time_s(data) == 0.3
    assert SYNC.sim_time_s(data[:5]) is None


def test_a_signed_signal_is_refused_by_the_unsigned_reader() -> None:
    assert raw_field("WspCreep", "Creep1").signed
    with pytest.raises(LayoutError, match="WspCreep.Creep1"):
        unsigned_field("WspCreep", "Creep1")
