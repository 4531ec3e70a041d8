"""Six encoders as a board's input stage sees them (docs/seams.md).

Each encoder counts pulse edges of a toothed wheel (`pulses_per_rev` per turn) in a
12-bit wrapping counter and latches, at each sample, the count, the time of the
latest edge and the sample time, both in its own free-running 20-bit microsecond
clock (an offset from plant time and a drift in ppm). Edge times are exact within
the plant's integration: the wheel angle is integrated with the trapezoidal rule,
so within a step the angle is quadratic in time and an edge's time is the root of
that quadratic. There is no tooth-spacing error, jitter or missing tooth: add those
as faults, not as noise painted on a speed.

Injected faults (the HIL fault campaign's stuck, dead and radius, grammar in
plant_sim.faultspec) enter through `EncoderBank.inject`: a radius fault scales the
angle the encoder counts, a stuck or dead one changes the latched reading.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

from plant_sim.faultspec import ENCODER_KINDS, FaultSpecError, parse_fault

COUNT_BITS = 12
TIME_BITS = 20
COUNT_MOD = 1 << COUNT_BITS
TIME_MOD = 1 << TIME_BITS


def edge_time_in_step(d_theta: float, omega0: float, omega1: float, h: float) -> float:
    """Time tau in [0, h] at which theta(tau) - theta(0) = d_theta, where theta is
    the trapezoidal-rule angle: theta(tau) = omega0 tau + (omega1 - omega0) tau^2 / (2h).
    """
    alpha = (omega1 - omega0) / h
    disc = omega0 * omega0 + 2.0 * alpha * d_theta
    root = math.sqrt(disc) if disc > 0.0 else 0.0
    den = omega0 + root
    if den <= 0.0:
        return h
    tau = 2.0 * d_theta / den
    return min(h, max(0.0, tau))


class Reading(NamedTuple):
    """One latched reading as the board receives it (all wrapped)."""

    pulse_count: int
    edge_time_us: int
    sample_time_us: int


class EncoderFault:
    """One injected encoder fault, from its spec (e.g. ``stuck:wheel=2,at=3``).

    From plant time `at_s` on: ``stuck`` freezes the whole reading (count, edge and
    sample time); ``dead`` gives no more pulses (count and edge time frozen, sample
    time runs); ``radius`` makes the encoder count `scale` times the wheel's angle
    turned since then, as a wrongly calibrated wheel diameter does. Raises
    FaultSpecError for a bad spec.
    """

    def __init__(self, spec: str) -> None:
        f = parse_fault(spec, ENCODER_KINDS)
        self.spec = f.text
        self.kind = f.kind
        self.j = int(f.params["wheel"]) - 1
        self.at_s = f.get("at", 0.0)
        self.scale = f.get("scale", 1.0)
        self._frozen: Reading | None = None
        self._base_rad: float | None = None  # wheel angle at the onset (radius)

    def _on(self, t: float) -> bool:
        return t >= self.at_s - 1e-9

    def attach(self, plant: _HasEncoders) -> None:
        """Inject this fault into the plant's encoder bank."""
        plant.encoders.inject(self)

    def angle(self, t0: float, theta0: float, theta1: float) -> tuple[float, float, float]:
        """(theta0, theta1, rate factor) the encoder counts for a step from t0."""
        if self.kind != "radius" or not self._on(t0):
            return theta0, theta1, 1.0
        if self._base_rad is None:
            self._base_rad = theta0
        b, sc = self._base_rad, self.scale
        return b + (theta0 - b) * sc, b + (theta1 - b) * sc, sc

    def reading(self, t: float, count: int, edge: int, sample: int) -> Reading:
        """The reading the faulty encoder gives at plant time t instead of the true one."""
        if self.kind == "radius" or not self._on(t):
            return Reading(count, edge, sample)
        if self._frozen is None:
            self._frozen = Reading(count, edge, sample)
        if self.kind == "stuck":
            return self._frozen
        return Reading(self._frozen.pulse_count, self._frozen.edge_time_us, sample)  # dead


