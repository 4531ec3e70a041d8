"""Which board image a run needs, and building it (firmware/c/m4/board.mk).

An image is built for one calibration (the headers of the host C firmware's build
directory, ``hil.firmwares.c_build_dir``: same calibration, same constants), one tick
source (``lockstep``: Sync; ``realtime``: SysTick) and one controller (``paper`` or
``adaptive``: the core drives the valves, with that controller's calibration, whose
``[logic] mode`` picks the logic; ``off``: never energised):
``build/port/m4-board/<key>/<mode>-<controller>.elf``.
"""

from __future__ import annotations

from pathlib import Path

from hil.firmwares import ROOT, FirmwareError, c_build_dir, make_target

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
    return make_target(image_path(mode, controller, pulses_per_rev), "the board image", "make")
