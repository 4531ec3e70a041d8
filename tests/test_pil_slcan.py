"""The M4 board image on QEMU, opened with python-can's own ``slcan`` interface.

No HIL bus is needed: the board's UART is a pty on this machine, and the expected
frames come from the Python firmware (``firmware.process.FirmwareNode``) fed the same
frames on a python-can ``virtual`` bus. What python-can sends on open is its own
sequence (python-can's slcan.py): with a bitrate, ``C`` (refused: the channel is
closed), ``S6``, an empty line (no CAN FD data bitrate), ``O``, and ``O`` again
(refused: already open). The first O brings the board's bus on: the glue powers up
and sends its power-up diagnostics (WspDiag1, WspDiag2), as the Python firmware does
at start.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from can_dbc import ENCODER_MESSAGES, Codec
from firmware.board import Board
from firmware.calibration import calibration_path, load_calibration
from firmware.process import FirmwareNode
from hil.pil.bridge import Bridge
from hil.pil.image import build_image
from hil.pil.qemu import ICOUNT_SHIFT, QemuBoard, QemuSettings
from hil.pil.service import BoardCounters

CODEC = Codec()
BOARD_FRAMES = ("ValveCommand", "WspStatus", "WspCreep")


class Link:
    """The board, python-can's slcan bus on its UART, and a bridge onto a virtual bus
    (which collects the service answers; the board's frames go to `bus`)."""

    def __init__(self, qemu: QemuBoard, board: can.BusABC, bus: can.BusABC, peer: can.BusABC):
        self.qemu = qemu
        self.board = board
        self.bus = bus
        self.peer = peer  # the other end of `bus`: what the board sent arrives here
        self.bridge = Bridge(board, bus)
        self.version: tuple[int | None, int | None] = (None, None)
        self.serial_number: str | None = None
        self.power_up: list[can.Message] = []  # what the board sent when first opened

    def raw_line(self, text: bytes) -> None:
        """Bytes straight onto the UART (pyserial's port under python-can's bus)."""
        with self.bridge.uart_lock:
            self.board.serialPortOrig.write(text)  # type: ignore[attr-defined]
            self.board.serialPortOrig.flush()  # type: ignore[attr-defined]

    def counters(self) -> BoardCounters:
        c = self.bridge.read_counters(5.0)
        assert c.complete, "the board's counter answer was incomplete"
        return c

    def board_frames(self, n: int, timeout_s: float = 5.0) -> list[can.Message]:
        out: list[can.Message] = []
        end = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < end:
            msg = self.peer.recv(0.1)
            if msg is not None:
                out.append(msg)
        return out


@pytest.fixture()
def link(tmp_path: Path) -> Iterator[Link]:
    image = build_image("lockstep", "paper", None)
    log = open(tmp_path / "qemu.log", "wb")  # noqa: SIM115
    qemu = QemuBoard(QemuSettings(image, ICOUNT_SHIFT), log)
    board = bus = peer = None
    try:
        board = can.Bus(
            interface="slcan", channel=qemu.pty, bitrate=500000, sleep_after_open=0, timeout=0.05
        )
        bus = can.Bus(interface="virtual", channel=f"pil-{tmp_path.name}")
        peer = can.Bus(interface="virtual", channel=f"pil-{tmp_path.name}")
        lk = Link(qemu, board, bus, peer)
        # python-can's own queries, before the bridge reads the UART
        lk.version = board.get_version(5.0)  # type: ignore[attr-defined]
        lk.serial_number = board.get_serial_number(5.0)  # type: ignore[attr-defined]
        lk.bridge.start()
        lk.power_up = lk.board_frames(2)
        yield lk
        lk.bridge.stop_down()
        lk.bridge.stop_up()
    finally:
        for b in (board, bus, peer):
            if b is not None:
                b.shutdown()
        qemu.stop()
        log.close()
        assert qemu.proc.poll() is not None, "QEMU outlived its test"


def _encoder_frames(k: int) -> list[can.Message]:
    """Tick k's readings of six wheelsets rolling at about 20 m/s (100 pulses per
    revolution, 0.46 m radius: 69 pulses per 100 ms), wheelset 4 a little slower."""
    out = []
    for j, name in enumerate(ENCODER_MESSAGES):
        per_tick = 66 if j == 3 else 69
        sample_us = (100_000 * k + 500) % (1 << 20)
        sig = {
            "PulseCount": (per_tick * k) % 4096,
            "EdgeTime": (sample_us - 700 - 10 * j) % (1 << 20),
            "SampleTime": sample_us,
        }
        out.append(CODEC.make_message(name, sig, counter=k % 16, scaling=False))
    return out


def _sync(k: int) -> can.Message:
    return CODEC.make_message("Sync", {"Tick": 500 + k, "SimTime": 100 * k}, scaling=False)


def _python_reference(frames: list[can.Message]) -> list[tuple[int, bytes]]:
    """What the Python firmware sends at power-up (no NVM) and for these frames, in
    order."""
    with (
        can.Bus(interface="virtual", channel="pil-ref") as node_bus,
        can.Bus(interface="virtual", channel="pil-ref") as rx,
    ):
        # the calibration of the image the tests open (build_image(..., "paper", ...))
        node = FirmwareNode(node_bus, Board(load_calibration(calibration_path("paper", None))))
        node.power_up()  # no NVM file: NO_NVM, factors of 1, as the emulated board
        for msg in frames:
            tick_no = node.handle(msg)
            if tick_no is not None:
                node.tick(tick_no)
        out = []
        while (m := rx.recv(0.05)) is not None:
            out.append((m.arbitration_id, bytes(m.data)))
        return out


def test_python_cans_slcan_opens_the_board_as_an_adapter(link: Link) -> None:
    assert link.version == (1, 1)  # the board's V reply: V0101
    assert link.serial_number == "WSP4"
    c = link.counters()
    # python-can's open: C (closed: refused), S6, "", O, O (open: refused)
    assert c.link["opens"] == 1
    assert c.link["refused_commands"] == 2
    # the first O powered the glue up: its diagnostics pair went out on the open bus
    assert [m.arbitration_id for m in link.power_up] == [
        CODEC.frame_id("WspDiag1"),
        CODEC.frame_id("WspDiag2"),
    ]
    assert c.link["send_errors"] == 0 and c.link["tx_dropped"] == 0
    assert c.link["malformed_lines"] == 0 and c.link["unsupported_lines"] == 0


def test_frames_through_the_board_equal_the_python_firmware(link: Link) -> None:
    frames: list[can.Message] = []
    for k in range(12):
        frames += [*_encoder_frames(k), _sync(k)]
    expected = _python_reference(frames)
    # First the power-up pair (WspDiag1, WspDiag2); then per tick: ValveCommand,
    # WspStatus, WspCreep, and every 10th tick the diagnostics pair after them.
    diag = [CODEC.frame_id("WspDiag1"), CODEC.frame_id("WspDiag2")]
    assert [f[0] for f in expected[:2]] == diag
    power_up, expected_ticks = expected[:2], expected[2:]
    valve_id = CODEC.frame_id("ValveCommand")
    per_tick: list[list[tuple[int, bytes]]] = []
    for f in expected_ticks:
        if f[0] == valve_id:
            per_tick.append([])
        per_tick[-1].append(f)
    assert len(per_tick) == 12
    assert sorted({len(t) for t in per_tick}) == [3, 5]
    assert [(m.arbitration_id, bytes(m.data)) for m in link.power_up] == power_up
    got: list[tuple[int, bytes]] = []
    for k in range(12):  # lockstep: one tick's readings, its Sync, that tick's frames
        for msg in frames[7 * k : 7 * k + 7]:
            link.bridge.send_to_board(msg)
        got += [(m.arbitration_id, bytes(m.data)) for m in link.board_frames(len(per_tick[k]))]
    assert got == expected_ticks
    names = [
        CODEC.decode_message(can.Message(arbitration_id=i, data=d, is_extended_id=False))[0]
        for i, d in got
    ]
    assert [n for n in names if n in BOARD_FRAMES] == list(BOARD_FRAMES) * 12
    c = link.counters()
    assert c.link["frames_in"] == len(frames) and c.link["ticks"] == 12
    assert c.rejected == {}


def test_malformed_lines_are_refused_counted_and_survived(link: Link) -> None:
    bad = [
        b"t12\r",  # too short
        b"t1239" + b"00" * 9 + b"\r",  # DLC 9
        b"tXYZ0\r",  # identifier not hex
        b"t8001" + b"00" + b"\r",  # standard identifier above 0x7FF
        b"t1012" + b"0G" * 2 + b"\r",  # data not hex
        b"t1018" + b"00" * 7 + b"\r",  # fewer data bytes than the DLC
        b"T" + b"1" * 40 + b"\r",  # longer than any slcan line
        b"\x00\x01garbage\r",  # no command letter
        b"S9\r",  # bitrate code outside Lawicel's S0..S8
        b"Ox\r",  # a command letter with junk after it
    ]
    unsupported = [b"Z1\r", b"M00000000\r"]  # Lawicel letters the board does not implement
    for line in bad + unsupported:
        link.raw_line(line)
    c = link.counters()
    assert c.link["malformed_lines"] == len(bad)
    assert c.link["unsupported_lines"] == len(unsupported)
    # python-can's open refused 2; every bad or unsupported line is refused too
    assert c.link["refused_commands"] == 2 + len(bad) + len(unsupported)
    # still a board: a Sync is answered with the three frames
    link.bridge.send_to_board(_sync(0))
    got = link.board_frames(3)
    assert [m.arbitration_id for m in got] == [CODEC.frame_id(n) for n in BOARD_FRAMES]


def test_the_glue_checks_frames_that_the_link_passes(link: Link) -> None:
    """A well-formed line with a frame the board refuses (remote frame on an encoder
    id, wrong DLC) reaches the glue and is counted there, as in the Python firmware."""
    enc = CODEC.frame_id(ENCODER_MESSAGES[0])
    link.bridge.send_to_board(can.Message(arbitration_id=enc, is_remote_frame=True, dlc=8,
                                          is_extended_id=False))  # fmt: skip
    link.bridge.send_to_board(can.Message(arbitration_id=enc, data=bytes(3),
                                          is_extended_id=False))  # fmt: skip
    c = link.counters()
    assert c.rejected == {"FrameFormatError": 1, "FrameLengthError": 1}
    assert c.link["malformed_lines"] == 0


def test_close_drives_the_valves_safe_and_refuses_frames_until_open(link: Link) -> None:
    link.bridge.send_to_board(_sync(0))
    assert len(link.board_frames(3)) == 3
    link.bridge.close_channel()  # python-can: slcan C
    got = link.board_frames(1)
    assert len(got) == 1 and got[0].arbitration_id == CODEC.frame_id("ValveCommand")
    _, sig = CODEC.decode_message(got[0], scaling=False)
    assert all(sig[f"{v}{b}"] == 0 for v in ("NO", "NC") for b in (1, 2, 3))
    link.bridge.send_to_board(_sync(1))  # closed: refused, no tick
    assert link.board_frames(1, timeout_s=1.0) == []
    link.bridge.open_channel()  # python-can: slcan O
    c = link.counters()
    assert c.link["closes"] == 1 and c.link["opens"] == 2 and c.link["ticks"] == 1
    link.bridge.send_to_board(_sync(2))  # reopened: the same board, no second power-up
    got = link.board_frames(3)
    assert [m.arbitration_id for m in got] == [CODEC.frame_id(n) for n in BOARD_FRAMES]


def test_a_board_that_cannot_start_or_answer_is_one_error_line(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    image = build_image("lockstep", "paper", None)
    not_elf = tmp_path / "not-an-image.elf"
    not_elf.write_text("not an ELF file\n")
    venv_only = {**os.environ, "PATH": str(Path(sys.executable).parent)}  # no QEMU on it
    cases = [
        (tmp_path / "missing.elf", os.environ, 2, "firmware: error: no board image"),
        (image, venv_only, 2, "firmware: error: qemu-system-arm is not installed"),
        (not_elf, os.environ, 1, "firmware: stopped: the board does not answer on its UART"),
    ]
    for path, env, status, says in cases:
        done = subprocess.run(
            [sys.executable, "-m", "hil.pil", "--image", str(path), "--interface", "virtual",
             "--channel", "pil-err", "--stats", str(tmp_path / "stats.json")],
            capture_output=True, text=True, timeout=60, check=False, env=env,
        )  # fmt: skip
        err = done.stderr.strip().splitlines()
        assert done.returncode == status, done.stderr
        assert len(err) == 1 and err[0].startswith(says), err
        assert "Traceback" not in done.stderr
