"""The board's QEMU on the host while the HIL run is inside a UML guest.

QEMU inside the guest works but is slow: its UART takes one byte at a time, and each
byte costs the guest several context switches (about 2 ms in UML, 0.08 ms on the
host). So for a guest session the board runs on the host (``host_board``). The host
makes two ptys that live as long as the session and become the guest's serial lines
(UML's ``ssl1=tty:PTY ssl2=tty:PTY``, through the kernel arguments hil.uml passes on
from WSP_UML_KERNEL_ARGS):

- ``ttyS1``, the board's UART: QEMU's standard input and output (``-serial stdio``),
  so a QEMU can end and another start behind the same line;
- ``ttyS2``, the control line: the guest asks for a board with one line
  (``BoardStart``: image and clock) and the host answers ``ok ARGV`` once a fresh
  QEMU runs that image, or ``error: WHY``.

Inside the guest, ``guest_board`` gives the bridge the two lines as device nodes;
each firmware start asks for the image of its run (mode and controller), so every
run, also a restart after a kill, begins on a freshly started board, and one guest
session runs boards of several controllers one after the other.

No socket is opened on either side: ptys on the host, serial lines in the guest.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import stat
import subprocess
import tempfile
import termios
import threading
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from hil.errors import UserError
from hil.pil.qemu import QEMU, QemuSettings, end_qemu
from hil.uml.session import die_with_parent

ENV_SESSION = "WSP_PIL_HOST_BOARD"  # set in the guest command's environment by host_board
KERNEL_ARGS = "WSP_UML_KERNEL_ARGS"
UART_LINE = 1  # guest ttyS1
CONTROL_LINE = 2  # guest ttyS2
TTY_MAJOR, TTYS_MINOR0 = 4, 64  # Linux's ttyS<n>: major 4, minor 64 + n
START_TIMEOUT_S = 20.0  # the host's answer to a BoardStart (QEMU's start included)
EARLY_EXIT_S = 0.3  # a QEMU that cannot load its image exits within this


class BoardStart(NamedTuple):
    """The control line's request: a fresh board running `image`, with QEMU's
    ``-icount shift`` (None: the host's clock)."""

    image: Path
    icount_shift: int | None

    def line(self) -> bytes:
        shift = "-" if self.icount_shift is None else str(self.icount_shift)
        return f"start {shift} {self.image}\n".encode()

    @classmethod
    def parse(cls, text: str) -> BoardStart:
        """The request in `text`; UserError saying what a request looks like."""
        parts = text.split(" ", 2)
        if len(parts) != 3 or parts[0] != "start" or not (parts[1] == "-" or parts[1].isdigit()):
            raise UserError(f"not a board request: {text!r} (start SHIFT|- IMAGE)")
        return cls(Path(parts[2]), None if parts[1] == "-" else int(parts[1]))


class _Pty(NamedTuple):
    master: int
    slave: int  # held open: the line stays up while no guest or QEMU has it open
    path: str


def _open_pty() -> _Pty:
    master, slave = os.openpty()
    tty.setraw(slave)
    return _Pty(master, slave, os.ttyname(slave))


class HostBoard:
    """The two ptys and the QEMU behind them; a thread answers the control line.
    `close()` ends QEMU and the thread."""

    def __init__(self, log_path: Path) -> None:
        self.log_path = log_path
        self.uart = _open_pty()
        self.control = _open_pty()
        self.qemu: subprocess.Popen[bytes] | None = None
        self._stop = threading.Event()
        # QEMU is started by this thread and gets SIGKILL when it ends (die_with_parent)
        self._thread = threading.Thread(target=self._serve, name="pil-host-board", daemon=True)
        self._thread.start()

    def kernel_args(self) -> str:
        return f"ssl{UART_LINE}=tty:{self.uart.path} ssl{CONTROL_LINE}=tty:{self.control.path}"

    def _serve(self) -> None:
        pending = b""
        try:
            while not self._stop.is_set():
                if not select.select([self.control.master], [], [], 0.1)[0]:
                    continue
                try:
                    pending += os.read(self.control.master, 4096)
                except OSError:
                    continue
                while b"\n" in pending:
                    raw, pending = pending.split(b"\n", 1)
                    text = raw.decode(errors="replace").strip()
                    if text:
                        os.write(self.control.master, self.answer(text).encode())
        finally:
            self._end_qemu()

    def answer(self, text: str) -> str:
        """The control line's answer to the request `text` (one line)."""
        try:
            return f"ok {self.start(BoardStart.parse(text))}\n"
        except UserError as exc:
            return f"error: {exc}\n"

    def start(self, req: BoardStart) -> str:
        """End the running QEMU, drop what the UART holds, start QEMU with `req`'s
        image and clock; its command line, or UserError."""
        self._end_qemu()
        if not req.image.is_file():
            raise UserError(f"no board image {req.image}: build it with make (make port)")
        termios.tcflush(self.uart.master, termios.TCIOFLUSH)
        argv = QemuSettings(req.image, req.icount_shift, uart="stdio").argv()
        start = self.log_path.stat().st_size if self.log_path.exists() else 0
        try:
            with open(self.log_path, "ab") as log:
                self.qemu = subprocess.Popen(
                    argv,
                    stdin=self.uart.master,
                    stdout=self.uart.master,
                    stderr=log,
                    start_new_session=True,
                    preexec_fn=die_with_parent,
                )
        except FileNotFoundError:
            raise UserError(
                f"{QEMU} is not installed: run `make toolchain` (Debian package qemu-system-arm)"
            ) from None
        except OSError as exc:
            raise UserError(f"{QEMU} could not be started: {exc}") from None
        try:
            status = self.qemu.wait(EARLY_EXIT_S)
        except subprocess.TimeoutExpired:
            return " ".join(argv)
        with open(self.log_path, "rb") as log:
            log.seek(start)
            lines = log.read().decode(errors="replace").strip().splitlines()
        raise UserError(
            f"{QEMU} exited with status {status} at start: {lines[-1] if lines else 'no output'}"
        )

    def _end_qemu(self) -> None:
        if self.qemu is not None:
            end_qemu(self.qemu)
            self.qemu = None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self._end_qemu()
        for p in (self.uart, self.control):
            for fd in (p.master, p.slave):
                with contextlib.suppress(OSError):
                    os.close(fd)


def host_session(log_dir: Path) -> contextlib.AbstractContextManager[dict[str, str]]:
    """host_board with its log in `log_dir` (hil.firmwares.uml_session)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    return host_board(log_dir / "qemu-host.log")


@contextlib.contextmanager
def host_board(log_path: Path) -> Iterator[dict[str, str]]:
    """The host's board for the duration of a guest session; yields the environment
    the guest command needs, and passes the two ptys to the guest's kernel arguments
    meanwhile."""
    old = os.environ.get(KERNEL_ARGS)
    board = HostBoard(log_path)
    try:
        lines = board.kernel_args()
        os.environ[KERNEL_ARGS] = f"{old} {lines}" if old else lines
        yield {ENV_SESSION: "1"}
    finally:
        if old is None:
            os.environ.pop(KERNEL_ARGS, None)
        else:
            os.environ[KERNEL_ARGS] = old
        board.close()


@dataclass(frozen=True, slots=True)
class GuestBoard:
    """The host's board as this guest sees it: device nodes of its two lines."""

    uart: str
    control: str
    node_dir: Path

    def start(self, settings: QemuSettings) -> str:
        """A fresh board with `settings`' image and clock (the host ends the QEMU it
        ran, a power cycle, and starts another); then drop what this guest had not
        read. Returns the host's QEMU command line."""
        req = BoardStart(settings.image, settings.icount_shift)
        fd = os.open(self.control, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _raw(fd)
            _drain(fd, 0.05)
            os.write(fd, req.line())
            answer = _read_answer(fd, self.control)
        finally:
            os.close(fd)
        if answer.startswith("error: "):
            raise UserError(f"the host could not start the board: {answer[7:]}")
        if not answer.startswith("ok "):
            raise UserError(f"the host's board answered {answer!r} on {self.control}")
        fd = os.open(self.uart, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _raw(fd)
            _drain(fd, 0.1)
            termios.tcflush(fd, termios.TCIOFLUSH)
        finally:
            os.close(fd)
        return answer[3:]

    def alive(self) -> bool:
        return True  # the host's QEMU outlives this process; a dead one shows as silence

    def stop(self) -> None:
        shutil.rmtree(self.node_dir, ignore_errors=True)
        return None


def _read_answer(fd: int, path: str) -> str:
    seen = b""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        for raw in seen.split(b"\n")[:-1]:
            text = raw.decode(errors="replace").strip()
            if text.startswith(("ok ", "error: ")):
                return text
        if time.monotonic() > deadline:
            raise UserError(f"the host's board did not answer on its control line {path}")
        if select.select([fd], [], [], 0.1)[0]:
            seen += os.read(fd, 4096)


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
    if not os.environ.get(ENV_SESSION):
        return None
    node_dir = Path(tempfile.mkdtemp(prefix="wsp-pil-", dir="/run"))
    nodes = []
    for line in (UART_LINE, CONTROL_LINE):
        path = node_dir / f"ttyS{line}"
        try:
            os.mknod(path, 0o600 | stat.S_IFCHR, os.makedev(TTY_MAJOR, TTYS_MINOR0 + line))
        except OSError as exc:
            shutil.rmtree(node_dir, ignore_errors=True)
            raise UserError(f"cannot make the board's serial line {path}: {exc}") from None
        nodes.append(str(path))
    return GuestBoard(nodes[0], nodes[1], node_dir)
