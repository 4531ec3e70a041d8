"""The codec: round trips, E2E CRC, frame checks, alive counter supervision."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from cantools.database.can import Message
from crccheck.crc import Crc8Autosar, Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

from can_dbc import (
    AliveCounterChecker,
    Codec,
    CodecError,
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
)
from can_dbc.golden import GOLDEN_PATH, raw_range, render

CODEC = Codec()
NAMES = CODEC.message_names
PROTECTED = [n for n in NAMES if CODEC.is_protected(n)]
ENCODERS = [f"EncoderReading{n}" for n in range(1, 7)]


def message(name: str) -> Message:
    return CODEC.db.get_message_by_name(name)


def payload_signals(name: str) -> list[str]:
    """Signals a caller passes to encode (all but the codec-owned Crc)."""
    return [s.name for s in message(name).signals if s.name != "Crc"]


def raw_values(name: str, pick: str) -> dict[str, int]:
    out = {}
    for sig in payload_signals(name):
        lo, hi = raw_range(message(name), sig)
        out[sig] = {"min": lo, "max": hi, "zero": max(lo, 0)}[pick]
    return out


def bitwise_crc8(data: bytes, poly: int, init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """A textbook MSB-first CRC-8, written out bit by bit, independent of the codec."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("pick", ["min", "max", "zero"])
@pytest.mark.parametrize("name", NAMES)
def test_raw_round_trip_at_extremes(name: str, pick: str) -> None:
    values = raw_values(name, pick)
    data = Codec().encode(name, values, scaling=False)
    assert len(data) == message(name).length
    got_name, decoded = CODEC.decode(CODEC.frame_id(name), data, scaling=False)
    assert got_name == name
    crc = decoded.pop("Crc", None)
    assert decoded == values
    if CODEC.is_protected(name):
        assert crc == data[0]


def test_wrap_values_round_trip() -> None:
    for name in ENCODERS:
        signals = {"PulseCount": 4095, "EdgeTime": 2**20 - 1, "SampleTime": 2**20 - 1}
        data = CODEC.encode(name, signals, counter=15)
        _, decoded = CODEC.decode(CODEC.frame_id(name), data)
        assert decoded["PulseCount"] == 4095
        assert decoded["EdgeTime"] == decoded["SampleTime"] == 1_048_575
        assert decoded["AliveCounter"] == 15
    # the legal "nothing seen yet" reading: count 0 and edge time 0
    data = CODEC.encode("EncoderReading1", {"PulseCount": 0, "EdgeTime": 0, "SampleTime": 1}, 0)
    assert CODEC.decode(0x101, data)[1]["EdgeTime"] == 0


TYPICAL = {
    "Sync": {"Tick": 1234, "SimTime": 123_400},
    "ValveCommand": {
        "NO1": 1,
        "NC1": 0,
        "NO2": 1,
        "NC2": 1,
        "NO3": 0,
        "NC3": 0,
        "Pulse1": 30,
        "Pulse2": 0,
        "Pulse3": 10,
        "Tick": 1234,
    },
    **{n: {"PulseCount": 2047, "EdgeTime": 524_288, "SampleTime": 530_000} for n in ENCODERS},
    "WspStatus": {"VEst": 22.222, "Mode1": 2, "Mode2": 3, "Mode3": 0, "Faults": 0x8001, "Tick": 7},
    "WspCreep": {
        "Creep1": 0.0,
        "Creep2": 0.05,
        "Creep3": -0.02,
        "Creep4": 1.0,
        "Creep5": -1.024,
        "Creep6": 1.022,
    },
    "WspDiag1": {
        "Startup": 1,
        "NvmLoad": 6,
        "Logic": 1,
        **{f"Learned{n}": n % 2 for n in range(1, 7)},
        "WheelFactor1": 1.0,
        "WheelFactor2": 0.97,
        "WheelFactor3": 1.0312,
    },
    "WspDiag2": {"WheelFactor4": 0.5, "WheelFactor5": 1.49998, "WheelFactor6": 0.99991},
    "PlantTruthMotion": {"SimTime": 4_000_000_000, "VehicleSpeed": 33.333, "Distance": 16000.25},
    "PlantTruthPressure": {
        "BcPressure1": 3.8,
        "BcPressure2": 0.0,
        "BcPressure3": -0.012,
        "MbpPressure": 5.0,
    },
    "PlantTruthReservoir": {
        "AuxResPressure1": 4.95,
        "AuxResPressure2": 5.001,
        "AirConsumed": 1234.56,
        "Stopped": 1,
        "AppliedNO1": 1,
        "AppliedNC1": 0,
        "AppliedNO2": 0,
        "AppliedNC2": 1,
        "AppliedNO3": 1,
        "AppliedNC3": 1,
    },
    "PlantTruthWheels1": {
        "WheelSpeed1": 33.333,
        "WheelSpeed2": 0.0,
        "WheelSpeed3": 12.5,
        "WheelSpeed4": 65.535,
    },
    "PlantTruthWheels2": {"WheelSpeed5": 0.001, "WheelSpeed6": 30.0},
    "PlantTruthValves": {
        "LongestOutOfFill1": 4.9,
        "LongestOutOfFill2": 0.0,
        "LongestOutOfFill3": 655.35,
    },
    "PlantTruthStop": {"StopDistance": 812.345, "StopTime": 1048.575, "BrakeTime": 987.654},
}


