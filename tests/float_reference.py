"""Test-only references: the controller logic in floats, and a synthetic encoder.

``FloatCore`` is the paper's controller (sec. 3, eq 14-17, Table 2) written again from
the paper and docs/seams.md in plain float arithmetic, with the same reading-handling
rules as firmware.wheel_speed (seeding, lower-bound time since edge, gap re-seeding)
done on the same raw integers.  It shares no code with firmware; the tests compare the
two tick by tick.

``EncoderSim`` turns a wheel speed profile into readings like a real encoder: pulse
edges where the rolled distance crosses multiples of the pitch, a 12-bit wrapping
count with an offset, a 20-bit microsecond clock with an offset, the latest edge time
being that of the last edge at or before the sample (power-up time before any edge).
It cannot model tooth-spacing errors, clock drift or missing pulses.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

COUNT_MASK = 0xFFF
CLOCK_MOD = 1 << 20
CLOCK_MASK = CLOCK_MOD - 1
BOGIE_OFF, BOGIE_FILL, BOGIE_HOLD, BOGIE_RELEASE = 0, 1, 2, 3


class EncoderSim:
    """One wheelset's encoder.  Speed is piecewise linear between ``drive_to`` knots."""

    def __init__(
        self,
        radius_m: float,
        ppr: int,
        clock_offset_us: int = 0,
        count_offset: int = 0,
        phase: float = 0.0,
        v0: float = 0.0,
    ) -> None:
        self.pitch = 2.0 * math.pi * radius_m / ppr
        self.clock_offset_us = clock_offset_us
        self.count_offset = count_offset
        self.phase = phase * self.pitch  # distance already rolled into the first pitch
        self.t = [0.0]
        self.s = [0.0]
        self.v = [v0]

    def drive_to(self, t: float, v: float) -> None:
        """Speed goes linearly from the last knot's speed to v (>= 0) at time t."""
        assert t > self.t[-1] and v >= 0.0
        h = t - self.t[-1]
        self.s.append(self.s[-1] + 0.5 * (self.v[-1] + v) * h)
        self.t.append(t)
        self.v.append(v)

    def distance_at(self, t: float) -> float:
        i = bisect.bisect_right(self.t, t) - 1
        if i >= len(self.t) - 1:
            return self.s[-1]
        tau = t - self.t[i]
        a = (self.v[i + 1] - self.v[i]) / (self.t[i + 1] - self.t[i])
        return self.s[i] + self.v[i] * tau + 0.5 * a * tau * tau

    def time_of_distance(self, d: float) -> float:
        """Earliest time at which the rolled distance reaches d (d <= distance so far)."""
        i = bisect.bisect_left(self.s, d)
        if i == 0:
            return 0.0
        i -= 1  # segment [i, i+1] holds the crossing
        if i >= len(self.t) - 1:
            return self.t[-1]
        h = self.t[i + 1] - self.t[i]
        a = (self.v[i + 1] - self.v[i]) / h
        rem = d - self.s[i]
        v0 = self.v[i]
        disc = v0 * v0 + 2.0 * a * rem
        den = v0 + math.sqrt(disc if disc > 0.0 else 0.0)
        if den <= 0.0:
            return self.t[i + 1]
        return self.t[i] + min(h, max(0.0, 2.0 * rem / den))

    def clock(self, t: float) -> int:
        return (int(math.floor(t * 1e6)) + self.clock_offset_us) & CLOCK_MASK

    def read(self, t_sample: float) -> tuple[int, int, int]:
        """(pulse_count, edge_time_us, sample_time_us) latched at t_sample."""
        n = int(math.floor((self.distance_at(t_sample) + self.phase) / self.pitch))
        if n <= 0:
            t_edge = 0.0  # power-up time
        else:
            t_edge = min(t_sample, self.time_of_distance(n * self.pitch - self.phase))
        return (
            (n + self.count_offset) & COUNT_MASK,
            self.clock(t_edge),
            self.clock(t_sample),
        )


@dataclass
class FloatOut:
    v_est: float = 0.0
    v_ready: bool = False
    speed: list[float] = field(default_factory=lambda: [0.0] * 6)
    ready: list[bool] = field(default_factory=lambda: [False] * 6)
    fresh: list[bool] = field(default_factory=lambda: [False] * 6)
    creep: list[float] = field(default_factory=lambda: [0.0] * 6)
    threshold: float = 0.0
    modes: list[int] = field(default_factory=lambda: [BOGIE_FILL] * 3)
    # ms of each bogie's fill or release before it holds for the rest of the tick (0:
    # the whole tick); the paper's logic has none.
    pulse_ms: list[int] = field(default_factory=lambda: [0] * 3)
    # v_max - (v_prev + a_min dt) when eq 16 compared both, else +inf (v_est = v_max).
    branch_margin: float = math.inf


