"""The C board glue, E2E code and generated codecs against the Python firmware.

``build/port/board/libwsp_board.so`` (firmware/c/linux/linux.mk: wsp_board.c,
can_dbc/c/wsp_e2e.c, cantools' generated codec and the C core, with a HAL that
records what it is asked: firmware/c/linux/wsp_hal_record.c) is driven through
ctypes with the same frames as ``firmware.process.FirmwareNode`` on the Python
board; what each sends, the solenoids it sets and what it rejects must be the same.
The references are the Python codec (``can_dbc``) and process, never numbers taken
from the C side.
"""

from __future__ import annotations

import ctypes
import dataclasses
import gzip
import random
import subprocess
from pathlib import Path
from typing import Any

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from can_dbc import ENCODER_MESSAGES, AliveCounterChecker, Codec, e2e_crc
from can_dbc.codec import COUNTER_MODULO, CounterStatus
from can_dbc.controller import CREEP, STATUS, BoardFrames, valve_pulse_raw, valve_solenoids
from can_dbc.golden import GOLDEN_PATH
from can_dbc.scaling import FixedToRaw, fixed_to_raw
from firmware import nvm
from firmware.board import Board
from firmware.c_core import consts_of
from firmware.calibration import Calibration, load_calibration
from firmware.core import init
from firmware.fixed import Q16_SHIFT, WHEEL_FACTOR_ONE, WHEEL_FACTOR_SHIFT
from firmware.process import ENCODER_COUNTER_MAX_DELTA, FirmwareNode

ROOT = Path(__file__).resolve().parent.parent
LIB = ROOT / "build" / "port" / "board" / "libwsp_board.so"
TRACE = ROOT / "tests" / "data" / "paper-degraded-loaded_lockstep.log.gz"

FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD = 1, 2, 4, 8  # wsp_hal.h
RX_IGNORED, RX_ENCODER, RX_SYNC, RX_REJECTED = 0, 1, 2, 3  # wsp_board.h
REJECT_KINDS = 6
HAL_SEND_GONE = -2
FRAMES = BoardFrames(Q16_SHIFT, factor_frac_bits=WHEEL_FACTOR_SHIFT)


class Frame(ctypes.Structure):
    _fields_ = [
        ("id", ctypes.c_uint32),
        ("dlc", ctypes.c_uint8),
        ("flags", ctypes.c_uint8),
        ("data", ctypes.c_uint8 * 8),
    ]


class Counter(ctypes.Structure):
    _fields_ = [("last", ctypes.c_uint8), ("seen", ctypes.c_uint8)]


@pytest.fixture(scope="module")
def lib() -> Any:
    target = str(LIB.relative_to(ROOT))
    done = subprocess.run(
        ["make", "--no-print-directory", "-s", target],
        cwd=ROOT, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    so = ctypes.CDLL(str(LIB))
    so.wsp_rec_board.restype = ctypes.c_void_p
    so.wsp_board_on_frame.argtypes = [ctypes.c_void_p, ctypes.POINTER(Frame),
                                      ctypes.POINTER(ctypes.c_uint16)]  # fmt: skip
    so.wsp_board_tick_at.argtypes = [ctypes.c_void_p, ctypes.c_uint16]
    so.wsp_board_tick.argtypes = [ctypes.c_void_p]
    so.wsp_board_safe_state.argtypes = [ctypes.c_void_p]
    so.wsp_board_rt_start.argtypes = [ctypes.c_void_p]
    so.wsp_board_rt_deadline_us.argtypes = [ctypes.c_void_p]
    so.wsp_board_rt_deadline_us.restype = ctypes.c_uint64
    so.wsp_board_rt_poll.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32)]
    so.wsp_rec_take.argtypes = [ctypes.POINTER(Frame), ctypes.c_uint]
    so.wsp_rec_take.restype = ctypes.c_uint
    so.wsp_rec_set_time_us.argtypes = [ctypes.c_uint64]
    so.wsp_rec_rejected.restype = ctypes.c_uint32
    so.wsp_rec_overruns.restype = ctypes.c_uint32
    so.wsp_rec_ticks.restype = ctypes.c_uint32
    so.wsp_rec_valves.restype = ctypes.c_uint8
    so.wsp_rec_pulse_ms.argtypes = [ctypes.c_uint]
    so.wsp_rec_pulse_ms.restype = ctypes.c_uint8
    so.wsp_rec_init_consts.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
    so.wsp_rec_bus_gone.restype = ctypes.c_uint8
    so.wsp_board_reject_name.restype = ctypes.c_char_p
    so.wsp_e2e_crc.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint8]
    so.wsp_e2e_crc.restype = ctypes.c_uint8
    so.wsp_e2e_counter_update.argtypes = [ctypes.POINTER(Counter), ctypes.c_uint8,
                                          ctypes.c_uint8]  # fmt: skip
    return so