def test_typical_covers_every_message() -> None:
    assert set(TYPICAL) == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_physical_round_trip_at_typical_values(name: str) -> None:
    data = CODEC.encode(name, TYPICAL[name])
    _, decoded = CODEC.decode(CODEC.frame_id(name), data)
    for sig, value in TYPICAL[name].items():
        scale = message(name).get_signal_by_name(sig).scale
        assert decoded[sig] == pytest.approx(value, abs=scale / 2 + 1e-12), sig


def test_typical_encoder_frame_is_exact() -> None:
    # Golden payload, derived by hand from the layout: CRC | counter 5, PulseCount 0x123,
    # EdgeTime 0x45678, SampleTime 0x9ABCD, Intel byte order.
    signals = {"PulseCount": 0x123, "EdgeTime": 0x45678, "SampleTime": 0x9ABCD}
    data = CODEC.encode("EncoderReading1", signals, counter=5)
    assert data[1:].hex() == "35127856d4bc9a"
    assert data[0] == bitwise_crc8(data[1:] + bytes([0x31]), 0x2F)


@st.composite
def raw_frame(draw: st.DrawFn) -> tuple[str, dict[str, int]]:
    name = draw(st.sampled_from(NAMES))
    values = {}
    for sig in payload_signals(name):
        lo, hi = raw_range(message(name), sig)
        values[sig] = draw(st.integers(lo, hi))
    return name, values


@settings(max_examples=500, deadline=None)
@given(raw_frame())
def test_property_round_trip_raw_and_physical(frame: tuple[str, dict[str, int]]) -> None:
    name, raw = frame
    frame_id = CODEC.frame_id(name)
    data = CODEC.encode(name, raw, scaling=False)
    _, decoded_raw = CODEC.decode(frame_id, data, scaling=False)
    decoded_raw.pop("Crc", None)
    assert decoded_raw == raw
    # the same frame from physical values
    m = message(name)
    physical = {
        k: v * m.get_signal_by_name(k).scale + m.get_signal_by_name(k).offset
        for k, v in raw.items()
    }
    assert CODEC.encode(name, physical) == data
    _, decoded = CODEC.decode(frame_id, data)
    for k, v in physical.items():
        assert decoded[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k


# --------------------------------------------------------------------------- CRC


def test_crc_check_values_of_the_spec() -> None:
    # AUTOSAR SWS CRC Library check values over "123456789".
    assert bitwise_crc8(b"123456789", 0x2F) == 0xDF  # CRC8H2F, used by Profile 2
    assert bitwise_crc8(b"123456789", 0x1D) == 0x4B  # CRC8 SAE J1850, Profile 1
    assert Crc8Autosar.calc(b"123456789") == 0xDF
    assert Crc8SaeJ1850.calc(b"123456789") == 0x4B
    # e2e_crc skips byte 0 and appends the data id: "123456789" = "12345678" + 0x39
    assert e2e_crc(b"\x00" + b"12345678", ord("9")) == 0xDF


def test_crc_of_one_frame_against_independent_computations() -> None:
    signals = {"NO1": 0, "NC1": 0, "NO2": 0, "NC2": 0, "NO3": 0, "NC3": 0, "Tick": 0}
    signals |= {"Pulse1": 0, "Pulse2": 0, "Pulse3": 0}
    data = CODEC.encode("ValveCommand", signals, counter=0)
    assert data == bytes.fromhex("3e00000000")
    covered = data[1:] + bytes([0x20])  # bytes 1..4, then data id 0x20
    assert Crc8Autosar.calc(covered) == 0x3E
    assert bitwise_crc8(covered, 0x2F) == 0x3E
    assert compute_profile2_crc(data, 0x20) == 0x3E


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=2, max_size=8), st.integers(0, 255))
def test_e2e_crc_equals_cantools_and_crccheck(payload: bytes, data_id: int) -> None:
    expected = compute_profile2_crc(payload, data_id)
    assert e2e_crc(payload, data_id) == expected
    assert Crc8Autosar.calc(payload[1:] + bytes([data_id])) == expected
    assert bitwise_crc8(payload[1:] + bytes([data_id]), 0x2F) == expected