class FloatCore:
    """The controller logic in float arithmetic (reference for tests only)."""

    def __init__(
        self,
        radii: tuple[float, ...],
        ppr: int,
        tick_s: float = 0.1,
        a_min: float = -1.5,
        cutoff_kmh: float = 3.0,
        bands_kmh: tuple[float, ...] = (0.0, 12.0, 30.0, 70.0),
        thr_pct: tuple[float, ...] = (3.5, 1.8, 1.2, 1.0),
        reference_rank: int = 2,
    ) -> None:
        self.reference_rank = reference_rank
        self.pitch = [2.0 * math.pi * r / ppr for r in radii]
        self.tick_s = tick_s
        tick_us = round(tick_s * 1e6)
        self.max_gap = (CLOCK_MOD - 2 * tick_us) // tick_us
        self.a_min = a_min
        self.cutoff = cutoff_kmh / 3.6
        self.bands = [b / 3.6 for b in bands_kmh]
        self.thr = [p / 100.0 for p in thr_pct]
        self.reset()

    def reset(self) -> None:
        self.seeded = [False] * 6
        self.known = [False] * 6
        self.ready = [False] * 6
        self.age = [0] * 6
        self.prev_count = [0] * 6
        self.prev_sample = [0] * 6
        self.since = [0] * 6  # integer us, as the encoder clock counts
        self.speed = [0.0] * 6
        self.v_est = 0.0
        self.v_ready = False

    def _drop(self, j: int) -> None:
        self.age[j] = min(255, self.age[j] + 1)
        if self.age[j] > self.max_gap:
            self.seeded[j] = self.ready[j] = False
            self.speed[j] = 0.0

    def _wheel(self, j: int, count: int, edge: int, sample: int, valid: int) -> bool:
        """Update wheelset j; True if it was measured this tick (enters v_est)."""
        if valid != 1:
            self._drop(j)
            return False
        if not self.seeded[j]:
            self.seeded[j], self.known[j], self.ready[j] = True, False, False
            self.age[j] = 0
            self.speed[j] = 0.0
            self.prev_count[j], self.prev_sample[j] = count, sample
            self.since[j] = (sample - edge) % CLOCK_MOD
            return False
        dc = (count - self.prev_count[j]) % 4096
        ds = (sample - self.prev_sample[j]) % CLOCK_MOD
        fresh = True
        if dc == 0:
            since = max(1, min(2**31 - 1, self.since[j] + ds))
            bound = self.pitch[j] / (since * 1e-6)
            if not self.known[j]:
                v = bound
                fresh = False
            elif self.ready[j]:
                v = min(self.speed[j], bound)
            else:
                v = bound
            self.ready[j] = True
        else:
            de = (edge - self.prev_sample[j]) % CLOCK_MOD
            if de > ds:
                self._drop(j)
                return False
            dt = max(1, self.since[j] + de)
            if not self.known[j]:
                v, fresh, self.ready[j], self.known[j] = 0.0, False, False, True
            else:
                v = dc * self.pitch[j] / (dt * 1e-6)
                self.ready[j] = True
            since = ds - de
        self.speed[j] = v
        self.since[j] = since
        self.prev_count[j], self.prev_sample[j] = count, sample
        self.age[j] = 0
        return fresh

    def step(
        self, counts: list[int], edges: list[int], samples: list[int], valids: list[int]
    ) -> FloatOut:
        out = FloatOut()
        measured = [self._wheel(j, counts[j], edges[j], samples[j], valids[j]) for j in range(6)]
        fresh_speeds = [self.speed[j] for j in range(6) if measured[j]]
        if fresh_speeds:
            ranked = sorted(fresh_speeds)
            # eq (15): the fastest, or with reference_rank 2 the second fastest
            v_max = ranked[-2] if self.reference_rank == 2 and len(ranked) > 1 else ranked[-1]
            if not self.v_ready:
                self.v_est = v_max
            else:
                limited = self.v_est + self.a_min * self.tick_s
                out.branch_margin = v_max - limited
                a_est = (v_max - self.v_est) / self.tick_s  # eq (17) with the candidate
                self.v_est = v_max if a_est > self.a_min else max(0.0, limited)  # eq (16)
            self.v_ready = True
        elif self.v_ready:
            self.v_est = max(0.0, self.v_est + self.a_min * self.tick_s)
            out.branch_margin = -math.inf
        ve = self.v_est if self.v_ready else 0.0
        out.v_est, out.v_ready = ve, self.v_ready
        out.speed = list(self.speed)
        out.ready = list(self.ready)
        out.fresh = measured
        out.creep = [
            ((ve - self.speed[j]) / ve if ve > 0.0 else 0.0) if self.ready[j] else 0.0
            for j in range(6)
        ]
        band = max(i for i in range(len(self.bands)) if i == 0 or ve >= self.bands[i])
        out.threshold = self.thr[band]
        for b in range(3):
            if not self.v_ready:
                out.modes[b] = BOGIE_FILL
            elif ve < self.cutoff:
                out.modes[b] = BOGIE_OFF
            elif any(self.ready[j] and out.creep[j] > out.threshold for j in (2 * b, 2 * b + 1)):
                out.modes[b] = BOGIE_RELEASE
            else:
                out.modes[b] = BOGIE_FILL
        return out


