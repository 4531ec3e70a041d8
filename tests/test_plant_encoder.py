"""Encoder emulation (plant_sim.encoder) against analytic pulse counts and edge times."""

from __future__ import annotations

import math

import pytest

from plant_sim.encoder import COUNT_MOD, TIME_MOD, EncoderBank, EncoderFault, edge_time_in_step
from plant_sim.faultspec import FaultSpecError
from plant_sim.params import N_WHEELSETS, load_params
from plant_sim.plant import Plant
from plant_sim.scenario import load_scenario


def test_wrap_constants() -> None:
    assert COUNT_MOD == 4096
    assert TIME_MOD == 1_048_576


@pytest.mark.parametrize(("omega", "d_theta", "h"), [(10.0, 0.05, 0.01), (200.0, 1.3, 0.01)])
def test_edge_time_constant_speed(omega, d_theta, h) -> None:
    # theta = omega tau  ->  tau = d_theta / omega (0.005 s, 0.0065 s).
    assert edge_time_in_step(d_theta, omega, omega, h) == pytest.approx(d_theta / omega, rel=1e-12)


@pytest.mark.parametrize(
    ("omega0", "omega1", "d_theta"),
    [(60.0, 50.0, 0.3), (50.0, 60.0, 0.3), (10.0, 0.0, 0.04), (0.0, 8.0, 0.02), (30.0, 29.0, 0.29)],
)
def test_edge_time_linear_speed(omega0, omega1, d_theta) -> None:
    h = 0.01
    alpha = (omega1 - omega0) / h
    # theta(tau) = omega0 tau + alpha tau^2 / 2 = d_theta: the root in [0, h] of
    # (alpha / 2) tau^2 + omega0 tau - d_theta = 0, by the textbook formula.
    if alpha == 0.0:
        expected = d_theta / omega0
    else:
        roots = [
            (-omega0 + sgn * math.sqrt(omega0 * omega0 + 2.0 * alpha * d_theta)) / alpha
            for sgn in (1.0, -1.0)
        ]
        expected = min(r for r in roots if -1e-15 <= r <= h + 1e-15)
    tau = edge_time_in_step(d_theta, omega0, omega1, h)
    assert tau == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert omega0 * tau + 0.5 * alpha * tau * tau == pytest.approx(d_theta, rel=1e-9)


def test_edge_time_stays_in_the_step() -> None:
    # A wheel that never reaches the angle within the step gives the step's end.
    assert edge_time_in_step(1.0, 10.0, 0.0, 0.01) == 0.01
    assert edge_time_in_step(0.0, 10.0, 10.0, 0.01) == 0.0


def _bank(offset_count: int, offset_us: int, drift_ppm: float, ppr: int = 100) -> EncoderBank:
    return EncoderBank(
        ppr,
        (offset_count,) + (0,) * 5,
        (offset_us,) + (0,) * 5,
        (drift_ppm,) + (0.0,) * 5,
    )


def _spin(bank: EncoderBank, omega: float, t_end: float, h: float) -> None:
    n = int(round(t_end / h))
    theta = 0.0
    for k in range(n):
        th1 = (k + 1) * h * omega  # exact angle at the step's end
        for j in range(N_WHEELSETS):
            bank.advance(j, theta, th1, omega, omega, k * h, h)
        theta = th1


@pytest.mark.parametrize(("drift_ppm", "offset_us"), [(0.0, 0), (20.0, 1_048_000), (-30.0, 7)])
def test_bank_constant_speed_for_one_second(drift_ppm, offset_us) -> None:
    omega = 20.123  # rad/s
    ppr = 100
    bank = _bank(4000, offset_us, drift_ppm, ppr)
    _spin(bank, omega, 1.0, 0.001)
    bank.latch(1.0)
    pitch = 2.0 * math.pi / ppr
    # 20.123 rad / (2 pi / 100) = 320.27 -> 320 edges; (320 + 4000) mod 4096 = 224.
    n_edges = math.floor(omega * 1.0 / pitch)
    assert n_edges == 320
    assert bank.pulse_count[0] == 224
    assert bank.pulse_count[1] == 320  # no offset
    # Edge 320 at t = 320 pitch / omega = 20.106193 / 20.123 = 0.9991648 s, read on the
    # encoder's clock (rate 1 + drift) to the microsecond below, then wrapped.
    t_edge = n_edges * pitch / omega
    assert t_edge == pytest.approx(0.9991648, abs=1e-7)
    expected = (math.floor(t_edge * (1.0 + drift_ppm * 1e-6) * 1e6) + offset_us) % 2**20
    assert bank.edge_time_us[0] == expected
    if offset_us == 1_048_000:
        # 999164.8 us * 1.00002 = 999184.8 -> 999184; + 1048000 wraps past
        # 2^20 = 1048576: 998608.
        assert expected == 998608
    assert bank.edge_time_us[1] == math.floor(t_edge * 1e6)


