"""The board's QEMU on the host while the HIL run is inside a UML guest.

QEMU inside the guest works but is slow: its UART takes one byte at a time, and each
byte costs the guest several context switches (about 2 ms in UML, 0.08 ms on the
host). So for a guest session the board runs on the host (``host_board``), with
its UART and QEMU's monitor on two host ptys that become the guest's serial lines
(UML's ``ssl1=tty:PTY ssl2=tty:PTY``, through the kernel arguments hil.uml passes on
from WSP_UML_KERNEL_ARGS). Inside the guest, ``guest_board`` gives the bridge the
two lines as device nodes; each firmware start resets the board through the monitor
(``system_reset``: QEMU reloads the image, a power cycle), so every run, also a
restart after a kill, begins on a freshly booted board.

No socket is opened on either side: ptys on the host, serial lines in the guest.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import stat
import tempfile
import termios
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hil.errors import UserError
from hil.pil.qemu import ICOUNT_SHIFT, QemuBoard, QemuSettings

if TYPE_CHECKING:
    from hil.firmwares import FirmwareRun

ENV_IMAGE = "WSP_PIL_HOST_IMAGE"  # set in the guest command's environment by host_board
ENV_QEMU = "WSP_PIL_HOST_QEMU"
KERNEL_ARGS = "WSP_UML_KERNEL_ARGS"
UART_LINE = 1  # guest ttyS1
MONITOR_LINE = 2  # guest ttyS2
TTY_MAJOR, TTYS_MINOR0 = 4, 64  # Linux's ttyS<n>: major 4, minor 64 + n
RESET_TIMEOUT_S = 10.0


def host_session(
    run: FirmwareRun, log_dir: Path
) -> contextlib.AbstractContextManager[dict[str, str]]:
    """host_board with the image and clock of a run (hil.firmwares.uml_session)."""
    from hil.pil.image import image_path

    image = image_path(run.mode, run.controller, run.pulses_per_rev)
    shift = ICOUNT_SHIFT if run.mode == "lockstep" else None
    log_dir.mkdir(parents=True, exist_ok=True)
    return host_board(QemuSettings(image, shift), log_dir / "qemu-host.log")


@contextlib.contextmanager
def host_board(settings: QemuSettings, log_path: Path) -> Iterator[dict[str, str]]:
    """QEMU with `settings` (its monitor on) for the duration of a guest session;
    yields the environment the guest command needs, and passes the two ptys to the
    guest's kernel arguments meanwhile."""
    log = open(log_path, "wb")  # noqa: SIM115  # closed below
    board: QemuBoard | None = None
    old = os.environ.get(KERNEL_ARGS)
    try:
        board = QemuBoard(QemuSettings(settings.image, settings.icount_shift, monitor=True), log)
        lines = f"ssl{UART_LINE}=tty:{board.pty} ssl{MONITOR_LINE}=tty:{board.monitor_pty}"
        os.environ[KERNEL_ARGS] = f"{old} {lines}" if old else lines
        yield {ENV_IMAGE: str(settings.image), ENV_QEMU: board.argv_text()}
    finally:
        if old is None:
            os.environ.pop(KERNEL_ARGS, None)
        else:
            os.environ[KERNEL_ARGS] = old
        if board is not None:
            board.stop()
        log.close()


@dataclass(frozen=True, slots=True)
class GuestBoard:
    """The host's board as this guest sees it: device nodes of its two lines."""

    uart: str
    monitor: str
    image: Path
    qemu_argv: str
    node_dir: Path

    def reset(self) -> None:
        """Power-cycle the board (QEMU's system_reset) and drop what the previous
        board had sent and this guest had not read."""
        fd = os.open(self.monitor, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _raw(fd)
            _drain(fd, 0.05)
            os.write(fd, b"system_reset\r\n")
            seen = b""
            deadline = time.monotonic() + RESET_TIMEOUT_S
            while b"(qemu)" not in seen.split(b"system_reset", 1)[-1]:
                if time.monotonic() > deadline:
                    raise UserError(
                        f"the board's QEMU did not answer system_reset on {self.monitor}"
                    )
                r, _, _ = select.select([fd], [], [], 0.1)
                if r:
                    seen += os.read(fd, 4096)
        finally:
            os.close(fd)
        fd = os.open(self.uart, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _raw(fd)
            _drain(fd, 0.1)
            termios.tcflush(fd, termios.TCIOFLUSH)
        finally:
            os.close(fd)

    def alive(self) -> bool:
        return True  # the host's QEMU outlives this process; a dead one shows as silence

    def stop(self) -> None:
        shutil.rmtree(self.node_dir, ignore_errors=True)
        return None


def _raw(fd: int) -> None:
    attrs = termios.tcgetattr(fd)
    attrs[0] = 0  # iflag
    attrs[1] = 0  # oflag
    attrs[3] = 0  # lflag: no echo, no canonical mode
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def _drain(fd: int, quiet_s: float) -> None:
    while select.select([fd], [], [], quiet_s)[0]:
        if not os.read(fd, 4096):
            return


def guest_board() -> GuestBoard | None:
    """In a guest that host_board set up: the board's lines as device nodes in a
    private folder of the guest's /run (a tmpfs of the guest), else None."""
    image = os.environ.get(ENV_IMAGE)
    if not image:
        return None
    node_dir = Path(tempfile.mkdtemp(prefix="wsp-pil-", dir="/run"))
    nodes = []
    for line in (UART_LINE, MONITOR_LINE):
        path = node_dir / f"ttyS{line}"
        try:
            os.mknod(path, 0o600 | stat.S_IFCHR, os.makedev(TTY_MAJOR, TTYS_MINOR0 + line))
        except OSError as exc:
            shutil.rmtree(node_dir, ignore_errors=True)
            raise UserError(f"cannot make the board's serial line {path}: {exc}") from None
        nodes.append(str(path))
    return GuestBoard(nodes[0], nodes[1], Path(image), os.environ.get(ENV_QEMU, ""), node_dir)