def latch_into(encoders: list[EncoderSim], inputs: object, t_sample: list[float]) -> None:
    """Write each encoder's reading at t_sample[j] into an object with the four input
    lists (firmware.core.CoreInputs, duck-typed); sets valid = 1 for every wheelset."""
    for j, enc in enumerate(encoders):
        c, e, s = enc.read(t_sample[j])
        inputs.pulse_count[j] = c  # type: ignore[attr-defined]
        inputs.edge_time_us[j] = e  # type: ignore[attr-defined]
        inputs.sample_time_us[j] = s  # type: ignore[attr-defined]
        inputs.valid[j] = 1  # type: ignore[attr-defined]


@dataclass
class AdaptiveParams:
    """The adaptive logic's calibration in engineering units (firmware.calibration
    field names, without the file's section)."""

    factor_band_pct: float = 3.0
    learn_speed_min_kmh: float = 20.0
    learn_accel_max_mps2: float = 0.1
    learn_settle_s: float = 0.5
    learn_time_constant_s: float = 3.2
    learned_after_s: float = 10.0
    a_min_mps2: float = -1.2
    creep_target_init_pct: float = 4.0
    creep_target_min_pct: float = 1.5
    creep_target_max_pct: float = 12.0
    target_rise_pct_per_s: float = 1.0
    learned_margin_pct: float = 0.5
    slide_decel_mps2: float = 1.5
    reaccel_mps2: float = 1.0
    rail_back_accel_mps2: float = 1.0
    reapply_hold_ticks: int = 2
    reapply_hold_near_ticks: int = 16
    step_runaway_ticks: int = 3
    reapply_gap_pct: float = 10.0
    anticipate_release_ticks: int = 2
    bogie_pitch_m: float = 15.3
    anticipate_follow_margin_m: float = 0.0
    step_pulse_ms: int = 0
    quick_pulse_ms: int = 0
    break_pulse_ms: int = 0
    pulse_above_pct: float = 0.0
    a_min_modulating_mps2: float = -0.8
    a_full_application_mps2: float = 1.2
    a_unbraked_max_mps2: float = 0.2
    cylinder_full_bar_g: float = 3.6
    cylinder_volume_l: tuple[float, ...] = (16.0, 13.0, 16.0)
    no_valve_conductance_dm3_s_bar: float = 10.0
    nc_valve_conductance_dm3_s_bar: float = 10.0
    valve_critical_ratio: float = 0.3
    safety_timer_s: float = 5.0


P_ATM_BAR = 1.01325  # the standard atmosphere the NC valve vents to, bar absolute


def iso_tick_change(p0: float, full: float, tau: float, dt: float, b: float, fill: bool) -> float:
    """|pressure change| (bar) of one tick of fill from a source at ``full`` or of
    release to the atmosphere, from gauge ``p0``: ISO 6358 (dp_abs/dt = p_up phi / tau,
    phi = 1 choked, sqrt(1 - ((r - b) / (1 - b))^2) above b), 1000 Euler steps."""

    def phi(r: float) -> float:
        return 1.0 if r <= b else math.sqrt(max(0.0, 1.0 - ((r - b) / (1.0 - b)) ** 2))

    pa, src, h = p0 + P_ATM_BAR, full + P_ATM_BAR, dt / 1000
    for _ in range(1000):
        if fill:
            pa = min(src, pa + src * phi(pa / src) * h / tau)
        elif pa > P_ATM_BAR:
            pa = max(P_ATM_BAR, pa - pa * phi(P_ATM_BAR / pa) * h / tau)
    return abs(pa - (p0 + P_ATM_BAR))


