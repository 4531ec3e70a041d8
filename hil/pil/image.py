"""Which board image a run needs, and building it (firmware/c/m4/board.mk).

An image is built for one calibration (the headers of the host C firmware's build
directory, ``hil.firmwares.c_build_dir``: same calibration, same constants), one tick
source (``lockstep``: Sync; ``realtime``: SysTick) and one controller (``paper`` or
``adaptive``: the core drives the valves, with that controller's calibration, whose
``[logic] mode`` picks the logic; ``off``: never energised):
``build/port/m4-board/<key>/<mode>-<controller>.elf``.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from hil.firmwares import ROOT, FirmwareError, c_build_dir

BOARD_BUILD_DIR = ROOT / "build" / "port" / "m4-board"
MODES = ("lockstep", "realtime")
CONTROLLERS = ("paper", "adaptive", "off")


def image_path(mode: str, controller: str, pulses_per_rev: int | None) -> Path:
    """Where the image for these settings is (or will be) built."""
    if mode not in MODES or controller not in CONTROLLERS:
        raise FirmwareError(
            f"no board image for mode {mode!r} and controller {controller!r}: modes "
            f"{', '.join(MODES)}, controllers {', '.join(CONTROLLERS)}"
        )
    key = c_build_dir(controller, pulses_per_rev).name
    return BOARD_BUILD_DIR / key / f"{mode}-{controller}.elf"


def build_image(mode: str, controller: str, pulses_per_rev: int | None) -> Path:
    """Build (or find up to date) the image; FirmwareError with make's last line."""
    image = image_path(mode, controller, pulses_per_rev)
    target = str(image.relative_to(ROOT))
    try:
        done = subprocess.run(
            ["make", "--no-print-directory", "-s", target],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
            timeout=600,
        )
    except FileNotFoundError:
        raise FirmwareError(
            "the board image cannot be built: no `make` on this machine; install it "
            "(apt-get install make)"
        ) from None
    if done.returncode != 0 or not image.exists():
        lines = [ln for ln in (done.stderr or done.stdout).splitlines() if ln.strip()]
        why = lines[-1] if lines else f"status {done.returncode}"
        raise FirmwareError(
            f"the board image could not be built (make {target}: {why}); run that make "
            "command in the project folder to see the whole output"
        )
    return image