@settings(max_examples=100, deadline=None)
@given(
    st.integers(2, 8).flatmap(
        lambda n: st.lists(
            st.tuples(st.binary(min_size=n, max_size=n), st.integers(0, 511)), min_size=1
        )
    )
)
def test_e2e_crc_rows_equals_cantools_row_by_row(rows: list[tuple[bytes, int]]) -> None:
    """The batch CRC replay uses: one row per payload, ids above 255 taken modulo 256
    as the single data-id byte Profile 2 appends."""
    width = len(rows[0][0])
    arr = np.frombuffer(b"".join(p for p, _ in rows), dtype=np.uint8).reshape(len(rows), width)
    got = e2e_crc_rows(arr, np.array([d for _, d in rows])).tolist()
    assert got == [compute_profile2_crc(p, d & 0xFF) for p, d in rows]


@pytest.mark.parametrize("name", PROTECTED)
def test_crc_detects_every_flipped_bit(name: str) -> None:
    frame_id = CODEC.frame_id(name)
    data = Codec().encode(name, raw_values(name, "max"), scaling=False)
    CODEC.decode(frame_id, data)  # the intact frame passes
    for byte in range(len(data)):
        for bit in range(8):
            bad = bytearray(data)
            bad[byte] ^= 1 << bit
            with pytest.raises(CrcError, match=name):
                CODEC.decode(frame_id, bytes(bad))


def test_crc_catches_a_frame_sent_under_another_id() -> None:
    # Same payload, different data id: a masqueraded encoder frame fails its CRC.
    signals = {"PulseCount": 100, "EdgeTime": 200, "SampleTime": 300}
    data = CODEC.encode("EncoderReading1", signals, counter=3)
    with pytest.raises(CrcError, match="EncoderReading2"):
        CODEC.decode(CODEC.frame_id("EncoderReading2"), data)


def test_data_ids() -> None:
    assert CODEC.data_id("ValveCommand") == 0x20
    assert [CODEC.data_id(n) for n in ENCODERS] == [0x31, 0x32, 0x33, 0x34, 0x35, 0x36]
    assert CODEC.data_id("Sync") is None
    assert sorted(PROTECTED) == sorted(["ValveCommand", *ENCODERS])


# --------------------------------------------------------------------------- frame checks


def test_exception_tree() -> None:
    for exc in (UnknownFrameError, FrameFormatError, FrameLengthError, CrcError, CounterError):
        assert issubclass(exc, FrameError)
    assert issubclass(FrameLengthError, FrameFormatError)
    assert issubclass(CrcError, E2EError) and issubclass(CounterError, E2EError)
    assert issubclass(E2EError, ValueError)
    assert issubclass(FrameError, CodecError) and issubclass(SignalError, CodecError)
    assert issubclass(CodecError, ValueError)


@pytest.mark.parametrize("name", NAMES)
def test_wrong_dlc_is_rejected(name: str) -> None:
    frame_id = CODEC.frame_id(name)
    data = Codec().encode(name, raw_values(name, "zero"), scaling=False)
    for bad in (data[:-1], data + b"\x00", b""):
        with pytest.raises(FrameLengthError, match=rf"0x{frame_id:03X} \({name}\)") as info:
            CODEC.decode(frame_id, bad)
        assert f"{len(bad)} data bytes" in str(info.value)
        assert info.value.arbitration_id == frame_id and info.value.name == name


