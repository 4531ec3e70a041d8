"""Calibration file: the default holds Table 2, bad files give a clear CalibrationError."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from firmware.calibration import DEFAULT_PATH, Calibration, CalibrationError, load_calibration
from firmware.core import init

GOOD = """
[encoder]
pulses_per_rev = 100
wheel_radius_m = [0.46, 0.46, 0.46, 0.46, 0.46, 0.46]
[timing]
tick_period_s = 0.1
[estimator]
a_min_mps2 = -1.5
reference_rank = 2
[logic]
cutoff_speed_kmh = 3.0
band_lower_kmh = [0.0, 12.0, 30.0, 70.0]
creep_threshold_pct = [3.5, 1.8, 1.2, 1.0]
[safety]
safety_timer_s = 5.0
wheel_accel_max_mps2 = 60.0
zero_speed_kmh = 1.8
zero_time_s = 2.0
no_recovery_time_s = 1.0
"""


def test_default_file_holds_the_paper_values() -> None:
    cal = load_calibration()
    assert isinstance(cal, Calibration)
    assert cal.pulses_per_rev == 100
    assert cal.wheel_radius_m == (0.46,) * 6
    assert cal.tick_period_s == 0.1
    assert cal.a_min_mps2 == -1.5
    assert cal.cutoff_speed_kmh == 3.0
    assert cal.band_lower_kmh == (0.0, 12.0, 30.0, 70.0)
    assert cal.creep_threshold_pct == (3.5, 1.8, 1.2, 1.0)


def test_calibration_is_frozen() -> None:
    cal = load_calibration()
    with pytest.raises(AttributeError):
        cal.a_min_mps2 = -3.0  # type: ignore[misc]


def test_init_converts_to_fixed_point() -> None:
    st = init(load_calibration())
    # Hand values: round(2 pi 0.46 / 100 * 1e6 * 65536) = round(1894164228.54)
    assert st.k_pulse == [1_894_164_229] * 6
    assert st.amin_dt == -9830  # -0.15 m/s * 65536 = -9830.4
    assert st.cutoff == 54613  # 3 / 3.6 * 65536 = 54613.33
    assert st.band_lower == [0, 218453, 546133, 1274311]  # 12, 30, 70 km/h
    assert st.threshold == [2294, 1180, 786, 655]  # 3.5, 1.8, 1.2, 1.0 %
    assert st.tick_us == 100_000
    assert st.max_gap_ticks == 8  # (1048576 - 200000) // 100000


def test_good_file_from_path(tmp_path: Path) -> None:
    p = tmp_path / "cal.toml"
    p.write_text(GOOD.replace("0.46, 0.46, 0.46", "0.45, 0.44, 0.43", 1))
    cal = load_calibration(p)
    assert cal.wheel_radius_m == (0.45, 0.44, 0.43, 0.46, 0.46, 0.46)


BAD = [
    ("pulses_per_rev = 100", "pulses_per_rev = 100.5", "encoder.pulses_per_rev", "integer"),
    ("pulses_per_rev = 100", "pulses_per_rev = 0", "encoder.pulses_per_rev", "out of range"),
    ("pulses_per_rev = 100", "", "encoder.pulses_per_rev", "missing"),
    ("pulses_per_rev = 100", "pulses_per_rev = 100\nppr = 3", "encoder.ppr", "unknown field"),
    ("0.46, 0.46, 0.46, 0.46, 0.46, 0.46", "0.46, 0.46", "encoder.wheel_radius_m", "2 radii"),
    (
        "0.46, 0.46, 0.46, 0.46, 0.46, 0.46",
        "0.46, 0.46, 0.46, 0.46, 0.46, 46",
        "encoder.wheel_radius_m",
        "element 5",
    ),
    (
        "0.46, 0.46, 0.46, 0.46, 0.46, 0.46",
        '0.46, 0.46, 0.46, 0.46, 0.46, "x"',
        "encoder.wheel_radius_m",
        "not a number",
    ),
    ("tick_period_s = 0.1", 'tick_period_s = "0.1"', "timing.tick_period_s", "number"),
    ("a_min_mps2 = -1.5", "a_min_mps2 = 1.5", "estimator.a_min_mps2", "out of range"),
    ("reference_rank = 2", "reference_rank = 3", "estimator.reference_rank", "out of range"),
    ("reference_rank = 2", "reference_rank = 1.5", "estimator.reference_rank", "integer"),
    ("[0.0, 12.0, 30.0, 70.0]", "[0.0, 30.0, 12.0, 70.0]", "logic.band_lower_kmh", "not above"),
    ("[0.0, 12.0, 30.0, 70.0]", "[5.0, 12.0, 30.0, 70.0]", "logic.band_lower_kmh", "starts at"),
    ("[3.5, 1.8, 1.2, 1.0]", "[3.5, 1.8, 1.2]", "logic.creep_threshold_pct", "3 values"),
    ("[logic]", "[logik]", "logik", "unknown section"),
]


@pytest.mark.parametrize("old, new, field, problem", BAD)
def test_bad_field_names_file_field_problem_and_fix(
    tmp_path: Path, old: str, new: str, field: str, problem: str
) -> None:
    assert old in GOOD
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    err = info.value
    msg = str(err)
    assert isinstance(err, ValueError)
    assert str(p) in msg
    assert f"'{field}'" in msg
    assert problem in msg
    assert "fix:" in msg and err.fix
    assert err.field == field


def test_bad_toml_syntax(tmp_path: Path) -> None:
    p = tmp_path / "broken.toml"
    p.write_text(GOOD.replace("tick_period_s = 0.1", "tick_period_s = "))
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    assert "not valid TOML" in str(info.value) and str(p) in str(info.value)
    assert info.value.__suppress_context__  # no parser traceback chained on


def test_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.toml"
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    assert "cannot be read" in str(info.value) and str(p) in str(info.value)
    assert info.value.__suppress_context__


def test_the_two_wsp_valves_are_calibrated_apart_and_the_old_single_key_is_named(
    tmp_path: Path,
) -> None:
    """[adaptive] gives the NO (fill) and NC (vent) valves' conductances; a file with
    the single valve key of older calibrations is refused, and the fix it is given
    names the new keys."""
    text = DEFAULT_PATH.read_text()
    assert "no_valve_conductance_dm3_s_bar = 10.0" in text
    p = tmp_path / "valves.toml"
    p.write_text(
        text.replace(
            "no_valve_conductance_dm3_s_bar = 10.0", "no_valve_conductance_dm3_s_bar = 4.0"
        )
    )
    cal = load_calibration(p)
    assert (cal.no_valve_conductance_dm3_s_bar, cal.nc_valve_conductance_dm3_s_bar) == (4.0, 10.0)
    p.write_text(
        text.replace(
            "no_valve_conductance_dm3_s_bar = 10.0", "no_valve_conductance_dm3_s_bar = 0.1"
        )
    )
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    assert info.value.field == "adaptive.no_valve_conductance_dm3_s_bar"
    assert "out of range" in str(info.value)
    two = "no_valve_conductance_dm3_s_bar = 10.0\nnc_valve_conductance_dm3_s_bar = 10.0"
    old = text.replace(two, "valve_conductance_dm3_s_bar = 10.0")
    assert old != text
    p.write_text(old)
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    assert info.value.field == "adaptive.valve_conductance_dm3_s_bar"
    assert "unknown field" in str(info.value) and "no_valve_conductance_dm3_s_bar" in str(
        info.value
    )


@pytest.mark.parametrize(
    "key, value, ok",
    [
        ("step_pulse_ms", 30, True),
        ("break_pulse_ms", 10, True),
        ("quick_pulse_ms", 0, True),
        ("step_pulse_ms", 25, False),  # not a whole number of PulseN's 10 ms
        ("break_pulse_ms", 40, False),  # more than PulseN's 2 bits carry (30 ms)
        ("quick_pulse_ms", -10, False),
    ],
)
def test_a_valve_pulse_is_one_the_valve_command_carries(
    tmp_path: Path, key: str, value: int, ok: bool
) -> None:
    text = DEFAULT_PATH.read_text()
    line = re.compile(rf"^{key} = .*$", re.MULTILINE)  # the key's own line, not a comment
    assert line.search(text)
    p = tmp_path / "pulse.toml"
    p.write_text(line.sub(f"{key} = {value}", text, count=1))
    if ok:
        assert getattr(load_calibration(p), key) == value
        return
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    assert info.value.field == f"adaptive.{key}"
    assert str(p) in str(info.value) and info.value.fix


def test_a_pulse_as_long_as_the_tick_is_refused(tmp_path: Path) -> None:
    text = DEFAULT_PATH.read_text()
    p = tmp_path / "short_tick.toml"
    # A 20 ms tick: a 30 ms pulse would outlast it.
    p.write_text(
        re.sub(
            r"^step_pulse_ms = .*$",
            "step_pulse_ms = 30",
            text.replace("\ntick_period_s = 0.1", "\ntick_period_s = 0.02", 1),
            count=1,
            flags=re.MULTILINE,
        )
    )
    with pytest.raises(CalibrationError) as info:
        load_calibration(p)
    assert info.value.field == "adaptive.step_pulse_ms" and "20 ms tick" in str(info.value)
