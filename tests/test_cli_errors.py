"""Bad input to a subcommand ends as one `error: ...` line and exit status 2.

The subcommands raise hil.errors.UserError for what the user must fix (an argument
out of range, a bus the host does not have); `wsp` prints it without a traceback.
"""

from __future__ import annotations

import pytest

from hil.cli import main as wsp
from hil.errors import UserError


def _one_error_line(capsys: pytest.CaptureFixture[str], *words: str) -> None:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_hil_priority_out_of_range(tmp_path, capsys) -> None:
    argv = ["hil", "--scenario", "paper-dry-loaded", "--out", str(tmp_path / "run")]
    assert wsp([*argv, "--rt-priority", "100"]) == 2
    _one_error_line(capsys, "--rt-priority", "0 to 99", "100")
    assert not (tmp_path / "run").exists()  # nothing started


def test_hil_without_the_bus(tmp_path, capsys) -> None:
    argv = ["hil", "--scenario", "paper-dry-loaded", "--out", str(tmp_path / "run")]
    assert wsp([*argv, "--channel", "wspnocan9"]) == 2
    _one_error_line(capsys, "wspnocan9", "--uml")


def test_faults_without_the_buses(tmp_path, capsys) -> None:
    argv = ["faults", "--reduced", "--out", str(tmp_path / "c"), "--channel", "wspnocan9"]
    assert wsp(argv) == 2
    _one_error_line(capsys, "wspnocan9", "--uml")


def test_play_negative_loop_gap(tmp_path, capsys) -> None:
    trace = tmp_path / "t.log"
    trace.write_text("(0.000000) vcan0 123#00\n")
    assert wsp(["play", str(trace), "--loop-gap", "-1"]) == 2
    _one_error_line(capsys, "--loop-gap", "-1")


def test_debug_shows_the_user_error_itself(tmp_path) -> None:
    argv = ["--debug", "hil", "--scenario", "x", "--out", str(tmp_path), "--rt-priority", "-1"]
    with pytest.raises(UserError, match="--rt-priority"):
        wsp(argv)