def test_unknown_id_is_rejected() -> None:
    for frame_id in (0x000, 0x100, 0x107, 0x7FF):
        with pytest.raises(UnknownFrameError, match=f"0x{frame_id:03X}"):
            CODEC.decode(frame_id, bytes(8))
    with pytest.raises(UnknownFrameError):
        CODEC.message_name(0x7FF)
    assert CODEC.message_name(0x101) == "EncoderReading1"


def test_extended_remote_error_and_fd_frames_are_rejected() -> None:
    data = CODEC.encode("Sync", {"Tick": 1, "SimTime": 100})
    with pytest.raises(FrameFormatError, match="extended"):
        CODEC.decode(0x010, data, is_extended_id=True)
    with pytest.raises(FrameFormatError, match="remote"):
        CODEC.decode(0x010, data, is_remote_frame=True)
    with pytest.raises(FrameFormatError, match="error frame"):
        CODEC.decode(0x010, data, is_error_frame=True)
    with pytest.raises(FrameFormatError, match="FD"):
        CODEC.decode(0x010, data, is_fd=True)
    assert CODEC.decode(0x010, data) == ("Sync", {"Tick": 1, "SimTime": 100})


def test_can_message_helpers() -> None:
    codec = Codec()
    msg = codec.make_message("ValveCommand", TYPICAL["ValveCommand"], counter=9, timestamp=1.5)
    assert isinstance(msg, can.Message)
    assert (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.dlc) == (0x020, False, False, 5)
    assert msg.timestamp == 1.5
    name, decoded = codec.decode_message(msg)
    assert name == "ValveCommand" and decoded["AliveCounter"] == 9
    extended = can.Message(arbitration_id=0x020, data=msg.data, is_extended_id=True)
    with pytest.raises(FrameFormatError):
        codec.decode_message(extended)
    remote = can.Message(arbitration_id=0x020, is_remote_frame=True, dlc=5, is_extended_id=False)
    with pytest.raises(FrameFormatError):
        codec.decode_message(remote)


# --------------------------------------------------------------------------- encode errors


def test_encode_runs_the_alive_counter_and_wraps() -> None:
    codec = Codec()
    signals = TYPICAL["EncoderReading1"]
    counters = [codec.decode(0x101, codec.encode("EncoderReading1", signals))[1] for _ in range(18)]
    assert [d["AliveCounter"] for d in counters] == [*range(16), 0, 1]
    # counters are per message
    assert codec.decode(0x102, codec.encode("EncoderReading2", signals))[1]["AliveCounter"] == 0
    # an explicit counter continues the sequence from there
    codec.encode("EncoderReading2", signals, counter=14)
    assert codec.decode(0x102, codec.encode("EncoderReading2", signals))[1]["AliveCounter"] == 15
    # the counter may also come in the signal dict
    data = codec.encode("EncoderReading3", {**signals, "AliveCounter": 7})
    assert codec.decode(0x103, data)[1]["AliveCounter"] == 7


@pytest.mark.parametrize(
    ("name", "signals", "counter", "match"),
    [
        ("NoSuchMessage", {}, None, "NoSuchMessage"),
        ("Sync", {"Tick": 1}, None, "SimTime"),
        ("Sync", {"Tick": 1, "SimTime": 0, "Typo": 1}, None, "Typo"),
        ("Sync", {"Tick": 65536, "SimTime": 0}, None, "Tick"),
        ("WspStatus", {**TYPICAL["WspStatus"], "VEst": 65.6}, None, "VEst"),
        ("WspCreep", {**TYPICAL["WspCreep"], "Creep1": -1.03}, None, "Creep1"),
        ("Sync", {"Tick": 1, "SimTime": 0}, 3, "not E2E protected"),
        ("ValveCommand", TYPICAL["ValveCommand"], 16, "0..15"),
        ("ValveCommand", TYPICAL["ValveCommand"], -1, "0..15"),
        ("ValveCommand", {**TYPICAL["ValveCommand"], "Crc": 0}, None, "Crc"),
        ("ValveCommand", {**TYPICAL["ValveCommand"], "AliveCounter": 2}, 3, "counter=3"),
    ],
)
def test_encode_errors(name: str, signals: dict, counter: int | None, match: str) -> None:
    with pytest.raises(SignalError, match=match):
        Codec().encode(name, signals, counter)


# --------------------------------------------------------------------------- alive counter


