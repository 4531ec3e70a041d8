"""The firmwares a HIL run can put on the bus: name -> how to build and start it.

Each firmware is a process with the command line of ``python -m firmware`` (mode,
controller, encoder pulses per revolution, statistics file, realtime priority, bus)
that prints ``firmware: ready`` once it listens, ends with the valves de-energised on
SIGTERM and writes the statistics file the campaign reads. The runner
(``hil.hil_run``) asks this registry for the command; ``prepare`` builds what a
firmware needs first (on the host, before a UML guest boots: the guest sees the same
files).

- ``python``: ``python -m firmware``, the Python core and board adapter.
- ``c``: the C core and board glue on SocketCAN (firmware/c/linux/), an executable
  built for the run's calibration (the controller's file, ppr of the scenario's
  encoders): ``firmware.board_c`` writes its headers into
  ``build/port/fw-linux/<key>/`` (``key`` names the headers' content, so a build is
  made once per calibration and reused), then ``make`` builds it there
  (firmware/c/linux/linux.mk).
- ``m4``: the same core and glue as an image for the Cortex-M4 board on QEMU's
  mps2-an386 (firmware/c/m4/), reached over its UART as an slcan device and bridged
  onto the bus by ``python -m hil.pil``; the image is built for the run's calibration,
  mode and controller (``hil.pil.image``).
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hil.errors import UserError

ROOT = Path(__file__).resolve().parent.parent
C_BUILD_DIR = ROOT / "build" / "port" / "fw-linux"
C_EXECUTABLE = "wsp-firmware"


class FirmwareError(UserError):
    """A firmware that cannot be built or started here (one line, what to do)."""


@dataclass(frozen=True, slots=True)
class FirmwareRun:
    """What the runner asks of a firmware process."""

    mode: str
    controller: str
    pulses_per_rev: int
    stats: Path
    nvm: Path | None
    """The board's non-volatile memory (learned wheel factors): loaded at start, saved
    at a stop and at exit; None: no NVM."""
    rt_priority: int | None
    interface: str | None
    channel: str | None


@dataclass(frozen=True, slots=True)
class Firmware:
    """One entry of the registry."""

    name: str
    summary: str
    prepare: Callable[[FirmwareRun], None]
    """Build or check what the firmware needs; FirmwareError if it cannot."""
    argv: Callable[[FirmwareRun], list[str]]
    """The command that starts it (after ``prepare``)."""
    fault_wait_s: float = 0.15
    """How long a lockstep fault run's plant waits for the ValveCommand of a tick (s)
    before it counts the command lost and runs the tick on the last valves: long
    enough that a command still on its way is never taken for one the fault lost (the
    plant would then hold the valves past what the core decided, and the valve
    drivers fall back to fill, which the campaign would charge to the fault), short
    enough that a fault losing frames on every tenth tick does not stretch a run
    many times.  0.15 s for a process on the bus: with the Python and the C firmware,
    the reduced campaign's runs whose faults lose no frames miss no command."""


def _common_args(run: FirmwareRun) -> list[str]:
    realtime_fifo = run.mode == "realtime" and run.rt_priority
    return [
        "--mode",
        run.mode,
        "--controller",
        run.controller,
        "--pulses-per-rev",
        str(run.pulses_per_rev),
        "--stats",
        str(run.stats),
        *(["--nvm", str(run.nvm)] if run.nvm else []),
        *(["--rt-priority", str(run.rt_priority)] if realtime_fifo else []),
        *(["--interface", run.interface] if run.interface else []),
        *(["--channel", run.channel] if run.channel else []),
    ]


def _python_prepare(run: FirmwareRun) -> None:
    return None


def _python_argv(run: FirmwareRun) -> list[str]:
    return [sys.executable, "-m", "firmware", *_common_args(run)]


def c_build_dir(controller: str, pulses_per_rev: int | None) -> Path:
    """Where the C firmware for ``controller``'s shipped calibration
    (firmware.calibration.calibration_path) with these encoders is built (writes its
    headers there). FirmwareError for a calibration that cannot be used."""
    from firmware.board_c import build_headers, build_key, write_headers
    from firmware.calibration import CalibrationError
    from firmware.calibration_c import PortError

    try:
        headers = build_headers(None, pulses_per_rev, controller)
    except (CalibrationError, PortError) as exc:
        raise FirmwareError(f"the C firmware cannot be built: {exc}") from None
    out = C_BUILD_DIR / build_key(headers)
    write_headers(out, headers)
    marker = out / ".headers"
    if not marker.exists():
        marker.touch()
    return out