class PressureModel:
    """The adaptive logic's cylinder-pressure estimate in floats: the ISO step of a
    tick at 17 evenly spaced pressures from 0 to the full application, linear in
    between (firmware/adaptive.py, "Cylinder pressure")."""

    SEGS = 16

    def __init__(self, p: AdaptiveParams, tick_s: float) -> None:
        self.full = p.cylinder_full_bar_g
        self.seg = self.full / self.SEGS
        self.fill: list[list[float]] = []
        self.vent: list[list[float]] = []
        for vol in p.cylinder_volume_l:
            tau_no = vol / p.no_valve_conductance_dm3_s_bar  # the fill path
            tau_nc = vol / p.nc_valve_conductance_dm3_s_bar  # the vent path
            pts = [k * self.seg for k in range(self.SEGS + 1)]
            b = p.valve_critical_ratio
            self.fill.append([iso_tick_change(x, self.full, tau_no, tick_s, b, True) for x in pts])
            self.vent.append([iso_tick_change(x, self.full, tau_nc, tick_s, b, False) for x in pts])

    def step_of(self, table: list[float], p: float) -> float:
        k = min(self.SEGS, int(max(0.0, p) / self.seg))
        if k >= self.SEGS:
            return table[self.SEGS]
        return table[k] + (table[k + 1] - table[k]) * (p - k * self.seg) / self.seg


