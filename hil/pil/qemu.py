"""QEMU running the board image, with the board's UART0 on a pseudo-terminal.

The UART is a pty (``-serial pty``): a local device node that pyserial, and with it
python-can's ``slcan`` interface, opens as it opens a USB-CAN adapter's /dev/ttyACM0.
No network socket is opened. QEMU prints the pty's path when it starts; its further
output goes to a log file. (For a guest session, hil.pil.uml gives QEMU a pty that
outlives it instead: ``uart="stdio"``, QEMU's standard input and output.)

Clock: with ``icount_shift`` N (lockstep runs) QEMU's virtual clock advances 2^N ns
per executed instruction (``-icount shift=N,sleep=on``: while the board sleeps in WFI
it follows the host's clock), so the board's SysTick counts instructions and the
tick profile is an instruction count. Without it (realtime runs) the virtual clock
is the host's, and SysTick's 10 Hz is the host's 10 Hz.
"""

from __future__ import annotations

import contextlib
import os
import re
import select
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from hil.errors import UserError
from hil.uml.session import die_with_parent

QEMU = "qemu-system-arm"
MACHINE = "mps2-an386"
ICOUNT_SHIFT = 7  # 128 ns per instruction: SysTick (25 MHz) advances 3.2 counts per instruction
_PTY_LINE = re.compile(rb"char device redirected to (/dev/pts/\d+) \(label (\w+)\)")


class QemuError(UserError):
    """QEMU could not be started or did not bring up the board's UART."""


@dataclass(frozen=True, slots=True)
class QemuSettings:
    image: Path
    icount_shift: int | None = None
    uart: str = "pty"  # "pty": QEMU makes one and prints its path; "stdio": QEMU's stdin/stdout
    start_timeout_s: float = 20.0

    def argv(self) -> list[str]:
        return [
            QEMU,
            "-M",
            MACHINE,
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            self.uart,
            "-kernel",
            str(self.image),
            *(["-icount", f"shift={self.icount_shift},sleep=on"] if self.icount_shift else []),
        ]


class QemuBoard:
    """A running QEMU; `pty` is the board's UART. `stop()` ends it (also by SIGKILL)."""

    def __init__(self, settings: QemuSettings, log: IO[bytes]) -> None:
        self.settings = settings
        self.log = log
        if not settings.image.is_file():
            raise QemuError(f"no board image {settings.image}: build it with make (make port)")
        try:
            self.proc = subprocess.Popen(
                settings.argv(),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=die_with_parent,  # no QEMU outlives its bridge, even on SIGKILL
            )
        except FileNotFoundError:
            raise QemuError(
                f"{QEMU} is not installed: run `make toolchain` (Debian package qemu-system-arm)"
            ) from None
        except OSError as exc:
            raise QemuError(f"{QEMU} could not be started: {exc}") from None
        try:
            self.pty = self._read_ptys()["serial0"]
        except BaseException:
            self.stop()
            raise
        self._drain = threading.Thread(target=self._copy_output, name="qemu-log", daemon=True)
        self._drain.start()

    def _read_ptys(self) -> dict[str, str]:
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        seen = b""
        deadline = time.monotonic() + self.settings.start_timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    break
                seen += chunk
                self.log.write(chunk)
                found = {m[2].decode(): m[1].decode() for m in _PTY_LINE.finditer(seen)}
                if "serial0" in found:
                    return found
            elif self.proc.poll() is not None:
                break
        status = self.proc.poll()
        last = seen.decode(errors="replace").strip().splitlines()
        why = last[-1] if last else "no output"
        if status is not None:
            raise QemuError(f"{QEMU} exited with status {status} at start: {why}")
        raise QemuError(
            f"{QEMU} did not report its UART's pty within {self.settings.start_timeout_s} s"
        )

    def argv_text(self) -> str:
        return " ".join(self.settings.argv())

    def _copy_output(self) -> None:
        assert self.proc.stdout is not None
        with contextlib.suppress(OSError, ValueError):
            for chunk in iter(lambda: os.read(self.proc.stdout.fileno(), 4096), b""):  # type: ignore[union-attr]
                self.log.write(chunk)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int:
        """End QEMU (SIGTERM, then SIGKILL to its session) and return its status."""
        end_qemu(self.proc, timeout_s)
        if hasattr(self, "_drain"):
            self._drain.join(2.0)  # QEMU's end closes the pipe: the copy ends
        if self.proc.stdout is not None:
            with contextlib.suppress(OSError):
                self.proc.stdout.close()
        return int(self.proc.returncode)


def end_qemu(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    """End a QEMU started in its own session: SIGTERM, then SIGKILL to the session;
    returns its exit status."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return int(proc.returncode)
