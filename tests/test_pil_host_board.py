"""The host's board of a guest session (hil.pil.uml), without the guest.

The two ptys the session gives a UML guest as its serial lines are opened here as
the guest would open its ttyS1 and ttyS2 (``GuestBoard`` on the pty paths): one
session starts boards of different images one after the other, each a fresh board,
and the control line answers a request it cannot serve with one error line. What
each board sends when first opened (its power-up diagnostics) is compared with the
Python firmware's power-up with the same controller's calibration: the diagnostics
name the calibration's logic, so they tell the images apart.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from can_dbc import Codec
from firmware.board import Board
from firmware.calibration import calibration_path, load_calibration
from firmware.process import FirmwareNode
from hil.errors import UserError
from hil.pil.bridge import Bridge
from hil.pil.image import build_image
from hil.pil.qemu import ICOUNT_SHIFT, QemuSettings
from hil.pil.uml import GuestBoard, HostBoard

CODEC = Codec()


def _python_power_up(controller: str) -> list[tuple[int, bytes]]:
    """The Python firmware's power-up frames (no NVM) with `controller`'s calibration."""
    with (
        can.Bus(interface="virtual", channel=f"hb-ref-{controller}") as node_bus,
        can.Bus(interface="virtual", channel=f"hb-ref-{controller}") as rx,
    ):
        cal = load_calibration(calibration_path(controller, None))
        FirmwareNode(node_bus, Board(cal), controller).power_up()
        out = []
        while (m := rx.recv(0.05)) is not None:
            out.append((m.arbitration_id, bytes(m.data)))
        return out


@pytest.fixture()
def session(tmp_path: Path) -> Iterator[tuple[HostBoard, GuestBoard]]:
    host = HostBoard(tmp_path / "qemu-host.log")
    try:
        yield host, GuestBoard(host.uart.path, host.control.path, tmp_path)
    finally:
        qemu = host.qemu
        host.close()
        assert qemu is None or qemu.poll() is not None, "the host's QEMU outlived its session"


def _open_board(
    guest: GuestBoard, tag: str
) -> tuple[can.BusABC, can.BusABC, can.BusABC, Bridge, list[can.Message]]:
    board = can.Bus(
        interface="slcan", channel=guest.uart, bitrate=500000, sleep_after_open=0, timeout=0.05
    )
    bus = can.Bus(interface="virtual", channel=f"hb-{tag}")
    peer = can.Bus(interface="virtual", channel=f"hb-{tag}")
    bridge = Bridge(board, bus)
    bridge.start()
    got: list[can.Message] = []
    end = time.monotonic() + 5.0
    while len(got) < 2 and time.monotonic() < end:
        if (m := peer.recv(0.1)) is not None:
            got.append(m)
    return board, bus, peer, bridge, got


def _close(board: can.BusABC, bus: can.BusABC, peer: can.BusABC, bridge: Bridge) -> None:
    bridge.stop_down()
    bridge.stop_up()
    for b in (board, bus, peer):
        b.shutdown()


def test_one_session_runs_a_fresh_board_of_each_image_asked_for(
    session: tuple[HostBoard, GuestBoard],
) -> None:
    host, guest = session
    pairs = {}
    for n, controller in enumerate(("paper", "adaptive", "paper")):
        image = build_image("lockstep", controller, None)
        argv = guest.start(QemuSettings(image, ICOUNT_SHIFT))
        assert str(image) in argv.split() and "stdio" in argv.split()
        board, bus, peer, bridge, power_up = _open_board(guest, f"{controller}{n}")
        try:
            pairs[controller] = [(m.arbitration_id, bytes(m.data)) for m in power_up]
            assert pairs[controller] == _python_power_up(controller)
            if n == 0:  # a tick on this board; the next board starts without it
                bridge.send_to_board(CODEC.make_message("Sync", {"Tick": 7, "SimTime": 700},
                                                        scaling=False))  # fmt: skip
                assert peer.recv(5.0) is not None
            c = bridge.read_counters()
            assert c.complete
            assert c.link["opens"] == 1 and c.link["ticks"] == (1 if n == 0 else 0)
            assert c.link["malformed_lines"] == 0 and c.link["send_errors"] == 0
        finally:
            _close(board, bus, peer, bridge)
    assert pairs["paper"] != pairs["adaptive"]  # the images' calibrations differ


def test_a_request_the_host_cannot_serve_is_one_error_line(
    session: tuple[HostBoard, GuestBoard], tmp_path: Path
) -> None:
    host, guest = session
    missing = tmp_path / "missing.elf"
    assert host.answer(f"start - {missing}") == (
        f"error: no board image {missing}: build it with make (make port)\n"
    )
    assert host.answer("reset").startswith("error: not a board request: 'reset'")
    with pytest.raises(UserError) as err:
        guest.start(QemuSettings(missing, None))
    assert str(err.value) == (
        f"the host could not start the board: no board image {missing}: "
        "build it with make (make port)"
    )
    assert host.qemu is None  # nothing runs for a request that failed
