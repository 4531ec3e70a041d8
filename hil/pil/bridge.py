"""Frames both ways between the board's slcan link and the CAN bus of the HIL run.

Down (bus -> board): what the board's acceptance filters pass (Sync and the encoder
readings: the kernel filters of ``firmware.process.board_filters``), in the order the
bus delivered them, so the board sees readings and Sync in the plant's order. Up
(board -> bus): every frame the board sends, except its service frames (identifiers
of firmware/c/m4/board_service.h, the link's own), which are collected here.

Each direction is one thread; python-can's slcan bus reads in one and writes in the
other (pyserial's read and write are separate system calls on one descriptor).
"""

from __future__ import annotations

import threading
import time

import can

from can_dbc import Codec
from can_dbc.bus import BusIO
from hil.pil.service import (
    BoardCounters,
    ClockCalibration,
    CounterCollector,
    TickProfile,
    calibration_from,
    service_ids,
)

POLL_S = 0.1  # how often a blocked direction looks at its stop flag


class Bridge:
    """Started with `start()`; `stop_down()` stops forwarding to the board,
    `stop_up()` the other direction. `error` names the first failure of either."""

    def __init__(self, board: can.BusABC, bus: can.BusABC) -> None:
        self.board = board
        self.bus = BusIO(bus)
        self.ids = service_ids()
        self.valve_id = Codec().frame_id("ValveCommand")
        self.profile = TickProfile()
        self.calibration: ClockCalibration | None = None
        self.calibrated = threading.Event()
        self.valve_times_s: list[float] = []
        self.valve_seen = threading.Event()
        self.to_bus = 0
        self.to_board = 0
        self.error = ""
        self._collector: CounterCollector | None = None
        self._counters_done = threading.Event()
        self._stop_down = threading.Event()
        self._stop_up = threading.Event()
        self.uart_lock = threading.Lock()  # one writer at a time on the UART
        self._down = threading.Thread(target=self._run_down, name="bridge-down", daemon=True)
        self._up = threading.Thread(target=self._run_up, name="bridge-up", daemon=True)

    def start(self) -> None:
        self._up.start()
        self._down.start()

    def _fail(self, what: str, exc: Exception) -> None:
        if not self.error:
            self.error = f"{what}: {exc}"

    def _run_down(self) -> None:
        while not self._stop_down.is_set():
            try:
                msg = self.bus.recv(POLL_S)
                if msg is not None:
                    self.send_to_board(msg)
                    self.to_board += 1
            except (can.CanError, OSError) as exc:
                self._fail("bridge to the board failed", exc)
                return

    def _run_up(self) -> None:
        while not self._stop_up.is_set():
            try:
                msg = self.board.recv(POLL_S)
            except (can.CanError, OSError) as exc:
                self._fail("the board's UART failed", exc)
                return
            if msg is None:
                continue
            if self.ids.is_service(msg):
                self._service(msg)
                continue
            if msg.arbitration_id == self.valve_id and not msg.is_extended_id:
                self.valve_times_s.append(time.monotonic())
                self.valve_seen.set()
            try:
                self.bus.send(msg, timeout=0.05)
                self.to_bus += 1
            except (can.CanError, OSError) as exc:
                self._fail("sending the board's frame to the bus failed", exc)
                return

    def _service(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        if msg.arbitration_id == self.ids.profile:
            self.profile.add(data)
        elif msg.arbitration_id == self.ids.calibration:
            self.calibration = calibration_from(data)
            self.calibrated.set()
        elif msg.arbitration_id == self.ids.counters and self._collector is not None:
            self._collector.add(data)
            if data[0] == self.ids.end_index:
                self._counters_done.set()

    def send_to_board(self, msg: can.Message) -> None:
        with self.uart_lock:
            self.board.send(msg)

    def close_channel(self) -> None:
        """python-can's slcan close (``C``): the board drives its valves de-energised
        and sends the ValveCommand saying so."""
        with self.uart_lock:
            self.board.close()  # type: ignore[attr-defined]

    def open_channel(self) -> None:
        """python-can's slcan open (``O``)."""
        with self.uart_lock:
            self.board.open()  # type: ignore[attr-defined]

    def request(self, service_id: int) -> None:
        """Send a service request (a remote frame) to the board."""
        self.send_to_board(self.ids.request(service_id))

    def read_counters(self, timeout_s: float = 5.0) -> BoardCounters:
        """Ask the board for its counters and wait for the whole answer."""
        self._collector = CounterCollector()
        self._counters_done.clear()
        self.request(self.ids.counters)
        self._counters_done.wait(timeout_s)
        return self._collector.result()

    def stop_down(self) -> None:
        self._stop_down.set()
        if self._down.is_alive():
            self._down.join(2.0)

    def stop_up(self) -> None:
        self._stop_up.set()
        if self._up.is_alive():
            self._up.join(2.0)