def test_alive_counter_sequence() -> None:
    checker = AliveCounterChecker()
    statuses = [checker.update("EncoderReading1", c).status for c in [14, 15, 0, 1, 1, 2]]
    assert statuses == [
        CounterStatus.INITIAL,
        CounterStatus.OK,
        CounterStatus.OK,  # wraps 15 -> 0
        CounterStatus.OK,
        CounterStatus.REPEATED,
        CounterStatus.OK,
    ]
    assert checker.last("EncoderReading1") == 2
    # another message is supervised on its own
    assert checker.update("EncoderReading2", 9).status is CounterStatus.INITIAL


def test_alive_counter_skips() -> None:
    strict = AliveCounterChecker()
    strict.update("ValveCommand", 3)
    result = strict.update("ValveCommand", 5)
    assert (result.status, result.lost, result.previous, result.ok) == (
        CounterStatus.WRONG_SEQUENCE,
        1,
        3,
        False,
    )
    # resynchronised on the new counter
    assert strict.update("ValveCommand", 6).status is CounterStatus.OK
    tolerant = AliveCounterChecker(max_delta=3)
    tolerant.update("ValveCommand", 14)
    result = tolerant.update("ValveCommand", 1)  # 15, 0 lost
    assert (result.status, result.lost, result.ok) == (CounterStatus.OK_SOME_LOST, 2, True)
    assert tolerant.update("ValveCommand", 5).status is CounterStatus.WRONG_SEQUENCE


def test_alive_counter_check_raises_with_a_clear_message() -> None:
    checker = AliveCounterChecker()
    assert checker.check("EncoderReading4", 0, arbitration_id=0x104).ok
    with pytest.raises(CounterError, match=r"0x104 \(EncoderReading4\).*repeated: 0 -> 0"):
        checker.check("EncoderReading4", 0, arbitration_id=0x104)
    with pytest.raises(CounterError, match=r"EncoderReading4.*jumped \(3 frames lost"):
        checker.check("EncoderReading4", 4)
    assert checker.check("EncoderReading4", 5).status is CounterStatus.OK


def test_alive_counter_reset_and_arguments() -> None:
    checker = AliveCounterChecker()
    checker.update("A", 1)
    checker.update("B", 1)
    checker.reset("A")
    assert checker.update("A", 9).status is CounterStatus.INITIAL
    assert checker.update("B", 1).status is CounterStatus.REPEATED
    checker.reset()
    assert checker.last("B") is None
    with pytest.raises(ValueError):
        checker.update("A", 16)
    for bad in (0, 15):
        with pytest.raises(ValueError):
            AliveCounterChecker(max_delta=bad)


def test_codec_and_checker_together_over_a_stream() -> None:
    sender, receiver, checker = Codec(), Codec(), AliveCounterChecker()
    frames = [sender.make_message("EncoderReading6", TYPICAL["EncoderReading6"]) for _ in range(40)]
    del frames[20]  # one frame lost on the bus
    results = []
    for msg in frames:
        name, signals = receiver.decode_message(msg)
        results.append(checker.update(name, int(signals["AliveCounter"])).status)
    assert results.count(CounterStatus.WRONG_SEQUENCE) == 1
    assert results[20] is CounterStatus.WRONG_SEQUENCE
    assert results.count(CounterStatus.OK) == 37  # 39 frames: 1 initial, 1 jump


# --------------------------------------------------------------------------- golden


def test_golden_frames_file_is_up_to_date() -> None:
    assert GOLDEN_PATH.read_text(encoding="ascii") == render()


def test_golden_frames_command_writes_where_told_and_says_why_it_cannot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from can_dbc.golden import main

    out = tmp_path / "g.txt"
    assert main([str(out)]) == 0 and out.read_text(encoding="ascii") == render()
    assert main([str(tmp_path / "no-such-dir" / "g.txt")]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "no-such-dir" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exc:  # --help prints usage; it writes no file
        main(["--help"])
    assert exc.value.code == 0 and not (Path.cwd() / "--help").exists()


def test_golden_frames_decode() -> None:
    for line in GOLDEN_PATH.read_text(encoding="ascii").splitlines():
        if line.startswith("#"):
            continue
        name, frame_id, dlc, hexdata, *fields = line.split()
        data = bytes.fromhex(hexdata)
        assert len(data) == int(dlc)
        got, decoded = CODEC.decode(int(frame_id, 16), data, scaling=False)
        assert got == name
        assert {k: int(v) for k, v in (f.split("=") for f in fields)} == {
            k: v for k, v in decoded.items() if k != "Crc"
        }