class FloatAdaptive(FloatCore):
    """The adaptive logic (firmware/adaptive.py's module text) in float arithmetic, on the
    same reading handling as FloatCore.  Without the safety checks (a fault-free
    reference): no plausibility judgements, no safety timer; the logic's own fill tick
    before the timer would end a hold is modelled (it counts the ticks out of fill), and
    so is a missing reading (valid != 1): the bogie holds while it modulates and the
    wheelset's last speed is held, else it is passive (OFF); with a reading missing
    within the safety timer a hold ends after half of it less a tick.  The valve pulses:
    a re-application step fills for step_pulse_ms (quick_pulse_ms for a quick one), the
    fill that breaks a hold for break_pulse_ms, then the bogie holds for the rest of the
    tick, so the pressure estimate moves by that share of the tick's step (0 ms, or a
    pulse as long as the tick: the whole step); every other command lasts the tick.
    Written from the module documentation, sharing no code with firmware."""

    def __init__(
        self, radii: tuple[float, ...], ppr: int, p: AdaptiveParams, tick_s: float = 0.1
    ) -> None:
        self.p = p
        super().__init__(radii, ppr, tick_s=tick_s, a_min=p.a_min_mps2)
        self.factor = [1.0] * 6
        self.learned = False
        self.learn_n = 0
        self.gain = 2 ** min(
            12, max(0, round(math.log2(max(1.0, p.learn_time_constant_s / tick_s))))
        )
        self.learned_n = max(1, round(p.learned_after_s / tick_s))
        self.model = PressureModel(p, tick_s)
        self.tick_ms = max(1, round(tick_s * 1000.0))

    def reset(self) -> None:  # the factors survive a reset
        super().reset()
        self.corr = [0.0] * 6
        self.prev_corr = [0.0] * 6
        self.prev_fresh = [False] * 6
        self.accel_f = 0.0  # filtered v_est change per tick, m/s
        self.learn_run = 0
        self.clean_run = 0  # ticks in a row with every reading valid
        self.mod = [False] * 3
        self.steps = [0] * 3
        self.hold_len = [0] * 3
        self.near_hold = [0] * 3  # hold ticks before the first slow step after a runaway
        self.p_est = [0.0] * 3  # bar gauge
        self.p_slip = [0.0] * 3
        self.filled = [False] * 3
        self.target = [self.p.creep_target_init_pct / 100.0] * 3
        self.prev_mode = [BOGIE_FILL] * 3
        self.out_run = [0] * 3  # consecutive ticks out of fill (the safety timer's count)
        self.prevent = [0] * 3  # anticipated release ticks still to come
        self.since_release = [0] * 3  # ticks since the bogie's last release tick
        self.rising = [False] * 3  # a wheelset re-accelerated, own speed rising, last tick
        self.rail_back = [False] * 3  # the rail came back: quick steps to the full
        self.follow = [0.0] * 3  # m still to travel before an anticipated bogie steps up
        self.pulse = [0] * 3  # ms of this tick's fill before the bogie holds (0: the tick)
        self.near = False  # a comparison lay within EPS of its threshold (tests stop there)
        self.probe: int | None = None  # the power-up probe's bogie; 3: over; None: undecided
        self.probe_run = 0  # 0: venting toward empty; then ticks since it read empty

    CREEP_EPS = 5e-4  # creep (1 = 100 %): fixed-point creep error is below 2e-4
    DV_EPS = 5e-4  # m/s per tick: fixed-point speed change error is below 2e-4
    DEEP_SLIDE = 0.5  # creep above which recovery needs the wheel's own speed to rise
    DIST_EPS = 0.02  # m: a follower's distance, v_est's fixed-point error over 300 ticks
    PRESS_EPS = 5e-3  # bar: fixed-point pressure estimate error after 200 ticks, well below

    def _near(self, x: float, limit: float, eps: float) -> None:
        if abs(x - limit) < eps:
            self.near = True

    def step(
        self, counts: list[int], edges: list[int], samples: list[int], valids: list[int]
    ) -> FloatOut:
        p, dt = self.p, self.tick_s
        out = FloatOut()
        self.clean_run = min(255, self.clean_run + 1) if all(x == 1 for x in valids) else 0
        measured = [self._wheel(j, counts[j], edges[j], samples[j], valids[j]) for j in range(6)]
        corr = [self.speed[j] * self.factor[j] for j in range(6)]
        dv = [
            corr[j] - self.prev_corr[j] if measured[j] and self.prev_fresh[j] else 0.0
            for j in range(6)
        ]
        self.prev_corr, self.prev_fresh = corr, measured
        ranked = sorted(corr[j] for j in range(6) if measured[j])
        prev_v, prev_ready = self.v_est, self.v_ready
        # The modulating bound unless two bogies are at the full application.
        full_end = self.model.full - self.model.seg / 2
        at_full = 0
        for b in range(3):
            if not self.mod[b]:
                if any(self.mod):  # the count decides the bound only while one modulates
                    self._near(self.p_est[b], full_end, self.PRESS_EPS)
                at_full += self.p_est[b] >= full_end
        a_min = p.a_min_modulating_mps2 if any(self.mod) and at_full < 2 else p.a_min_mps2
        safety_ticks = max(1, round(p.safety_timer_s / dt))
        if any(self.mod) and at_full < 2 and self.clean_run >= safety_ticks:
            # No faster than the brakes at the mean pressure estimate can decelerate it.
            mean_p = sum(self.p_est) / 3.0 / self.model.full
            a_min = max(a_min, -(p.a_unbraked_max_mps2 + p.a_full_application_mps2 * mean_p))
        if ranked:
            v_ref = ranked[-2] if not self.learned and len(ranked) > 1 else ranked[-1]
            self.v_est = (
                v_ref if not self.v_ready else max(v_ref, max(0.0, self.v_est + a_min * dt))
            )
            self.v_ready = True
        elif self.v_ready:
            self.v_est = max(0.0, self.v_est + a_min * dt)
        dv_est = self.v_est - prev_v if prev_ready and self.v_ready else 0.0
        self.accel_f += (dv_est - self.accel_f) / 8.0
        ve = self.v_est if self.v_ready else 0.0
        out.v_est, out.v_ready, out.fresh = ve, self.v_ready, measured
        out.speed = corr
        out.ready = list(self.ready)
        out.creep = [
            ((ve - corr[j]) / ve if ve > 0.0 else 0.0) if self.ready[j] else 0.0 for j in range(6)
        ]
        self._near(ve, self.cutoff, self.CREEP_EPS)
        self._near(ve, self.p.learn_speed_min_kmh / 3.6, self.CREEP_EPS)
        self._near(abs(self.accel_f), self.p.learn_accel_max_mps2 * self.tick_s, self.DV_EPS)
        self._learn(ve, measured)
        probed = self._probe_turn(measured)
        if not self.v_ready:
            out.modes = [BOGIE_RELEASE if b == probed else BOGIE_FILL for b in range(3)]
            self.prev_mode = list(out.modes)
            self.pulse = [0] * 3
            for b in range(3):
                self._track(b, out.modes[b])
            self._probe_advance(probed)
            return out
        learned_margin = self.learned or self.learn_n >= 4
        margin = (p.learned_margin_pct if learned_margin else p.factor_band_pct) / 100.0
        safety_ticks = max(1, round(p.safety_timer_s / dt))
        active = ve >= self.cutoff
        for b in range(3):
            lim = self.target[b] + margin
            self.pulse[b] = 0
            gone = [j for j in (2 * b, 2 * b + 1) if valids[j] != 1]
            awaited = bool(gone) and active and self.mod[b] and all(self.ready[j] for j in gone)
            # a reading missing within the safety timer: holds break at half of it less one
            limit = safety_ticks - 1 if self.clean_run >= safety_ticks else safety_ticks // 2 - 1
            if awaited and self.out_run[b] >= limit:
                m, self.steps[b] = BOGIE_FILL, 0  # the awaited hold's fill step
                self.pulse[b] = p.break_pulse_ms
            elif awaited:  # a reading missing while modulating: hold until it is back
                m = BOGIE_HOLD
                self.steps[b] = min(255, self.steps[b] + 1)
            elif b == probed:
                m, self.mod[b], self.prevent[b] = BOGIE_RELEASE, False, 0
            else:
                runaway = self._runaway(b)  # before _modulate changes it
                m = self._anticipate(
                    b, self._modulate(b, out.creep, dv, dv_est, lim, active), runaway
                )
            if m == BOGIE_HOLD and self.out_run[b] >= limit:
                m, self.steps[b] = BOGIE_FILL, 0  # the break before the safety timer
                self.pulse[b] = p.break_pulse_ms
            if gone and active and not awaited:
                m, self.mod[b] = BOGIE_OFF, False  # passive: a wheelset left out
            if m != BOGIE_FILL:
                self.pulse[b] = 0  # only a fill is pulsed: a release lasts the tick
            out.pulse_ms[b] = self.pulse[b]
            self.out_run[b] = self.out_run[b] + 1 if m in (BOGIE_HOLD, BOGIE_RELEASE) else 0
            out.modes[b] = m
            self.prev_mode[b] = m
            self._track(b, m)
        self._probe_advance(probed)
        return out

    def _probe_turn(self, measured: list[bool]) -> int:
        """The bogie under the power-up probe (3: none).  Decided on the first tick that
        measures a speed or bounds every wheelset's below the cut-off: none if all six
        were measured and agree within twice the wear band at or above the cut-off,
        else the first bogie with both wheelsets ready, taken as at the full
        application."""
        if self.probe is not None:
            return self.probe
        band = self.p.factor_band_pct / 100.0
        if not self.v_ready:
            for j in range(6):
                self._near(self.speed[j], self.cutoff, self.CREEP_EPS)
            if not all(self.ready) or max(self.speed) >= self.cutoff:
                return 3
        elif self.v_est >= self.cutoff:
            seen = [self.speed[j] for j in range(6) if measured[j]]
            stalled = any(self.ready[j] and not measured[j] for j in range(6))
            hi, lo = max(seen), min(seen)
            self._near(hi - lo, 2 * band * hi, self.CREEP_EPS)
            if not stalled and len(seen) >= 2 and hi - lo <= 2 * band * hi:
                self.probe = 3
                return 3
        for b in range(3):
            if self.ready[2 * b] and self.ready[2 * b + 1]:
                self.probe, self.probe_run, self.p_est[b] = b, 0, self.model.full
                return b
        self.probe = 3
        return 3

    def _probe_advance(self, b: int) -> None:
        """After the probe's tick: 5 more release ticks once its estimate reads empty."""
        if b >= 3:
            return
        if self.probe_run == 0:
            self._near(self.p_est[b], self.model.seg / 2, self.PRESS_EPS)
            if self.p_est[b] <= self.model.seg / 2:
                self.probe_run = 1
            return
        self.probe_run += 1
        if self.probe_run > 5:
            self.probe = 3

    def _runaway(self, b: int) -> bool:
        """A release of bogie b now is a runaway: a fill since its last release, or
        no modulation."""
        return self.filled[b] or not self.mod[b]

    def _anticipate(self, b: int, mode: int, runaway: bool) -> int:
        """A runaway (a release after a fill, or from outside modulation) arms
        anticipate_release_ticks release ticks on every other bogie at the full
        application; an armed bogie releases them unless its own wheels decide, then
        re-applies as after a runaway from where they leave it."""
        m, full_end = self.model, self.model.full - self.model.seg / 2
        if mode == BOGIE_RELEASE:
            self.prevent[b] = 0
            if runaway:
                for k in range(3):
                    if k != b and not self.mod[k]:
                        self._near(self.p_est[k], full_end, self.PRESS_EPS)
                        if self.p_est[k] >= full_end:
                            self.prevent[k] = self.p.anticipate_release_ticks
                            if self.prevent[k]:
                                self.follow[k] = (
                                    self.p.bogie_pitch_m * abs(k - b)
                                    + self.p.anticipate_follow_margin_m
                                )
            return mode
        if self.prevent[b] == 0 or mode == BOGIE_OFF:
            return mode
        self.prevent[b] -= 1
        self.rail_back[b] = False
        pe = self.p_est[b]
        self.p_slip[b] = pe - m.step_of(m.vent[b], pe)
        self.mod[b], self.steps[b] = True, 0
        self.hold_len[b] = self.p.reapply_hold_near_ticks
        return BOGIE_RELEASE

    def _near_spacing(self, b: int) -> int:
        """The first slow step's spacing after a runaway: twice the last one (at least
        reapply_hold_near_ticks before doubling) when it came at most
        step_runaway_ticks hold ticks after a step, up to two thirds of the safety
        timer less five ticks (so that 1.5 times it, a lost step and the release pulse
        with its two watching ticks stay within the timer); reapply_hold_near_ticks from
        the full application or later, and while a reading has been missing within the
        safety timer."""
        p = self.p
        near = p.reapply_hold_near_ticks
        safety_ticks = round(p.safety_timer_s / self.tick_s)
        if not self.mod[b] or self.steps[b] > p.step_runaway_ticks:
            return near
        if self.clean_run < safety_ticks:
            return near  # a reading missing within the safety timer: no doubling
        cap = min(255, max(near, 2 * (safety_ticks - 5) // 3))
        return min(cap, 2 * max(near, self.near_hold[b]))

    def _step_pulse(self, pe: float, tick_rise: float, pulse_ms: int) -> int:
        """A re-application step's pulse: pulse_ms where a whole fill tick adds more than
        pulse_above_pct of the pressure pe, else 0 (the whole tick)."""
        if pulse_ms == 0:
            return 0
        share = pe * self.p.pulse_above_pct / 100.0
        self._near(tick_rise, share, self.PRESS_EPS)
        return pulse_ms if tick_rise > share else 0

    def _share(self, pulse_ms: int) -> float:
        """The part of a tick's pressure change a pulse of ``pulse_ms`` gives (0 ms,
        or as long as the tick: all of it)."""
        return 1.0 if pulse_ms == 0 or pulse_ms >= self.tick_ms else pulse_ms / self.tick_ms

    def _track(self, b: int, mode: int) -> None:
        """The pressure estimate after a tick of ``mode`` and its pulse."""
        m, share = self.model, self._share(self.pulse[b])
        if mode == BOGIE_RELEASE:
            pe = self.p_est[b]
            self.p_est[b] = max(0.0, pe - share * m.step_of(m.vent[b], pe))
            self.filled[b] = False
        elif mode != BOGIE_HOLD:
            pe = self.p_est[b]
            self.p_est[b] = min(m.full, pe + share * m.step_of(m.fill[b], pe))
            self.filled[b] = True

    def _learn(self, ve: float, measured: list[bool]) -> None:
        p, dt = self.p, self.tick_s
        quiet = (
            all(measured)
            and self.v_ready
            and ve >= p.learn_speed_min_kmh / 3.6
            and abs(self.accel_f) <= p.learn_accel_max_mps2 * dt
            and all(m == BOGIE_FILL for m in self.prev_mode)
            and not any(self.mod)
        )
        if not quiet:
            self.learn_run = 0
            return
        self.learn_run += 1
        if self.learn_run <= max(1, round(p.learn_settle_s / dt)):
            return
        mean = sum(self.speed) / 6.0
        band = p.factor_band_pct / 100.0
        n = self.gain if self.learned else self.learn_n
        for j in range(6):
            if self.speed[j] > 0.0:
                t = min(1.0 + band, max(1.0 - band, mean / self.speed[j]))
                self.factor[j] += (t - self.factor[j]) / (n + 1 if n < self.gain else self.gain)
        self.learn_n += 1
        if self.learn_n >= self.learned_n:
            self.learned = True
        # bumpless: speeds and v_est move to the new factors at once
        self.prev_corr = [self.speed[j] * self.factor[j] for j in range(6)]
        ranked = sorted(self.prev_corr)
        self.v_est = ranked[-1] if self.learned else ranked[-2]

    def _modulate(
        self, b: int, creep: list[float], dv: list[float], dv_est: float, lim: float, active: bool
    ) -> int:
        p, dt = self.p, self.tick_s
        if not active:
            self.mod[b] = False
            self.follow[b] = 0.0
            return BOGIE_OFF
        if self.follow[b] > 0.0:
            left = self.follow[b] - self.v_est * dt
            self._near(left, 0.0, self.DIST_EPS)
            self.follow[b] = max(0.0, left)
        slide_dv, reacc_dv = p.slide_decel_mps2 * dt, p.reaccel_mps2 * dt
        back_dv = p.rail_back_accel_mps2 * dt
        tmin = p.creep_target_min_pct / 100.0
        gate = tmin / 2 if self.mod[b] else tmin / 4  # a runaway's creep: from full, 1/4
        wheels = [j for j in (2 * b, 2 * b + 1) if self.ready[j]]
        exc = max((creep[j] - lim for j in wheels), default=-math.inf)
        cmax = max((creep[j] for j in wheels), default=0.0)
        rel = {j: (dv[j] - dv_est if self.prev_fresh[j] else 0.0) for j in wheels}
        rel_min = min([0.0, *rel.values()])
        ce, de = self.CREEP_EPS, self.DV_EPS
        for j in wheels:
            for x, lim_x, eps in (
                (creep[j], lim, ce),
                (creep[j], gate, ce),
                (creep[j] - lim, -lim / 4, ce),
                (creep[j] - lim, -lim / 2, ce),
                (creep[j] - lim, lim, ce),
                (rel[j], -slide_dv, de),
                (rel[j], -slide_dv / 2, de),
                (rel[j], reacc_dv, de),
                (rel[j], back_dv, de),
                (creep[j], self.DEEP_SLIDE, ce),
            ):
                self._near(x, lim_x, eps)
            # The signs of dv (recovery, rising) and of rel (easing) decide only for a
            # wheel re-accelerating past reacc_dv, or one over the limit: elsewhere a
            # wheel rolling with the wagon has both at about 0 on every tick.
            if rel[j] > reacc_dv - de:
                self._near(dv[j], 0.0, de)
            if creep[j] > lim - ce or rel[j] < -slide_dv + de:
                self._near(rel[j], 0.0, de)
        sliding = [j for j in wheels if rel[j] < -slide_dv and creep[j] > gate]
        # Deep in a slide, re-acceleration against v_est is recovery only while the
        # wheel's own speed rises (a locked wheel's stays at about 0 as v_est falls).
        back = [
            j for j in wheels if rel[j] > reacc_dv and (dv[j] > 0.0 or creep[j] <= self.DEEP_SLIDE)
        ]
        over = [j for j in wheels if j not in back and (creep[j] > lim or j in sliding)]
        recovering = bool(back)
        prev = self.prev_mode[b]
        pe, m = self.p_est[b], self.model
        # A wheel that starts to spin up (its own speed rising) faster than back_dv
        # more than reapply_hold_ticks after the bogie's last release: the rail came
        # back.
        self.since_release[b] = 0 if prev == BOGIE_RELEASE else min(255, self.since_release[b] + 1)
        rising = any(rel[j] > reacc_dv and dv[j] > 0.0 for j in wheels)
        spinning = any(rel[j] > max(reacc_dv, back_dv) and dv[j] > 0.0 for j in wheels)
        if (
            spinning
            and not self.rising[b]
            and not sliding
            and self.mod[b]
            and self.since_release[b] > p.reapply_hold_ticks
        ):
            self.rail_back[b] = True
        self.rising[b] = rising
        if exc > 0 or sliding:
            if not over:
                mode = BOGIE_HOLD
            elif (
                exc <= lim
                and not self.filled[b]
                and (
                    self.steps[b] < p.reapply_hold_ticks
                    or all(rel[j] > 0.0 and j not in sliding for j in over)
                )
            ):
                # Watch a release pulse act, reapply_hold ticks, and on while every
                # wheelset over the limit decelerates less than v_est.
                mode = BOGIE_HOLD
                self.steps[b] = min(255, self.steps[b] + 1)
            else:
                mode = BOGIE_RELEASE
            if sliding and exc <= 0 and prev != BOGIE_RELEASE:
                self.target[b] = max(tmin, min(self.target[b], cmax))
            if mode == BOGIE_RELEASE:
                self.rail_back[b] = False
                self.follow[b] = 0.0
                if self._runaway(b):
                    self.p_slip[b] = pe
                    self.near_hold[b] = self._near_spacing(b)
                self.mod[b], self.steps[b] = True, 0
                self.hold_len[b] = self.near_hold[b]
            return mode
        if not self.mod[b]:
            return BOGIE_FILL
        p_end = m.full - m.seg / 2
        self._near(pe, p_end, self.PRESS_EPS)
        if pe >= p_end:
            self.mod[b] = False
            self.rail_back[b] = False
            self.follow[b] = 0.0
            return BOGIE_FILL
        if recovering:
            return BOGIE_HOLD
        if exc > -lim / 4 and rel_min >= -slide_dv / 2:
            rise = p.target_rise_pct_per_s / 100.0 * dt
            self.target[b] = min(p.creep_target_max_pct / 100.0, self.target[b] + rise)
        aim = self.p_slip[b] * (1.0 - p.reapply_gap_pct / 100.0)
        # the pressure a quick step (its pulse) would give
        tick_rise = m.step_of(m.fill[b], pe)
        nxt = pe + self._share(self._step_pulse(pe, tick_rise, p.quick_pulse_ms)) * tick_rise
        self._near(nxt, aim, self.PRESS_EPS)
        quick = nxt <= aim or self.rail_back[b]
        hold = p.reapply_hold_ticks if quick else self.hold_len[b]
        low = max(0.0, min((creep[j] for j in range(6) if self.ready[j]), default=0.0))
        self._near(cmax - low, self.target[b] / 2, ce)
        room = quick or cmax - low < self.target[b] / 2
        if self.steps[b] >= hold and room and self.follow[b] <= 0.0:
            self.steps[b] = 0
            pulse = p.quick_pulse_ms if quick else p.step_pulse_ms
            self.pulse[b] = self._step_pulse(pe, tick_rise, pulse)
            if not quick:
                self.hold_len[b] = max(p.reapply_hold_ticks, self.hold_len[b] // 2)
            return BOGIE_FILL
        self.steps[b] = min(255, self.steps[b] + 1)
        return BOGIE_HOLD