def make_target(target: Path, what: str, packages: str) -> Path:
    """``make`` the file ``target`` (or find it up to date) in the project folder;
    returns it.  FirmwareError with make's last line if that fails; ``what`` names the
    thing in the message, ``packages`` what to install when there is no make."""
    name = str(target.relative_to(ROOT))
    try:
        done = subprocess.run(
            ["make", "--no-print-directory", "-s", name],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
            timeout=600,
        )
    except FileNotFoundError:
        raise FirmwareError(
            f"{what} cannot be built: no `make` on this machine; install it "
            f"(apt-get install {packages})"
        ) from None
    if done.returncode != 0 or not target.exists():
        lines = [ln for ln in (done.stderr or done.stdout).splitlines() if ln.strip()]
        why = lines[-1] if lines else f"status {done.returncode}"
        raise FirmwareError(
            f"{what} could not be built (make {name}: {why}); run that make "
            "command in the project folder to see the whole output"
        )
    return target


def build_c(controller: str, pulses_per_rev: int | None) -> Path:
    """Build (or find up to date) the C firmware; returns the executable's path."""
    exe = c_build_dir(controller, pulses_per_rev) / C_EXECUTABLE
    return make_target(exe, "the C firmware", "make gcc")


def _c_prepare(run: FirmwareRun) -> None:
    if run.interface not in (None, "socketcan"):
        raise FirmwareError(
            f"--firmware c runs on SocketCAN only, not on interface {run.interface!r}: "
            "use --interface socketcan (vcan0, or --uml)"
        )
    build_c(run.controller, run.pulses_per_rev)


def _c_argv(run: FirmwareRun) -> list[str]:
    exe = c_build_dir(run.controller, run.pulses_per_rev) / C_EXECUTABLE
    return [str(exe), *_common_args(run)]


def _m4_prepare(run: FirmwareRun) -> None:
    from hil.pil.image import build_image

    build_image(run.mode, run.controller, run.pulses_per_rev)


def _m4_argv(run: FirmwareRun) -> list[str]:
    return [sys.executable, "-m", "hil.pil", *_common_args(run)]


FIRMWARES: dict[str, Firmware] = {
    "python": Firmware("python", "python -m firmware (the Python core)", _python_prepare,
                       _python_argv),
    "c": Firmware("c", "the C core and board glue on SocketCAN (firmware/c/linux)", _c_prepare,
                  _c_argv),
    # The board answers through its UART, a pty and the slcan bridge, often later
    # than 0.15 s (docs/porting.md, "Realtime over slcan"); 0.5 s is a board that stalls.
    "m4": Firmware("m4", "the C image on an emulated Cortex-M4 (QEMU mps2-an386) over slcan "
                   "(hil/pil)", _m4_prepare, _m4_argv, fault_wait_s=0.5),
}  # fmt: skip
"""Every firmware ``wsp hil --firmware`` accepts; a new one registers here."""

DEFAULT = "python"


def uml_session(
    name: str, run: FirmwareRun, log_dir: Path
) -> contextlib.AbstractContextManager[dict[str, str]]:
    """What firmware `name` keeps running on the host while a UML guest runs it: a
    context that yields the guest command's extra environment. Only ``m4`` has one
    (its board's QEMU, hil.pil.uml); the others run wholly in the guest."""
    if name == "m4":
        from hil.pil.uml import host_session

        return host_session(log_dir)  # the guest asks it for each run's image
    return contextlib.nullcontext({})


def names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return tuple(FIRMWARES)


def get(name: str) -> Firmware:
    """The firmware ``name``; FirmwareError naming the choices if there is none."""
    try:
        return FIRMWARES[name]
    except KeyError:
        raise FirmwareError(
            f"--firmware {name!r} is not known; choose from {', '.join(names())}"
        ) from None
