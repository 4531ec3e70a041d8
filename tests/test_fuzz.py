"""Fuzzing the firmware's receive path and the decoders.

- 100 000 random and malformed frames (wrong DLC, unknown ids, extended ids, error and
  remote frames, bad CRC, repeated alive counters, random payloads on every id) go
  into ``firmware.process.FirmwareNode`` over python-can's virtual bus, with a Sync
  every 100 frames: nothing raises, and no valve is ever energised, since none of it is
  valid data.
- Hypothesis throws arbitrary frames at the codec's decoder: it raises FrameError (or
  returns a decoded frame), nothing else.
(The real-process flood runs in the UML fault campaign: tests/test_faults.py.)
"""

from __future__ import annotations

import random

import can
from hypothesis import given, settings
from hypothesis import strategies as hs

from can_dbc import Codec, FrameError
from firmware.board import Board
from firmware.calibration import load_calibration
from firmware.process import FirmwareNode
from hil.gateway import FloodGenerator

N_FRAMES = 100_000
CODEC = Codec()


def _invalid_frames(rng: random.Random, codec: Codec) -> list[can.Message]:
    """A mix of frames none of which may be taken as an encoder reading."""
    flood = FloodGenerator(codec, rng)
    enc_ids = flood.encoder_ids
    good = codec.make_message(
        "EncoderReading1", {"PulseCount": 5, "EdgeTime": 7, "SampleTime": 9}, scaling=False
    )
    frames = []
    for i in range(N_FRAMES):
        r = i % 5
        if r < 3:
            frames.append(flood.frame())
        elif r == 3:  # random payload on an encoder id, CRC forced wrong
            data = bytearray(rng.randbytes(8))
            name = f"EncoderReading{enc_ids.index(rng.choice(enc_ids)) + 1}"
            msg = codec.make_message(
                name, {"PulseCount": 1, "EdgeTime": 2, "SampleTime": 3}, scaling=False
            )
            data[0] = msg.data[0] ^ rng.randrange(1, 256)
            data[1:] = msg.data[1:] if rng.random() < 0.5 else data[1:]
            frames.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                                      is_extended_id=False))  # fmt: skip
        else:  # a replay of one valid frame: only its first copy is fresh
            frames.append(good)
    return frames


def test_firmware_node_survives_100000_malformed_frames_without_actuating() -> None:
    rng = random.Random(20240607)
    codec = Codec()
    frames = _invalid_frames(rng, codec)
    bus = can.Bus(interface="virtual", channel="fuzz", receive_own_messages=False)
    listener = can.Bus(interface="virtual", channel="fuzz")
    try:
        node = FirmwareNode(bus, Board(load_calibration()))
        valve_id = codec.frame_id("ValveCommand")
        ticks = 0
        for i, msg in enumerate(frames):
            node.handle(msg)
            if i % 100 == 99:
                tick = node.handle(
                    codec.make_message("Sync", {"Tick": ticks, "SimTime": ticks * 100})
                )
                assert tick == ticks
                node.tick(tick)
                ticks += 1
        assert node.frames_in == N_FRAMES + ticks
        assert sum(node.rejected.values()) >= N_FRAMES * 0.6
        # Every ValveCommand the node sent: all solenoids de-energised.
        commands = 0
        while True:
            m = listener.recv(0.0)
            if m is None:
                break
            if m.arbitration_id == valve_id:
                _, sig = codec.decode_message(m, scaling=False)
                assert all(sig[f"N{c}{b}"] == 0 for c in "OC" for b in (1, 2, 3)), sig
                commands += 1
        assert commands == ticks == N_FRAMES // 100
        assert node.board.outputs.no_cmd == [0, 0, 0]
        assert node.board.outputs.nc_cmd == [0, 0, 0]
    finally:
        bus.shutdown()
        listener.shutdown()


frame_st = hs.builds(
    lambda aid, ext, rtr, err, data: can.Message(
        arbitration_id=aid if ext else aid & 0x7FF,
        is_extended_id=ext,
        is_remote_frame=rtr,
        is_error_frame=err,
        data=b"" if rtr else data,
        dlc=len(data) if not rtr else 8,
    ),
    hs.one_of(hs.integers(0, 0x7FF), hs.sampled_from([16, 32, 257, 262, 512]),
              hs.integers(0, (1 << 29) - 1)),
    hs.booleans(),
    hs.booleans(),
    hs.booleans(),
    hs.binary(max_size=8),
)  # fmt: skip


@settings(max_examples=1000, deadline=None)
@given(frame_st)
def test_decoder_raises_only_frame_errors(msg: can.Message) -> None:
    codec = CODEC
    try:
        name, sig = codec.decode_message(msg, scaling=False)
    except FrameError:
        return
    assert name in codec.message_names
    assert isinstance(sig, dict)


@settings(max_examples=300, deadline=None)
@given(hs.lists(frame_st, min_size=1, max_size=40), hs.integers(0, 0xFFFF))
def test_node_handle_never_raises(frames: list[can.Message], tick: int) -> None:
    bus = can.Bus(interface="virtual", channel="fuzz-h")
    try:
        node = FirmwareNode(bus, Board(load_calibration()))
        for msg in frames:
            node.handle(msg)
        node.tick(tick)
        assert node.stop is False
    finally:
        bus.shutdown()
