"""firmware.fixed helpers on the shared edge-case table (CMSIS-DSP style).

EDGE_CASES is the one table of awkward integers; each row gives the value and what
every helper must return for it, worked out by hand from the C semantics.
"""

from __future__ import annotations

import pytest

from firmware import fixed

I32_MAX = 0x7FFFFFFF
I32_MIN = -0x80000000

# value, sat32, violations_i32, violations_i64
EDGE_CASES = [
    (0, 0, 0, 0),
    (1, 1, 0, 0),
    (-1, -1, 0, 0),
    (0x7FFFFFFF, I32_MAX, 0, 0),
    (0x80000000, I32_MAX, 1, 0),
    (-0x80000000, I32_MIN, 0, 0),
    (-0x80000001, I32_MIN, 1, 0),
    (0xFFFFFFFF, I32_MAX, 1, 0),
    (0x7FFFFFFFFFFFFFFF, I32_MAX, 1, 0),
    (0x8000000000000000, I32_MAX, 1, 1),
    (-0x8000000000000000, I32_MIN, 1, 0),
    (-0x8000000000000001, I32_MIN, 1, 1),
]


@pytest.mark.parametrize("x, sat, v32, v64", EDGE_CASES)
def test_saturation_and_width_checks(x: int, sat: int, v32: int, v64: int) -> None:
    assert fixed.sat32(x) == sat
    assert fixed.violations_i32(x) == v32
    assert fixed.violations_i64(x) == v64


# new, old, pulses between (12-bit wrap)
COUNT_CASES = [(1, 0, 1), (0, 4095, 1), (5, 4090, 11), (4095, 0, 4095), (7, 7, 0), (0, 1, 4095)]


@pytest.mark.parametrize("new, old, expected", COUNT_CASES)
def test_count_wrap(new: int, old: int, expected: int) -> None:
    assert fixed.delta_count(new, old) == expected


# new, old, microseconds between (20-bit wrap)
CLOCK_CASES = [
    (0, (1 << 20) - 1, 1),
    (50_000, (1 << 20) - 50_000, 100_000),
    (100_000, 0, 100_000),
    ((1 << 20) - 1, 0, (1 << 20) - 1),
    (3, 3, 0),
]


@pytest.mark.parametrize("new, old, expected", CLOCK_CASES)
def test_clock_wrap(new: int, old: int, expected: int) -> None:
    assert fixed.delta_clock(new, old) == expected


# C99: truncation toward zero, remainder takes the sign of the dividend
DIV_CASES = [
    (7, 2, 3),
    (-7, 2, -3),
    (7, -2, -3),
    (-7, -2, 3),
    (-6, 3, -2),
    (6, -3, -2),
    (0, 5, 0),
    (-1, 65536, 0),
    (-0x80000000, 1, -0x80000000),
    (0x7FFFFFFF * 65536, 0x7FFFFFFF, 65536),
    (5, 0, 0),  # undefined in C; documented to return 0
]


@pytest.mark.parametrize("n, d, q", DIV_CASES)
def test_div_trunc_is_c_division(n: int, d: int, q: int) -> None:
    assert fixed.div_trunc(n, d) == q


@pytest.mark.parametrize(
    "x, scale, q",
    [
        (-0.15, 65536, -9830),  # a_min * dt: -9830.4
        (0.035, 65536, 2294),  # 3.5 %: 2293.76
        (0.01, 65536, 655),  # 1 %: 655.36
        (3 / 3.6, 65536, 54613),  # 3 km/h: 54613.33
        (2.5, 1, 3),  # ties away from zero
        (-2.5, 1, -3),
        (0.1, 1_000_000, 100_000),
    ],
)
def test_to_fixed_rounds_to_nearest(x: float, scale: int, q: int) -> None:
    assert fixed.to_fixed(x, scale) == q


def test_documented_error_constants() -> None:
    # The doc promises these exact magnitudes; the comparison tests rely on them.
    assert fixed.SPEED_ERROR_MPS == 2 / 65536
    assert fixed.ACCEL_DT_ERROR_MPS == 0.5 / 65536
    assert fixed.Q16_ONE == 65536
    assert fixed.creep_error_bound(1.0, 1.0, 1.0, 0.0) == float("inf")
    # 20 m/s, wheel 19.6 m/s, both errors 2 LSB: (2 + 0.98 * 2) LSB / ~20 m/s + 1 LSB.
    e = 2 / 65536
    b = fixed.creep_error_bound(20.0, 19.6, e, e)
    assert abs(b - (1 / 65536 + (e + 19.6 * e / 20.0) / (20.0 - e))) < 1e-15
    assert 1.8e-5 < b < 1.9e-5  # 1.53e-5 + 3.0e-6