# --------------------------------------------------------------------------- E2E


def test_crc_of_every_golden_frame(lib: Any) -> None:
    codec = Codec()
    checked = 0
    for line in GOLDEN_PATH.read_text().splitlines():
        if line.startswith("#"):
            continue
        name, _id, _dlc, payload = line.split()[:4]
        data_id = codec.data_id(name)
        if data_id is None:
            continue
        data = bytes.fromhex(payload)
        assert lib.wsp_e2e_crc(data, len(data), data_id) == data[0], line
        checked += 1
    assert checked >= 3 * 7  # ValveCommand and six encoders, three frames each


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=8), st.integers(0, 255))
def test_crc_of_random_payloads(lib: Any, payload: bytes, data_id: int) -> None:
    assert lib.wsp_e2e_crc(payload, len(payload), data_id) == e2e_crc(payload, data_id)


_STATUS = {CounterStatus.INITIAL: 0, CounterStatus.OK: 1, CounterStatus.OK_SOME_LOST: 2,
           CounterStatus.REPEATED: 3, CounterStatus.WRONG_SEQUENCE: 4}  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(0, COUNTER_MODULO - 1), min_size=1, max_size=40),
    st.integers(1, COUNTER_MODULO - 2),
)
def test_alive_counter_states_as_python(lib: Any, counters: list[int], max_delta: int) -> None:
    py = AliveCounterChecker(max_delta=max_delta)
    c = Counter(0, 0)
    for k in counters:
        assert (
            lib.wsp_e2e_counter_update(ctypes.byref(c), k, max_delta)
            == _STATUS[py.update("m", k).status]
        )


# --------------------------------------------------------------------------- scaling


