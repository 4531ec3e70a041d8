"""The summary table every subcommand prints (hil.metrics.format_table)."""

from __future__ import annotations

from hil.metrics import SUMMARY_KEYS, format_table


def test_one_column_per_run_and_one_row_per_figure() -> None:
    results = {
        "off": {"stopping_distance_m": 1052.533, "valve_cycles": [0, 0, 0], "first_lock_s": 2.1},
        "paper": {"stopping_distance_m": 623.9, "valve_cycles": [7, 6, 6], "first_lock_s": None},
    }
    lines = format_table(results).splitlines()
    assert len(lines) == 1 + len(SUMMARY_KEYS)
    assert lines[0].split() == ["off", "paper"]
    rows = {label: line for (_, label), line in zip(SUMMARY_KEYS, lines[1:], strict=True)}
    for label, line in rows.items():
        assert line.startswith(label)
    assert rows["stopping distance [m]"].split()[-2:] == ["1052.533", "623.9"]
    assert rows["valve cycles per bogie"].split()[-2:] == ["0,0,0", "7,6,6"]
    # None and missing figures show as '-'.
    assert rows["first lock [s]"].split()[-2:] == ["2.1", "-"]
    assert rows["air consumed [NL]"].split()[-2:] == ["-", "-"]
    # Right-aligned: every row ends where the header ends, each cell under its name.
    assert {len(line) for line in lines} == {len(lines[0])}
    end_off = lines[0].index("off") + len("off")
    assert rows["first lock [s]"][end_off - len("2.1") : end_off] == "2.1"
