"""results.csv: one row per run, appended as runs finish; read back for resume,
summary and figures.

Columns: `case`, `controller`, `calibration` (empty for the default), the axis
values (hil.matrix.axes), `wheel_radius_mm` (the six drawn true radii), then every
key of `wsp sim --json` (those already named, `controller` and `valve_latency_s`,
once). Numbers are written exactly (repr), lists as JSON arrays, None as an empty
cell, booleans as true/false. A row is written with one write and flushed, so an
interrupted matrix loses at most the run in flight; a torn last line (the process
killed mid-write) is dropped when the file is opened again.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from hil.matrix.axes import AXIS_NAMES
from hil.matrix.cases import Case
from hil.matrix.errors import MatrixError
from hil.matrix.runner import RunRecord
from hil.matrix.schedule import RunKey
from hil.metrics import METRIC_KEYS
from hil.offline import RUN_DESCRIPTION_KEYS

# The keys of `wsp sim --json`: the metrics, then the run's description.
SIM_JSON_KEYS = (*METRIC_KEYS, *RUN_DESCRIPTION_KEYS)
KEY_COLUMNS = ("case", "controller", "calibration")
_LEAD = (*KEY_COLUMNS, *AXIS_NAMES, "wheel_radius_mm")
COLUMNS = (*_LEAD, *(k for k in SIM_JSON_KEYS if k not in _LEAD))
# Read back as text: the keys and axis values (canonical spellings), the names and
# paths; `valve_latency_s` is an axis and a `wsp sim --json` number, read as a number.
TEXT_COLUMNS = frozenset((*_LEAD, "scenario", "scenario_file", "parameter_file", "flow_model")) - {
    "valve_latency_s"
}


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return repr(value)
    return json.dumps(value)


def row_of(case: Case, record: RunRecord) -> dict[str, str]:
    row = {
        "case": record.case_id,
        "controller": record.controller,
        "calibration": record.calibration,
        **case.values(),
        "wheel_radius_mm": record.wheel_radius_mm,
    }
    for key in SIM_JSON_KEYS:
        if key not in row:
            row[key] = _cell(record.metrics[key])
    return row


def parse_row(row: dict[str, str]) -> dict[str, Any]:
    """A results.csv row with its metric cells back to numbers, lists, booleans, None."""
    out: dict[str, Any] = {}
    for key, text in row.items():
        if key in TEXT_COLUMNS:
            out[key] = text
        elif text == "":
            out[key] = None
        else:
            out[key] = json.loads(text)
    return out


def key_of(row: dict[str, Any]) -> RunKey:
    return (row["case"], row["controller"], row["calibration"])


class ResultsFile:
    """results.csv in `out_dir`, opened for appending; `--resume` continues one."""

    def __init__(self, out_dir: Path, resume: bool) -> None:
        self.path = out_dir / "results.csv"
        self.done: set[RunKey] = set()
        if self.path.exists() and self.path.stat().st_size > 0:
            if not resume:
                raise MatrixError(
                    f"{self.path}: already exists; add --resume to continue it, or choose "
                    "another --out"
                )
            self._repair_and_read()
        else:
            out_dir.mkdir(parents=True, exist_ok=True)
            self.path.write_text(",".join(COLUMNS) + "\n")
        self._fh = open(self.path, "a", newline="")

    def _repair_and_read(self) -> None:
        text = self.path.read_text()
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # a torn last row
            self.path.write_text(text)
        reader = csv.DictReader(io.StringIO(text))
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise MatrixError(
                f"{self.path}: its columns are not those this version writes; choose another --out"
            )
        for row in reader:
            self.done.add(key_of(row))

    def append(self, case: Case, record: RunRecord) -> None:
        buf = io.StringIO()
        csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n").writerow(row_of(case, record))
        self._fh.write(buf.getvalue())
        self._fh.flush()
        self.done.add((record.case_id, record.controller, record.calibration))

    def close(self) -> None:
        self._fh.close()


def read_results(path: Path) -> list[dict[str, Any]]:
    """Every row of a results.csv, parsed (see parse_row)."""
    with open(path, newline="") as fh:
        return [parse_row(r) for r in csv.DictReader(fh)]