def test_bank_power_up_reading() -> None:
    bank = _bank(4095, 1_048_575, 0.0)
    assert bank.pulse_count[0] == 4095
    assert bank.edge_time_us[0] == 1_048_575  # power-up time of the clock
    _spin(bank, 20.123, 0.01, 0.001)  # 0.20123 rad: 3 edges
    bank.latch(0.01)
    assert bank.pulse_count[0] == (4095 + 3) % 4096 == 2
    assert bank.sample_time_us[0] == (10_000 + 1_048_575) % 2**20 == 9_999


def test_bank_locked_wheel_keeps_the_last_edge() -> None:
    bank = _bank(0, 0, 0.0)
    _spin(bank, 20.123, 0.1, 0.001)
    bank.latch(0.1)
    edge = bank.edge_time_us[0]
    count = bank.pulse_count[0]
    for k in range(10):  # no turning
        for j in range(N_WHEELSETS):
            bank.advance(j, 2.0123, 2.0123, 0.0, 0.0, 0.1 + k * 0.01, 0.01)
    bank.latch(0.2)
    assert (bank.pulse_count[0], bank.edge_time_us[0]) == (count, edge)
    assert bank.sample_time_us[0] == 200_000


def test_clock_wraps_at_20_bits() -> None:
    bank = _bank(0, 0, 0.0)
    # 2^20 us = 1.048576 s: the clock reads 0 again, then 1000 us later 1000.
    assert bank.clock_us(0, 1.048576) == 0
    assert bank.clock_us(0, 1.049576) == pytest.approx(1000, abs=1)
    assert bank.clock_us(0, 3.5) == 3_500_000 % 2**20 == 354_272


def test_clock_reading_with_drift_is_floored_exactly() -> None:
    """A clock running 20 ppm fast reads 1 000 020 us after exactly 1 s of plant time.

    Fails today: clock_us computes floor(t * (1 + 20e-6) * 1e6) in floating point, and
    1 + 20e-6 is stored a hair below its value, so the product is 1000019.99999... and
    floors to 1 us low. Same at every whole number of 10 ms samples (0.5 s -> 500009).
    """
    bank = _bank(0, 0, 20.0)
    assert bank.clock_us(0, 1.0) == 1_000_020
    assert bank.clock_us(0, 0.5) == 500_010
    bank.latch(1.0)
    assert bank.sample_time_us[0] == 1_000_020


def test_counts_from_a_plant_run_match_wheel_distance() -> None:
    """Latched count differences times 2 pi R / ppr track the integrated wheel travel
    (trapezoid of omega R over the plant's steps, integrated here), within one pulse,
    through locks and count wraps."""
    sc = load_scenario("paper-degraded-loaded", max_time_s=15.0)
    plant = Plant(load_params(sc.wagon), sc)
    ppr = sc.encoders.pulses_per_rev
    n_sample = plant.n_sample
    counts = [list(plant.encoders.pulse_count)]
    travel = [[0.0] * N_WHEELSETS]
    dist = [0.0] * N_WHEELSETS
    wrapped = False
    while not plant.done:
        w0 = list(plant.omega)
        plant.step()
        for j in range(N_WHEELSETS):
            dist[j] += 0.5 * (w0[j] + plant.omega[j]) * plant.h * plant.radius[j]
        if plant.n % n_sample == 0:
            counts.append(list(plant.encoders.pulse_count))
            travel.append(list(dist))
            wrapped |= any(c < p for c, p in zip(counts[-1], counts[-2], strict=True))
    assert wrapped  # 4096 pulses is about 118 m; the counters start at 0..3500
    for j in range(N_WHEELSETS):
        pitch_m = 2.0 * math.pi * sc.encoders.wheel_radius_m[j] / ppr
        total = 0
        for k in range(1, len(counts)):
            d = (counts[k][j] - counts[k - 1][j]) % 4096
            # Each sample's pulses against that sample's travel: within one pulse.
            assert abs(d * pitch_m - (travel[k][j] - travel[k - 1][j])) <= pitch_m + 1e-9
            total += d
        assert abs(total * pitch_m - travel[-1][j]) <= pitch_m + 1e-6
        assert travel[-1][j] > 100.0  # the wheels lock after ~110 m