class EncoderBank:
    """The six encoders' counters, clocks and latched readings (written in place)."""

    def __init__(
        self,
        pulses_per_rev: int,
        count_offset: tuple[int, ...],
        clock_offset_us: tuple[int, ...],
        clock_drift_ppm: tuple[float, ...],
    ) -> None:
        self.pitch_rad = 2.0 * math.pi / pulses_per_rev
        self.count_offset = tuple(count_offset)
        self.clock_offset_us = tuple(clock_offset_us)
        self.clock_rate = tuple(1.0 + d * 1e-6 for d in clock_drift_ppm)
        n = len(count_offset)
        self.pulses = [0] * n  # edges seen since power-up (not wrapped)
        self.last_edge_t = [0.0] * n  # plant time of the latest edge (power-up: 0)
        self.latched_pulses = [0] * n  # pulses at the previous latch
        # Latched readings, as the board reads them:
        self.pulse_count = [c % COUNT_MOD for c in count_offset]
        self.edge_time_us = [self.clock_us(j, 0.0) for j in range(n)]
        self.sample_time_us = [self.clock_us(j, 0.0) for j in range(n)]
        self.faults: list[EncoderFault | None] = [None] * n  # injected, per encoder
        self.faulty = False  # any fault injected: the plant calls `advance` every step

    def inject(self, fault: EncoderFault) -> None:
        """Make encoder `fault.j` faulty from `fault.at_s` on (one fault per encoder)."""
        if self.faults[fault.j] is not None:
            raise FaultSpecError(f"at most one encoder fault per wheel; wheel={fault.j + 1} twice")
        self.faults[fault.j] = fault
        self.faulty = True

    def clock_us(self, j: int, t: float) -> int:
        """Encoder j's clock reading at plant time t, wrapped to 20 bits."""
        # Rounded to the ns first, so exact-µs instants do not read 1 µs low through the
        # binary representation of (1 + drift * 1e-6).
        ns = round(t * self.clock_rate[j] * 1e9)
        return (ns // 1000 + self.clock_offset_us[j]) % TIME_MOD

    def advance(
        self,
        j: int,
        theta0: float,
        theta1: float,
        omega0: float,
        omega1: float,
        t0: float,
        h: float,
    ) -> None:
        """Account for wheel j turning from theta0 to theta1 during [t0, t0 + h].

        Without faults the plant calls this only for a step with an edge."""
        fault = self.faults[j]
        if fault is not None:
            theta0, theta1, rate = fault.angle(t0, theta0, theta1)
            omega0, omega1 = omega0 * rate, omega1 * rate
        pitch = self.pitch_rad
        k1 = int(theta1 // pitch)
        if k1 > self.pulses[j]:
            self.pulses[j] = k1
            self.last_edge_t[j] = t0 + edge_time_in_step(k1 * pitch - theta0, omega0, omega1, h)

    def latch(self, t: float) -> None:
        """Latch every encoder's reading at plant time t."""
        edge_us = self.edge_time_us
        sample_us = self.sample_time_us
        count = self.pulse_count
        pulses = self.pulses
        latched = self.latched_pulses
        offset = self.count_offset
        clock_us = self.clock_us
        for j in range(len(pulses)):
            count[j] = (pulses[j] + offset[j]) % COUNT_MOD
            if latched[j] != pulses[j]:
                latched[j] = pulses[j]
                edge_us[j] = clock_us(j, self.last_edge_t[j])
            sample_us[j] = clock_us(j, t)
        if self.faulty:
            for f in self.faults:
                if f is not None:
                    j = f.j
                    count[j], edge_us[j], sample_us[j] = f.reading(
                        t, count[j], edge_us[j], sample_us[j]
                    )


class _HasEncoders(Protocol):
    encoders: EncoderBank
