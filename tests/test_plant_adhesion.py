"""Polach creep force, paper eq (5)-(9) and Table 1, against independent values.

The reference values are worked out by hand from the paper's equations (the
arithmetic is in the comments) or by `_polach_ref`, a few lines written here from
eq (6)-(9) that share no code with plant_sim.adhesion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_sim.adhesion import (
    ContactPatch,
    contact_patch,
    creep_force,
    creep_force_and_slope,
    friction_coefficient,
    peak_force,
    peak_table,
)
from plant_sim.params import PolachSet, load_params

# Paper Table 1: (mu0, kA, kS, A, B [s/m]).
TABLE1 = {
    "dry": (0.42, 0.6, 0.59, 0.43, 0.42),
    "degraded": (0.08, 0.38, 0.13, 0.4, 0.20),
}
# Contact values of plant_sim/params/base/sdggmrss.toml (docs/physics.md, Wheel-rail
# contact): G, c11, a_ref, b_ref, N_ref.
G_PA = 8.2e10
C11 = 4.5
A_REF_M = 0.0072
B_REF_M = 0.0054
N_REF_N = 1.0e5
# Loaded wagon: 120 t on 12 wheels.
N_LOADED = 120000.0 * 9.80665 / 12.0  # 98066.5 N


def _set(cond: str) -> PolachSet:
    mu0, ka, ks, a, b = TABLE1[cond]
    return PolachSet(mu0=mu0, k_a=ka, k_s=ks, a=a, b_s_per_m=b)


def _stiffness_ref(n: float) -> float:
    """K = G pi a b c11 / 4 with Hertz semi-axes scaled by (N / N_ref)^(1/3)."""
    scale = (n / N_REF_N) ** (1.0 / 3.0)
    return G_PA * math.pi * (A_REF_M * scale) * (B_REF_M * scale) * C11 / 4.0


def _polach_ref(cond: str, n: float, s: np.ndarray | float, v: float) -> np.ndarray:
    """Eq (6)-(9) written out afresh, vectorised, braking positive."""
    mu0, ka, ks, a, b = TABLE1[cond]
    s = np.asarray(s, dtype=float)
    mu = mu0 * ((1.0 - a) * np.exp(-b * np.abs(s) * v) + a)  # eq (8), (9)
    eps = _stiffness_ref(n) * np.abs(s) / (n * mu)  # eq (7)
    f = 2.0 * n * mu / np.pi * (ka * eps / (1.0 + (ka * eps) ** 2) + np.arctan(ks * eps))
    return np.sign(s) * f


@pytest.fixture(scope="module")
def contact():
    return load_params("loaded").contact


def test_parameter_file_holds_table1(contact) -> None:
    for cond in ("dry", "degraded"):
        p = getattr(contact, cond)
        assert (p.mu0, p.k_a, p.k_s, p.a, p.b_s_per_m) == TABLE1[cond]
    assert (contact.shear_modulus_pa, contact.kalker_c11) == (G_PA, C11)


def test_contact_patch_stiffness_by_hand(contact) -> None:
    # At the reference load: K = 8.2e10 * pi * 0.0072 * 0.0054 * 4.5 / 4
    #   = 8.2e10 * 3.888e-5 = 3.18816e6;  * pi = 1.001593e7;  * 1.125 = 1.126789e7 N.
    assert contact_patch(contact, 1.0e5).stiffness_n == pytest.approx(1.126789e7, rel=1e-6)
    # a, b each scale with N^(1/3), so K scales with N^(2/3): eight times the load,
    # four times the stiffness.
    k8 = contact_patch(contact, 8.0e5).stiffness_n
    assert k8 == pytest.approx(4.0 * 1.126789e7, rel=1e-6)


@pytest.mark.parametrize(
    ("cond", "n", "s", "v", "expected"),
    [
        # degraded, N = 1e5 N (K = 1.126789e7), s = 0.02, v = 20 m/s:
        #   w = 0.4 m/s; exp(-0.2 * 0.4) = 0.9231163; mu = 0.08 (0.6 * 0.9231163 + 0.4)
        #   = 0.0763096; eps = 1.126789e7 * 0.02 / (1e5 * 0.0763096) = 29.53204;
        #   kA eps = 11.22217 -> 11.22217 / (1 + 125.937) = 0.0884073;
        #   atan(0.13 * 29.53204 = 3.839165) = 1.315985;
        #   F = 2 * 1e5 * 0.0763096 / pi * (0.0884073 + 1.315985) = 6822.56 N.
        ("degraded", 1.0e5, 0.02, 20.0, 6822.56),
        # dry, N = 1e5 N, s = 0.005, v = 30 m/s:
        #   w = 0.15; exp(-0.42 * 0.15) = 0.9389435; mu = 0.42 (0.57 * 0.9389435 + 0.43)
        #   = 0.4053831; eps = 1.126789e7 * 0.005 / (1e5 * 0.4053831) = 1.389783;
        #   kA eps = 0.8338696 -> 0.8338696 / 1.695339 = 0.4918602;
        #   atan(0.59 * 1.389783 = 0.8199718) = 0.6868008;
        #   F = 2e5 * 0.4053831 / pi * 1.178661 = 30418.3 N.
        ("dry", 1.0e5, 0.005, 30.0, 30418.3),
        # degraded, loaded wheel N = 98066.5 N: a = 7.15329 mm, b = 5.36497 mm,
        #   K = 1.126789e7 * (0.980665)^(2/3) = 1.112217e7; s = 0.1, v = 10 m/s:
        #   w = 1; exp(-0.2) = 0.8187308; mu = 0.08 (0.6 * 0.8187308 + 0.4) = 0.0712991;
        #   eps = 1.112217e6 / (98066.5 * 0.0712991) = 159.0688;
        #   kA eps = 60.44615 -> 0.0165391; atan(20.67895) = 1.522476;
        #   F = 2 * 98066.5 * 0.0712991 / pi * 1.539015 = 6850.58 N.
        ("degraded", N_LOADED, 0.1, 10.0, 6850.58),
        # dry, loaded wheel, s = 0.05, v = 5 m/s:
        #   w = 0.25; exp(-0.105) = 0.9003245; mu = 0.42 (0.57 * 0.9003245 + 0.43)
        #   = 0.3961377; eps = 1.112217e7 * 0.05 / (98066.5 * 0.3961377) = 14.31505;
        #   kA eps = 8.589028 -> 0.1148705; atan(8.445878) = 1.452944;
        #   F = 2 * 98066.5 * 0.3961377 / pi * 1.567815 = 38774.1 N.
        ("dry", N_LOADED, 0.05, 5.0, 38774.1),
    ],
)
def test_creep_force_by_hand(contact, cond, n, s, v, expected) -> None:
    patch = contact_patch(contact, n)
    p = _set(cond)
    assert creep_force(p, patch, s, v) == pytest.approx(expected, rel=2e-6)
    f, _ = creep_force_and_slope(p, patch, s, v)
    assert f == pytest.approx(expected, rel=2e-6)


def test_friction_coefficient_eq8() -> None:
    # mu = 0.08 (0.6 exp(-0.2 * 5) + 0.4) = 0.08 (0.6 * 0.3678794 + 0.4) = 0.0496582
    assert friction_coefficient(_set("degraded"), 5.0) == pytest.approx(0.0496582, rel=1e-6)
    assert friction_coefficient(_set("dry"), 0.0) == pytest.approx(0.42)
    # Far into sliding mu tends to A mu0.
    assert friction_coefficient(_set("dry"), 1e4) == pytest.approx(0.43 * 0.42)


@pytest.mark.parametrize("cond", ["dry", "degraded"])
def test_creep_force_matches_reference_on_a_grid(contact, cond) -> None:
    for n in (3.0e4, N_LOADED, 1.2e5):
        patch = contact_patch(contact, n)
        for v in (0.0, 0.5, 5.0, 27.8, 33.3):
            for s in (1e-5, 1e-3, 0.01, 0.03, 0.2, 1.0, -0.004, -0.5):
                ref = float(_polach_ref(cond, n, s, v))
                assert creep_force(_set(cond), patch, s, v) == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("cond", ["dry", "degraded"])
def test_creep_force_is_odd(contact, cond) -> None:
    patch = contact_patch(contact, N_LOADED)
    p = _set(cond)
    assert creep_force(p, patch, 0.0, 20.0) == 0.0
    for s in (1e-6, 0.002, 0.05, 0.7):
        for v in (0.0, 3.0, 30.0):
            f = creep_force(p, patch, s, v)
            assert f > 0.0
            assert creep_force(p, patch, -s, v) == -f
            fp, dp = creep_force_and_slope(p, patch, s, v)
            fm, dm = creep_force_and_slope(p, patch, -s, v)
            assert fm == -fp
            assert dm == pytest.approx(dp)  # derivative of an odd function is even


@pytest.mark.parametrize("cond", ["dry", "degraded"])
@pytest.mark.parametrize("v", [0.5, 10.0, 33.3])
@pytest.mark.parametrize("s", [2e-4, 0.003, 0.02, 0.1, 0.6, -0.01])
def test_slope_against_central_difference(contact, cond, v, s) -> None:
    patch = contact_patch(contact, N_LOADED)
    p = _set(cond)
    _, slope = creep_force_and_slope(p, patch, s, v)
    d = 1e-6 * abs(s)
    fd = (creep_force(p, patch, s + d, v) - creep_force(p, patch, s - d, v)) / (2.0 * d)
    assert slope == pytest.approx(fd, rel=1e-5, abs=1e-3 * N_LOADED)


def test_slope_near_zero_creep_is_the_linear_stiffness(contact) -> None:
    # For eps -> 0: F -> (2 N mu / pi) (kA + kS) K s / (N mu) = (2 / pi) (kA + kS) K s.
    patch = contact_patch(contact, 1.0e5)
    for cond in ("dry", "degraded"):
        _, ka, ks, _, _ = TABLE1[cond]
        _, slope = creep_force_and_slope(_set(cond), patch, 1e-9, 20.0)
        assert slope == pytest.approx(2.0 / math.pi * (ka + ks) * 1.126789e7, rel=1e-4)


@pytest.mark.parametrize("cond", ["dry", "degraded"])
@pytest.mark.parametrize("v", [0.0, 2.8, 16.7, 27.8, 33.3])
def test_peak_force_against_dense_scan(contact, cond, v) -> None:
    patch = contact_patch(contact, N_LOADED)
    s = np.logspace(-5.0, 0.0, 200_001)
    f = _polach_ref(cond, N_LOADED, s, v)
    i = int(np.argmax(f))
    f_peak, s_peak = peak_force(_set(cond), patch, v)
    assert f_peak == pytest.approx(float(f[i]), rel=1e-7)
    assert f_peak >= float(f[i]) * (1.0 - 1e-12)
    assert s_peak == pytest.approx(float(s[i]), rel=5e-3)


def test_degraded_peak_and_full_sliding(contact) -> None:
    """docs/physics.md, "Wheel-rail contact (Polach)": the degraded peak sits at several %
    of creep and ~0.06-0.07 N between 10 and 120 km/h; full sliding gives well under it
    at speed."""
    patch = contact_patch(contact, N_LOADED)
    p = _set("degraded")
    for kmh in (10, 20, 40, 60, 80, 100, 120):
        v = kmh / 3.6
        f_peak, s_peak = peak_force(p, patch, v)
        # Measured with these parameters: 0.0758 N at 10 km/h down to 0.0667 N at
        # 120 km/h, so the band is a little wider than docs/physics.md's "about 0.06 to 0.07".
        assert 0.06 < f_peak / N_LOADED < 0.078, kmh
        assert 0.02 < s_peak < 0.1, kmh  # "several percent"
        slide = creep_force(p, patch, 1.0, v)
        assert slide < f_peak
        if kmh >= 60:
            # Below half of the peak at speed (0.47-0.48 of it here).
            assert slide < 0.5 * f_peak, kmh
    # The paper's thresholds (1-3.5 %) sit on the rising branch at 100 km/h.
    f_peak, s_peak = peak_force(p, patch, 100 / 3.6)
    assert s_peak > 0.025


def test_peak_table_interpolates_peak_force(contact) -> None:
    patch = contact_patch(contact, N_LOADED)
    p = _set("degraded")
    table = peak_table(p, patch)
    # Above the first grid cell (0.25 m/s): in [0, 0.25] m/s the peak moves from
    # s = 1 to s = 0.28 and linear interpolation is 0.25 % off (see the report).
    for v in (0.3, 3.3, 13.7, 27.77, 41.0):
        f, s = peak_force(p, patch, v)
        ft, st = table.at(v)
        assert ft == pytest.approx(f, rel=1e-3)
        if v > 3.0:  # the peak creep moves fast at walking pace
            assert st == pytest.approx(s, rel=1e-2)


def test_zero_speed_is_finite(contact) -> None:
    patch = contact_patch(contact, N_LOADED)
    for cond in ("dry", "degraded"):
        mu0 = TABLE1[cond][0]
        for s in (0.0, 1e-6, 0.5, 1.0, -1.0):
            f, df = creep_force_and_slope(_set(cond), patch, s, 0.0)
            assert math.isfinite(f) and math.isfinite(df)
            # Bound of eq (6): (2 / pi) (1/2 + pi/2) = 1.318 times mu0 N.
            assert abs(f) <= 1.32 * mu0 * N_LOADED
        # At v = 0, mu = mu0 for every creep: full sliding gives ~mu0 N.
        assert creep_force(_set(cond), patch, 1.0, 0.0) == pytest.approx(
            float(_polach_ref(cond, N_LOADED, 1.0, 0.0)), rel=1e-12
        )


def test_contact_patch_is_a_plain_record() -> None:
    patch = ContactPatch(wheel_load_n=1.0e5, stiffness_n=1.126789e7)
    # Built directly, without contact_patch(): the first hand value again.
    assert creep_force(_set("degraded"), patch, 0.02, 20.0) == pytest.approx(6822.56, rel=2e-6)