def _halfway(f: FixedToRaw, count: int) -> list[int]:
    """Fixed-point values whose raw value is exactly halfway between two integers
    (x * num - bias = den / 2 mod den): where rounding half to even decides."""
    if f.den % 2:
        return []
    inv = pow(f.num, -1, f.den)  # num and den are coprime (a reduced fraction)
    x0 = ((f.den // 2 + f.bias) * inv) % f.den
    return [x0 + k * f.den for k in range(-count, count)]


@pytest.mark.parametrize(
    "fn,message,signal",
    [("wsp_rec_vest_raw", STATUS, "VEst"), ("wsp_rec_creep_raw", CREEP, "Creep1")],
)
def test_scaling_as_can_dbc(lib: Any, fn: str, message: str, signal: str) -> None:
    """VEst and CreepN from Q16.16: rounding half to even, clamped, as FixedToRaw."""
    py = fixed_to_raw(message, signal, Q16_SHIFT)
    c = getattr(lib, fn)
    c.argtypes = [ctypes.c_int32]
    c.restype = ctypes.c_int64
    rng = random.Random(7)
    xs = [0, 1, -1, 2**31 - 1, -(2**31), *(rng.randrange(-(2**31), 2**31) for _ in range(3000))]
    xs += [x for x in _halfway(py, 200) if -(2**31) <= x < 2**31]
    xs += [rng.randrange(-3 * py.den, 3 * py.den) for _ in range(3000)]  # near zero
    assert len(_halfway(py, 200)) == 400
    for x in xs:
        assert c(x) == py(x), x


# --------------------------------------------------------------------------- the board


class _RecordingBus:
    """What FirmwareNode sends (BusIO calls bus.send on anything not SocketCAN)."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


class _Pair:
    """The Python firmware node and the C board, fed the same frames."""

    def __init__(
        self, lib: Any, controller: str = "adaptive", cal: Calibration | None = None
    ) -> None:
        self.lib = lib
        on = 0 if controller == "off" else 1
        if cal is None:
            lib.wsp_rec_init(on)  # the build's calibration header: the default
            cal = load_calibration()
        else:  # the constants Python's init derives from cal, as the emitter writes them
            self.consts = consts_of(init(cal))
            lib.wsp_rec_init_consts(ctypes.byref(self.consts), on)
        self.board = lib.wsp_rec_board()
        self.bus = _RecordingBus()
        self.node = FirmwareNode(self.bus, Board(cal), controller)  # type: ignore[arg-type]
        self.pulsed = 0  # ticks whose ValveCommand carried a pulse
        # power-up without an NVM: factors of 1, the startup diagnostics
        lib.wsp_rec_power_up(FRAMES.nvm_code(nvm.NO_NVM), None, 0)
        self.node.power_up()
        self.compare_sent(expect_valves=False)

    def c_sent(self) -> list[tuple[int, bytes]]:
        buf = (Frame * 64)()
        n = self.lib.wsp_rec_take(buf, 64)
        return [(f.id, bytes(f.data[: f.dlc])) for f in buf[:n]]

    def py_sent(self) -> list[tuple[int, bytes]]:
        out = [(m.arbitration_id, bytes(m.data)) for m in self.bus.sent]
        self.bus.sent.clear()
        return out

    def feed(self, msg: can.Message) -> None:
        f = Frame()
        f.id = msg.arbitration_id
        f.dlc = min(len(msg.data), 8)
        f.flags = (
            (FLAG_EXTENDED if msg.is_extended_id else 0)
            | (FLAG_REMOTE if msg.is_remote_frame else 0)
            | (FLAG_ERROR if msg.is_error_frame else 0)
            | (FLAG_FD if msg.is_fd else 0)
        )
        for i, b in enumerate(bytes(msg.data[:8])):
            f.data[i] = b
        tick = ctypes.c_uint16(0)
        rx = self.lib.wsp_board_on_frame(self.board, ctypes.byref(f), ctypes.byref(tick))
        py_tick = self.node.handle(msg)
        assert (rx == RX_SYNC) == (py_tick is not None), msg
        if py_tick is not None:
            assert tick.value == py_tick
            self.lib.wsp_board_tick_at(self.board, tick.value)
            self.node.tick(py_tick)
            self.compare_sent()
        assert self.c_rejected() == self.node.rejected, msg

    def compare_sent(self, expect_valves: bool = True) -> None:
        c, py = self.c_sent(), self.py_sent()
        assert c == py
        assert len(c) > 0
        if expect_valves:
            valves = next(d for i, d in py if i == self.node.codec.frame_id("ValveCommand"))
            word = self.node.frames.read_valves(valves).bits
            assert self.lib.wsp_rec_valves() == valve_solenoids(word)
            step = self.node.frames.pulse_step_ms
            pulses = [valve_pulse_raw(word, b) * step for b in range(3)]
            assert [self.lib.wsp_rec_pulse_ms(b) for b in range(3)] == pulses
            self.pulsed += any(pulses)

    def c_rejected(self) -> dict[str, int]:
        out = {}
        for k in range(REJECT_KINDS):
            n = self.lib.wsp_rec_rejected(k)
            if n:
                out[self.lib.wsp_board_reject_name(k).decode()] = n
        return out


def _trace() -> list[can.Message]:
    with gzip.open(TRACE, "rt") as fh:
        return list(can.CanutilsLogReader(fh))


def test_reference_trace_through_both_boards(lib: Any, tmp_path: Path) -> None:
    """Every frame of a recorded lockstep HIL run: the same answers on every Sync,
    and the factors saved when the wagon stops, on the same tick."""
    pair = _Pair(lib)
    pair.node.nvm_path = tmp_path / "nvm.bin"
    frames = _trace()
    syncs = c_saves = 0
    for msg in frames:
        pair.feed(msg)
        syncs += msg.arbitration_id == pair.node.sync_id
        c_saves += lib.wsp_rec_nvm_save_due()
        assert c_saves == pair.node.nvm_saves
    assert c_saves == 1  # the one stop of the run
    assert syncs > 400 and pair.node.ticks == syncs == lib.wsp_rec_ticks()
    lib.wsp_board_safe_state(pair.board)
    pair.node.send_safe_state()
    assert pair.c_sent() == pair.py_sent()
    assert lib.wsp_rec_valves() == 0
    assert [lib.wsp_rec_pulse_ms(b) for b in range(3)] == [0, 0, 0]


def test_valve_pulses_on_the_wire_and_to_the_hal_as_python(lib: Any) -> None:
    """The reference trace through both boards on a calibration whose re-application
    steps and hold breaks are pulses: the same ValveCommand frames (PulseN in its
    steps), the same pulses handed to the HAL, and pulses did go out."""
    cal = dataclasses.replace(
        load_calibration(), step_pulse_ms=30, quick_pulse_ms=20, break_pulse_ms=30
    )
    pair = _Pair(lib, cal=cal)
    for msg in _trace():
        pair.feed(msg)
    assert pair.pulsed > 5, pair.pulsed
    lib.wsp_board_safe_state(pair.board)
    pair.node.send_safe_state()
    assert pair.c_sent() == pair.py_sent()
    assert [lib.wsp_rec_pulse_ms(b) for b in range(3)] == [0, 0, 0]


def _mutate(msg: can.Message, rng: random.Random, codec: Codec) -> can.Message:
    """One way a frame goes wrong on a bus, or stays right."""
    data = bytearray(msg.data)
    kind = rng.randrange(9)
    ext, rtr, err, fd = msg.is_extended_id, False, False, False
    aid = msg.arbitration_id
    if kind == 0 and data:
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)  # a bit flip: CRC
    elif kind == 1:
        data = data[: rng.randrange(len(data) + 1)] if rng.random() < 0.5 else data + b"\0"
    elif kind == 2:
        ext = True
    elif kind == 3:
        rtr = True
    elif kind == 4:
        err = True
    elif kind == 5:
        fd = True
    elif kind == 6:
        aid = rng.choice([0x7FF, 0x555, codec.frame_id("ValveCommand"), 0x600])
    return can.Message(arbitration_id=aid, data=bytes(data[:8]), is_extended_id=ext,
                       is_remote_frame=rtr, is_error_frame=err, is_fd=fd)  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["adaptive", "off"]))
def test_damaged_and_odd_frames_as_python(lib: Any, seed: int, controller: str) -> None:
    """Readings with random values and counters (repeats, jumps, wraps), bit flips,
    wrong lengths, extended/remote/error/FD frames, other nodes' and unknown ids:
    the same rejections, buffers and answers."""
    rng = random.Random(seed)
    codec = Codec()
    pair = _Pair(lib, controller)
    counters = [0] * len(ENCODER_MESSAGES)
    tick = rng.randrange(65536)
    for _ in range(120):
        r = rng.random()
        if r < 0.15:
            msg = codec.make_message("Sync", {"Tick": tick, "SimTime": rng.randrange(2**32)},
                                     scaling=False)  # fmt: skip
            tick = (tick + 1) % 65536
        else:
            j = rng.randrange(len(ENCODER_MESSAGES))
            step = rng.choice([1, 1, 1, 0, 2, 3, ENCODER_COUNTER_MAX_DELTA + 1, 9])
            counters[j] = (counters[j] + step) % COUNTER_MODULO
            raw = {"PulseCount": rng.randrange(4096), "EdgeTime": rng.randrange(1 << 20),
                   "SampleTime": rng.randrange(1 << 20)}  # fmt: skip
            msg = codec.make_message(ENCODER_MESSAGES[j], raw, counters[j], scaling=False)
        if rng.random() < 0.3:
            msg = _mutate(msg, rng, codec)
        pair.feed(msg)


def test_safe_state_and_a_bus_that_goes_away(lib: Any) -> None:
    pair = _Pair(lib)
    codec = Codec()
    for k in range(3):
        pair.feed(codec.make_message("Sync", {"Tick": k, "SimTime": 100 * k}, scaling=False))
    lib.wsp_board_safe_state(pair.board)
    pair.node.send_safe_state()
    c = pair.c_sent()
    assert c == pair.py_sent() and len(c) == 1
    fields = pair.node.frames.read_valves(c[0][1])
    assert fields.bits == 0 and fields.counter == 3 and pair.node.frames.valve_crc_ok(c[0][1])
    assert lib.wsp_rec_bus_gone() == 0
    lib.wsp_rec_set_send_result(HAL_SEND_GONE)
    lib.wsp_board_tick(pair.board)
    assert lib.wsp_rec_bus_gone() == 1


def test_realtime_schedule_absolute_deadlines_and_overruns(lib: Any) -> None:
    """Tick k at t0 + k * period, t0 one period after the start; a tick that ends
    after the next deadline skips the deadlines already past (as run_realtime)."""
    period_us = round(load_calibration().tick_period_s * 1e6)
    lib.wsp_rec_init(1)
    board = lib.wsp_rec_board()
    start = 5_000_000
    lib.wsp_rec_set_time_us(start)
    lib.wsp_board_rt_start(board)
    assert lib.wsp_board_rt_deadline_us(board) == start + period_us
    jitter = ctypes.c_uint32(0)
    lib.wsp_rec_set_time_us(start + period_us - 1)
    assert lib.wsp_board_rt_poll(board, ctypes.byref(jitter)) == 0  # not yet
    lib.wsp_rec_set_time_us(start + period_us)
    assert lib.wsp_board_rt_poll(board, ctypes.byref(jitter)) == 1 and jitter.value == 0
    assert lib.wsp_board_rt_deadline_us(board) == start + 2 * period_us
    late = start + 3 * period_us + period_us // 2  # 1.5 periods after deadline 2
    lib.wsp_rec_set_time_us(late)
    assert lib.wsp_board_rt_poll(board, ctypes.byref(jitter)) == 1
    assert jitter.value == late - (start + 2 * period_us)
    # deadline 3 is past when the tick ends: skipped (1 overrun); next is deadline 4
    assert lib.wsp_rec_overruns() == 1
    assert lib.wsp_board_rt_deadline_us(board) == start + 4 * period_us
    assert lib.wsp_rec_ticks() == 2


# --------------------------------------------------------------------------- NVM


def _c_record(lib: Any, factors: list[int]) -> bytes:
    buf = (ctypes.c_uint8 * 64)()
    arr = (ctypes.c_int32 * 6)(*factors)
    n = lib.wsp_rec_nvm_encode(arr, buf)
    return bytes(buf[:n])


def _c_decode(lib: Any, data: bytes) -> tuple[int, list[int]]:
    out = (ctypes.c_int32 * 6)()
    code = lib.wsp_rec_nvm_decode(data, len(data), out)
    return code, list(out)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=6, max_size=6))
def test_nvm_record_as_firmware_nvm(lib: Any, factors: list[int]) -> None:
    lib.wsp_rec_nvm_encode.argtypes = [ctypes.POINTER(ctypes.c_int32), ctypes.c_void_p]
    lib.wsp_rec_nvm_encode.restype = ctypes.c_size_t
    lib.wsp_rec_nvm_decode.argtypes = [ctypes.c_char_p, ctypes.c_size_t,
                                       ctypes.POINTER(ctypes.c_int32)]  # fmt: skip
    lib.wsp_rec_nvm_decode.restype = ctypes.c_uint8
    record = nvm.encode(factors)
    assert _c_record(lib, factors) == record
    code, got = _c_decode(lib, record)
    assert code == FRAMES.nvm_code(nvm.LOADED) and got == factors
    # every way a record goes wrong: the same outcome as firmware/nvm.py
    damaged = [record[:n] for n in range(len(record))] + [record + b"\0", b"XSPF" + record[4:]]
    damaged += [record[:4] + b"\x02\x00" + record[6:], record[:6] + b"\x05\x00" + record[8:]]
    damaged += [bytes([record[0]]) + record[1:9] + bytes([record[9] ^ 4]) + record[10:]]
    for data in damaged:
        expected = nvm.decode(data)
        code, got = _c_decode(lib, data)
        assert code == FRAMES.nvm_code(expected.status), (data.hex(), expected)
        if expected.factors is not None:
            assert tuple(got) == expected.factors


@pytest.mark.parametrize("scale", [1.0, 1.0112, 0.985, 1.25])
def test_power_up_from_a_record_as_python(lib: Any, tmp_path: Path, scale: float) -> None:
    """A record loaded at power-up (in band, rounded to the diagnostics' 2**-16; or out
    of band: factors of 1): the same factors in the core and the same diagnostics."""
    lib.wsp_rec_power_up.argtypes = [ctypes.c_uint8, ctypes.c_char_p, ctypes.c_size_t]
    lib.wsp_rec_power_up.restype = ctypes.c_uint8
    lib.wsp_rec_wheel_factors.argtypes = [ctypes.POINTER(ctypes.c_int32)]
    factors = [round(WHEEL_FACTOR_ONE * scale) + 37 * j for j in range(6)]
    record = nvm.encode(factors)
    path = tmp_path / "nvm.bin"
    path.write_bytes(record)
    lib.wsp_rec_init(1)
    bus = _RecordingBus()
    node = FirmwareNode(bus, Board(load_calibration()), "adaptive", path)  # type: ignore[arg-type]
    loaded = node.power_up()
    code = lib.wsp_rec_power_up(0xFF, record, len(record))  # WSP_BOARD_NVM_RECORD
    assert code == FRAMES.nvm_code(loaded.status)
    assert loaded.status == (nvm.OUT_OF_BAND if scale > 1.2 else nvm.LOADED)
    got = (ctypes.c_int32 * 6)()
    lib.wsp_rec_wheel_factors(got)
    assert list(got) == list(node.board.state.wheel_factor)
    buf = (Frame * 64)()
    n = lib.wsp_rec_take(buf, 64)
    assert [(f.id, bytes(f.data[: f.dlc])) for f in buf[:n]] == [
        (m.arbitration_id, bytes(m.data)) for m in bus.sent
    ]