# --- injected faults (EncoderBank.inject) ------------------------------------------------

OMEGA = 20.0  # rad/s, constant: wheel angle theta(t) = 20 t
PITCH = 2.0 * math.pi / 100  # rad per edge at 100 pulses per revolution


def _spin_and_latch(bank: EncoderBank, t_end: float, h: float = 0.001, every: int = 10) -> list:
    """Spin every wheel at OMEGA, latch every `every` steps; the latched readings."""
    readings = []
    for k in range(int(round(t_end / h))):
        for j in range(N_WHEELSETS):
            bank.advance(j, k * h * OMEGA, (k + 1) * h * OMEGA, OMEGA, OMEGA, k * h, h)
        if (k + 1) % every == 0:
            t = (k + 1) * h
            bank.latch(t)
            readings.append(
                (round(t, 6), bank.pulse_count[1], bank.edge_time_us[1], bank.sample_time_us[1])
            )
    return readings


def test_radius_fault_counts_scale_times_the_angle_from_its_onset() -> None:
    bank = _bank(0, 0, 0.0)
    bank.inject(EncoderFault("radius:wheel=1,scale=1.05,at=0.5"))
    _spin_and_latch(bank, 1.0)
    # From 0.5 s the encoder sees 10 rad + 1.05 x (theta - 10 rad): 20.5 rad at 1 s,
    # floor(20.5 / PITCH) = 326 edges; the healthy wheels see 20 rad: 318 edges.
    assert bank.pulses[0] == math.floor(20.5 / PITCH) == 326
    assert bank.pulses[1:] == [math.floor(20.0 / PITCH)] * 5 == [318] * 5
    # The last edge: 10 + 1.05 (20 t - 10) = 326 PITCH at t = 0.5 + (326 PITCH - 10) / 21.
    assert bank.last_edge_t[0] == pytest.approx(0.5 + (326 * PITCH - 10.0) / 21.0, abs=1e-9)


def test_radius_fault_above_one_counts_every_edge() -> None:
    """In a plant run the wheel sees every step, not only steps with a true edge: the
    encoder reading 5 % fast still advances about 5 % more every latch."""
    sc = load_scenario("paper-dry-loaded")
    plant = Plant(load_params(sc.wagon), sc)
    plant.encoders.inject(EncoderFault("radius:wheel=3,scale=1.05"))
    last = list(plant.encoders.pulses)
    while plant.t < 1.0 - 1e-9:  # before the brake: both wheels roll at the same speed
        plant.step()
        if plant.n % 10 == 0:
            now = plant.encoders.pulses
            d_faulty, d_true = now[2] - last[2], now[3] - last[3]
            assert abs(d_faulty - 1.05 * d_true) <= 1.0 + 1e-9, (plant.t, d_faulty, d_true)
            last = list(now)


@pytest.mark.parametrize("kind", ["stuck", "dead"])
def test_stuck_and_dead_freeze_the_reading_from_the_first_latch_at_onset(kind) -> None:
    bank = _bank(0, 0, 0.0)
    bank.inject(EncoderFault(f"{kind}:wheel=2,at=0.5"))
    readings = _spin_and_latch(bank, 1.0)
    # At 0.5 s: 10 rad, floor(10 / PITCH) = 159 edges, the 159th at 159 PITCH / 20 s.
    edge_us = math.floor(159 * PITCH / OMEGA * 1e6)
    for t, count, edge, sample in readings:
        if t < 0.5:
            assert count == math.floor(OMEGA * t / PITCH), t
            continue
        assert (count, edge) == (159, edge_us), t
        assert sample == (500_000 if kind == "stuck" else round(t * 1e6)), t
    # The wheel itself goes on turning: the bank counts on, the reading does not.
    assert bank.pulses[1] == math.floor(20.0 / PITCH)


def test_bad_encoder_faults_are_one_line_errors() -> None:
    with pytest.raises(FaultSpecError, match="fault 'dead': wheel=0 out of range; wheel"):
        EncoderFault("dead:wheel=0,at=1")
    with pytest.raises(FaultSpecError, match="unknown fault kind 'loss'; use one of stuck"):
        EncoderFault("loss:p=0.1")  # a gateway fault: not the plant's
    with pytest.raises(FaultSpecError, match="fault 'radius': missing scale"):
        EncoderFault("radius:wheel=1")
    bank = _bank(0, 0, 0.0)
    bank.inject(EncoderFault("stuck:wheel=4,at=1"))
    with pytest.raises(FaultSpecError, match="one encoder fault per wheel"):
        bank.inject(EncoderFault("dead:wheel=4,at=2"))
