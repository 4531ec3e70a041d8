"""Polach wheel-rail creep force, paper eq (5)-(9), and its peak along creep.

Forces here are per wheel, positive when they brake the vehicle (the wheel turns
slower than it rolls, creep s > 0). The paper writes eq (6) with a minus sign for
the force on the vehicle; the sign is applied by the caller. The model has no
lateral creep, spin or third-body dynamics: adhesion depends on creep, speed and
load only, as in the paper.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

from plant_sim.params import Contact, PolachSet

_TWO_OVER_PI = 2.0 / math.pi


@dataclass(frozen=True)
class ContactPatch:
    """What eq (7) needs of the contact for one wheel load: K = G pi a b c11 / 4."""

    wheel_load_n: float
    stiffness_n: float  # G pi a b c11 / 4 [N]; eq (7): eps = K s / (N mu)


def contact_patch(contact: Contact, wheel_load_n: float) -> ContactPatch:
    """Hertz semi-axes scale with the cube root of the load (Hertz theory)."""
    scale = (wheel_load_n / contact.wheel_load_ref_n) ** (1.0 / 3.0)
    a = contact.semi_axis_a_ref_m * scale
    b = contact.semi_axis_b_ref_m * scale
    k = contact.shear_modulus_pa * math.pi * a * b * contact.kalker_c11 / 4.0
    return ContactPatch(wheel_load_n=wheel_load_n, stiffness_n=k)


def friction_coefficient(p: PolachSet, slip_velocity_mps: float) -> float:
    """Eq (8): mu = mu0 [(1 - A) exp(-B w) + A], w = |s| v (eq 9) in m/s."""
    return p.mu0 * ((1.0 - p.a) * math.exp(-p.b_s_per_m * slip_velocity_mps) + p.a)


ForceAndSlope = Callable[[float, float], tuple[float, float]]
"""(creep, speed m/s) -> (force N, dForce/dcreep N): see `creep_law`."""


def creep_law(p: PolachSet, patch: ContactPatch, wheels: int = 1) -> ForceAndSlope:
    """Eq (6)-(9) for one Polach set on one contact patch, as a function of (creep, speed).

    It returns (F, dF/ds). `wheels` wheels share the patch's load (a wheelset is two):
    F is theirs together [N], positive when braking, odd in creep; dF/ds is its
    derivative with respect to creep [N per unit creep], even in creep, analytic (mu
    depends on creep through w = |s| v, eq 9). The wheelset integrator needs both at
    nearly every Newton iterate, so they are computed together; the law is a closure
    over its constants because the integrator calls it some 10^5 times a run and a
    closure reads constants faster than a method reads attributes.
    """
    mu0, a, b, k_a, k_s = p.mu0, p.a, p.b_s_per_m, p.k_a, p.k_s
    stiffness_n = patch.stiffness_n
    wheel_load_n = patch.wheel_load_n
    c = _TWO_OVER_PI * wheel_load_n * wheels  # eq (6) prefactor, all wheels
    exp, atan = math.exp, math.atan

    def force_and_slope(creep: float, speed_mps: float) -> tuple[float, float]:
        # F = (2/pi) N mu [kA eps / (1 + (kA eps)^2) + atan(kS eps)] (6),
        # eps = K s / (N mu) (7), mu = mu0 [(1 - A) exp(-B w) + A] (8), w = |s| v (9)
        s = creep if creep >= 0.0 else -creep
        e = exp(-b * s * speed_mps)
        mu = mu0 * ((1.0 - a) * e + a)
        dmu = -mu0 * (1.0 - a) * b * speed_mps * e  # d mu / d s
        inv = stiffness_n / (wheel_load_n * mu)  # eps = inv * s
        eps = inv * s
        ka_eps = k_a * eps
        ks_eps = k_s * eps
        den = 1.0 + ka_eps * ka_eps
        g = ka_eps / den + atan(ks_eps)
        f = c * mu * g
        dg = k_a * (1.0 - ka_eps * ka_eps) / (den * den) + k_s / (1.0 + ks_eps * ks_eps)
        # d eps / d s = inv * (1 - s dmu / mu), as eps = K s / (N mu(s))
        df = c * (dmu * g + mu * dg * inv * (1.0 - s * dmu / mu))
        return (f, df) if creep >= 0.0 else (-f, df)

    return force_and_slope


def creep_force(p: PolachSet, patch: ContactPatch, creep: float, speed_mps: float) -> float:
    """Eq (6)-(9): longitudinal force of one wheel [N], odd in creep."""
    return creep_law(p, patch)(creep, speed_mps)[0]


def creep_force_and_slope(
    p: PolachSet, patch: ContactPatch, creep: float, speed_mps: float
) -> tuple[float, float]:
    """Force of one wheel [N] and its derivative with respect to creep [N per unit creep]."""
    return creep_law(p, patch)(creep, speed_mps)


def peak_force(p: PolachSet, patch: ContactPatch, speed_mps: float) -> tuple[float, float]:
    """Largest braking force over creep in (0, 1] at this speed: (force N, creep).

    A log-spaced scan then a golden-section refinement; the curve has one maximum
    on (0, 1] for Table 1's sets.
    """
    law = creep_law(p, patch)
    best_s, best_f = 1.0, law(1.0, speed_mps)[0]
    n_scan = 240
    for i in range(n_scan + 1):
        s = 10.0 ** (-5.0 + 5.0 * i / n_scan)
        f = law(s, speed_mps)[0]
        if f > best_f:
            best_s, best_f = s, f
    lo, hi = best_s / 10 ** (5.0 / n_scan), min(1.0, best_s * 10 ** (5.0 / n_scan))
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(60):
        m1 = hi - ratio * (hi - lo)
        m2 = lo + ratio * (hi - lo)
        if law(m1, speed_mps)[0] >= law(m2, speed_mps)[0]:
            hi = m2
        else:
            lo = m1
    s = 0.5 * (lo + hi)
    f = law(s, speed_mps)[0]
    return (f, s) if f >= best_f else (best_f, best_s)


@dataclass(frozen=True)
class PeakTable:
    """Peak force per wheel against speed, on a uniform speed grid, for interpolation."""

    dv_mps: float
    force_n: tuple[float, ...]
    creep: tuple[float, ...]

    def at(self, speed_mps: float) -> tuple[float, float]:
        x = max(0.0, speed_mps) / self.dv_mps
        i = int(x)
        last = len(self.force_n) - 1
        if i >= last:
            return self.force_n[last], self.creep[last]
        fr = x - i
        f = self.force_n[i] + fr * (self.force_n[i + 1] - self.force_n[i])
        c = self.creep[i] + fr * (self.creep[i + 1] - self.creep[i])
        return f, c


@lru_cache(maxsize=32)
def peak_table(
    p: PolachSet, patch: ContactPatch, v_max_mps: float = 45.0, dv_mps: float = 0.25
) -> PeakTable:
    """Tabulate `peak_force` from 0 to v_max every dv.

    Interpolation error < 0.1 % in force above 0.25 m/s; in the first cell (below
    0.9 km/h, where the WSP is off anyway) the force is within 0.3 % but the creep at
    the peak moves from 1.0 to 0.28 and is not interpolated well.
    """
    n = int(round(v_max_mps / dv_mps))
    forces = []
    creeps = []
    for i in range(n + 1):
        f, s = peak_force(p, patch, i * dv_mps)
        forces.append(f)
        creeps.append(s)
    return PeakTable(dv_mps=dv_mps, force_n=tuple(forces), creep=tuple(creeps))
