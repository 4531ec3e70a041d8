"""The --controller list: `off,paper,adaptive,ideal` and the study controller
`oracle` (hil.offline), each name optionally `:CALIBRATION_FILE` (only `paper` and
`adaptive` have a calibration), e.g. `off,paper,adaptive:tuned.toml,oracle`."""

from __future__ import annotations

from firmware.calibration import load_calibration
from hil.matrix.errors import MatrixError
from hil.matrix.runner import ControllerRun
from hil.offline import CONTROLLERS, CORE_CONTROLLERS

CALIBRATED = CORE_CONTROLLERS


def parse_controllers(text: str) -> list[ControllerRun]:
    out: list[ControllerRun] = []
    for item in (s.strip() for s in text.split(",")):
        name, sep, cal_path = item.partition(":")
        if name not in CONTROLLERS:
            raise MatrixError(
                f"--controller: {item!r} unknown; use a comma-separated list of "
                f"{', '.join(CONTROLLERS)}, each optionally NAME:CALIBRATION_FILE"
            )
        if sep and name not in CALIBRATED:
            raise MatrixError(f"--controller: {item!r}: {name} has no calibration; write {name}")
        if sep and not cal_path:
            raise MatrixError(f"--controller: {item!r}: give the calibration file after ':'")
        ctl = (
            ControllerRun(name, cal_path, load_calibration(cal_path))
            if cal_path
            else ControllerRun(name)
        )
        if any((c.name, c.calibration_label) == (ctl.name, ctl.calibration_label) for c in out):
            raise MatrixError(f"--controller: {item!r} is listed twice")
        out.append(ctl)
    return out
