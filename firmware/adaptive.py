"""The adaptive logic (calibration ``[logic] mode = "adaptive"``), integers only.

One tick of it, ``step_adaptive``, called by ``firmware.core.step``.  It shares the
paper's wheel speeds (firmware.wheel_speed), plausibility checks and safety timer
(firmware.safety), v_est rule (firmware.estimator) and creep (eq 14), the first of them
through the start of a tick both logics run (firmware.tick_start), and differs in what
follows:

Diameter factors.  Each wheelset's speed is multiplied by its learned factor
(``CoreVars.wheel_factor``, Q8.24, true radius over calibrated radius) before anything
uses it.  The core sees only encoders, so "running without braking or sliding" is
judged from them: on a tick where every wheelset was measured and trusted, v_est is at
least ``learn_speed`` and its filtered change per tick (``accel_f``) is within
``learn_accel`` either way (a brake decelerates the wagon by 0.3-1 m/s^2, coasting by
under 0.05), and no bogie was out of fill on the previous tick, for ``learn_settle``
ticks in a row.  Then each factor moves a 2**-learn_shift part of the way to
mean(raw speeds) / raw speed, clamped to 1 +- the calibrated band (FACTOR_OUT_OF_BAND
when clamped).  A coasting wheel's creep is under 0.01 % (rolling resistance only),
so the ratio is the radius ratio; the mean anchors the scale, since encoders alone
cannot tell a common radius error from a speed error (that is no creep).  The factors
count as learned after ``learned_ticks`` updates, or at once when ``core.load_factors``
took them from non-volatile memory.

Before they are learned, wear in the band reads as up to ``band_margin`` of creep: it is
added to every creep limit (slide decisions and the no-recovery check), so wear never
releases a bogie or makes a wheelset faulty; slides are then caught by deceleration
(below), which a radius error does not change by more than the band.

Speed reference.  v_max of eq (15) is the fastest corrected wheelset once the factors
are learned, the second fastest before (one wheel worn small cannot raise v_est).  The
deceleration bound is ``amin_dt_ad`` (``[adaptive] a_min_mps2``), nearer to what the
wagon can do than the paper's -1.5 m/s^2, and ``amin_dt_mod``
(``a_min_modulating_mps2``) while any bogie modulates: the rail then takes less than
the brake asks, so the wagon decelerates less, and wheelsets creeping together must
not drag v_est down with them; but not while two bogies are at the full application
(``FULL_BOUND_BOGIES``): on rail that changes along the wagon, two bogies braking in
full on dry rail beside one at the degraded peak decelerate the wagon past the
modulating bound, which would hold v_est above every wheel, read creep growing on
all of them and release bogies on dry rail; their four wheelsets roll, and v_est
follows them.  Under the modulating bound v_est also falls no faster than the brakes
can decelerate the wagon at the pressure estimates (``pressure_bound``): the unbraked
wagon's most (``rest_dec_dt``, running resistance and a climb) plus the full
application's (``full_dec_dt``) times the mean estimate over the full application.
It holds while no reading was missed for a safety timer (``clean_run``): a bus that
loses readings loses valve commands too, the cylinders then hold pressures the estimate
does not know, and a bound below the wagon's deceleration would keep v_est above every
wheel.  Wheelsets that slide together faster than that no longer take v_est down with them;
the rail coming back raises the bound as the bogies re-apply, and an estimate that
reads high (an empty wagon's, below) only loosens it.

Cylinder pressure.  The board has no pressure sensor, so the core keeps an estimate per
bogie, ``p_est`` (Q16 bar gauge), from its own commands and the calibration: a FILL or
OFF tick moves it toward the full application (``cylinder_full_bar_g``, the
distributor's limit), a RELEASE tick toward 0, a HOLD tick leaves it, each by the step
that the ISO 6358 law gives for the bogie's cylinder volume behind the WSP valves
(``fill_step`` / ``vent_step``, tabulated by ``core.init`` at PRESS_SEGS + 1 pressures
and interpolated).  It knows neither the brake demand nor the load: while the driver
does not brake, or with the weighing valve limiting an empty wagon, it reads higher
than the cylinder.  It is used only relative to itself (back to a pressure it read at
a runaway), and a full estimate ends modulation.

Modulation per bogie, from creep and from each wheelset's speed change against v_est's
(``rel`` = wheel dv - v_est dv, per tick):
- RELEASE (NO=1, NC=1) when a wheelset's creep exceeds the bogie's limit
  (target + margin) or it decelerates ``slide_dv`` faster than v_est (a wheel running
  away, even below the limit; with creep above half ``target_min`` while the bogie
  modulates, above a quarter of it from the full application, where a wheel that
  enters low rail locks within a second); the first such tick after a fill records ``p_slip``,
  the pressure estimate the wheel could not take;
- but HOLD (NO=1, NC=0) instead when a wheelset re-accelerates faster than
  ``reacc_dv`` (it is recovering: venting more wastes air; above ``DEEP_SLIDE``
  creep only while its own speed rises, since a locked wheel's speed stays at about
  0 while v_est falls, which also reads as re-acceleration against v_est), or for
  ``reapply_hold``
  ticks after a release unless the creep is above twice the limit (release comes in
  one-tick pulses, each watched for as long as the valves and the cylinder take to
  pass a pressure step on to the wheels, about two ticks, before the next), and
  after that for as long as every wheelset over the limit decelerates less than
  v_est (``easing``: its creep falls, so the pulse is turning it; another pulse
  would take the cylinder a step further below what the rail takes);
- below the limit while modulating, re-application in steps of one FILL tick: every
  ``reapply_hold`` + 1 ticks while the next step keeps ``p_est`` at or below
  ``p_slip`` less ``reapply_gap`` of it (back quickly to just below the runaway),
  then slow steps, the first ``reapply_hold_near`` HOLD ticks after the runaway and
  each later one after half as many (down to ``reapply_hold``): the adhesion rises as
  the wagon slows, or the rail has come back.  A runaway at most ``step_runaway``
  hold ticks after a step was that step's: the pressure before it was just below the
  peak, and stepping it again soon costs another release and its air; so the first
  slow step after it waits twice as long as after the runaway before (``near_hold``,
  up to ``near_max``: two thirds of the safety timer less five ticks, so that a slow
  step a bus loses, with the valves holding on, still leaves the next one, half as
  far, before the timer; and not at all while a reading has been missing within the
  safety timer, ``clean_run``: such a bus loses commands too, and more than one).
  A runaway from the full application, or later after a step (the rail changed),
  restarts the spacing at ``reapply_hold_near``.  A slow step waits while a wheelset of
  the bogie creeps at half the target or more above the least-creeping wheelset of the
  wagon (creep that every wheelset shows is v_est's error, not this bogie's): that
  pressure is at the peak already, and the next step would run it away (the adhesion
  curve is flat there, so holding loses little).  The modulation ends (plain FILL)
  when ``p_est`` is back within half a table step of the full application;
- a hold never reaches the safety timer (``safety_ticks`` out of fill would inhibit
  the bogie until standstill, its wheels then locking on low rail): on the tick that
  would be the timer's last, the bogie fills for one tick instead (a step); while a
  reading has been missing within the safety timer (``clean_run``), already after
  a third of the timer less a tick: a bus that loses readings loses valve commands
  too, and with two such steps in a row lost, the three holds they leave together
  still end before the timer (at 20 % loss one lost step is one in five, two in a
  row one in 25: on a long stop with a break every 1.6 s that happens); within the
  timer of power-up with no reading missed yet (``clean_run`` equal to ``tick``),
  after half the timer less a tick;
- rail coming back: a wheelset of a modulating bogie that starts to spin up (faster
  than ``back_dv`` and ``reacc_dv`` against v_est, its own speed rising, and not past
  ``reacc_dv`` on the tick before) more than ``reapply_hold`` ticks after the bogie's
  last release is not answering that release (the valves and cylinder pass a step on
  in about two ticks): the rail under it came back (``rail_back``).  Dry rail gives a
  wheel at the low rail's peak creep more force than the brake and spins it up at
  about 0.8-2 m/s^2 against v_est (the default matrix's alternating rail); a wheel on
  uniform low rail that comes back late from a release spins up at 0.5-0.8, and,
  taken for the rail, would be filled in quick steps into the next runaway
  (``back_dv`` above ``reacc_dv``; docs/physics.md, "The rail coming back").  The
  bogie then re-applies in quick steps, one fill tick every ``reapply_hold`` + 1
  ticks, up to the full application, instead of the slow steps toward a pressure
  that low rail took; a runaway (a release) ends it.  A bogie that holds at the low
  rail's peak onto dry rail otherwise brakes the dry stretch at that pressure for as
  long as the slow steps take (on a 50 m patch at 100 km/h, 6 s against under 2 s).
  After a release, the wheels spin up within a tick or two of it, which this does
  not take for the rail;
- anticipation: when a bogie's wheels run away (its first release since a fill, or
  from outside modulation), every other bogie at the full application releases
  ``anticipate`` ticks (``prevent``) and then re-applies as after a runaway from the
  pressure that leaves: those bogies stand on rail that takes the full application,
  the one that ran away on rail that does not, and that rail lies ahead of them (the
  next bogie passes the spot 1-3 s later); from the full application a loaded wheel
  on degraded rail locks before the cylinder can vent to what the rail takes.  The
  bogie that ran away may itself have been modulating (back on good rail, re-applying
  toward the full application, when the next low stretch came).  Such a bogie steps
  no pressure up until the wagon has travelled ``bogie_pitch`` times its distance in
  bogies from the one that ran away, plus ``follow_margin`` (``follow``, counted down
  by v_est each tick): it then stands on the rail that did it, and its own wheels
  decide (its own release ends the wait at once).  Stepped up before, a bogie two
  pitches behind (30.6 m, 2.4 s at 45 km/h) meets that rail near the full application
  again and its leading wheel locks;
- not modulating: FILL.  On dry rail without a slide nothing here ever fires.
Missing readings.  A bogie with a wheelset left out on a tick is passive (OFF, the
brake applies; firmware.safety), except while it modulates when the wheelset's reading
is only missing (not judged faulty) and its last speed is still held (firmware.
wheel_speed: at most ``max_gap_ticks``, 0.8 s): the bogie then holds (``awaited``),
its modulation left as it was (step_count counts the tick as a hold tick), until the
hold's fill step at a third of the safety timer less a tick (above: a missing reading
resets ``clean_run``).  Filling
a modulating bogie at each lost frame would re-apply it by a whole fill tick each
time, and with frames lost at random (a bus at 20 % loss leaves one of a bogie's two
readings out on a third of the ticks) its wheels lock; holding neither vents nor fills
on a reading the bogie does not have.  The safety timer still counts these ticks out
of fill (and the hold's fill tick before it applies); a faulty wheelset, or one
missing longer than its speed is held, still makes its bogie passive.
Power-up probe.  At power-up the core cannot tell a standing wagon from one moving with
every wheel locked: a board that restarts during a brake on low rail (a brown-out, a
watchdog reset) finds the full application on, every encoder without a pulse, v_est 0,
and would stay below its cut-off while the wheels slide locked to standstill.  So the
probe is decided on the first tick that either measures a speed or bounds every
wheelset's speed below the cut-off (firmware.wheel_speed, "Seeding"): a wagon that
rolls, v_est at least the cut-off, no reading without a new edge (a wheel standing or
locked), the measured wheelsets (two at least; one whose frame was lost is no evidence)
agreeing within twice the wear band, needs none; otherwise the first bogie with both wheelsets ready
releases (its pressure estimate taken as the full application) until the estimate
reads empty, within half a table step, and ``PROBE_SPIN_TICKS`` ticks more, once per
power-up.  Its wheels, unbraked, then turn at the wagon's speed and v_est takes it
(v_est may rise at any rate); the other bogies meanwhile fill below the cut-off, and
above it modulate on the creep that speed gives them (a locked wheelset reads 100 %).
On a standing wagon the probe costs one bogie's brake for about 3 s and the air to
fill its cylinder again; the other two hold the wagon.  It ends by the estimate, not
on the first speed: a wheel still turning down to its lock at power-up also gives a
speed above the cut-off, which v_est then follows down.

The creep target starts at ``target_init`` and finds the adhesion peak itself: under
the stepped re-application the brake force only grows, so a wheelset that runs away
(the deceleration rule) at creep c has passed the peak: the target drops to c (not
below ``target_min``); while the bogie re-applies stably within a quarter of its limit
the target climbs by ``target_rise`` per tick (up to ``target_max``).  So it settles
just under the creep at which the wheels start to run away: the peak.

What it cannot do: the power-up probe trusts the probed bogie's valves and model (a dump
valve that does not open leaves that bogie braked and the reference unknown, as without
the probe), and takes six wheelsets that agree at power-up for a rolling wagon, also
when they all slide together; it learns nothing while the wagon accelerates or brakes,
so a brake right after power-up runs on the loaded (or unit) factors with the band
allowed for; a radius beyond the band is clamped, not corrected; it cannot see a common
radius error of all six wheelsets (a v_est scale error: bands and cut-off shift by it);
its pressure estimate is a model of the valves, not a measurement (above); and the
anticipation takes a runaway for the rail, so one bogie's slide of its own (a wheel
defect) costs the others ``anticipate`` release ticks and a slow re-application. It does
not know which way the wagon runs, so it releases every other bogie at once, also one
that has already passed the spot, and holds that one too for its pitch distance. The
leading bogie has no warning: a loaded wheel that meets low rail at or near the full
application locks for 0.3-1 s below about 45 km/h before the cylinder vents to what the
rail takes (four of the five runs of beyond-programme that lock a wheel lock their
leading wheelset, at 30-35 km/h; the fifth its middle bogie's, at 5 km/h from the full
application, where a wheel stops within a tick). And it cannot tell every wheelset
sliding together, slower than its bounds, from the wagon's own deceleration: v_est
follows the fastest wheel down within the modulating bound and the pressure bound
(``pressure_bound``), every creep then reads small, and the bogies hold with their
wheels in the slide. The pressure bound is loose where the estimate reads high: an
empty wagon on the lowest rail decelerates 0.2-0.3 m/s^2 while the bound allows about
0.6. On beyond-programme's
ca1945585348 (empty, degraded*0.4, 140 km/h) v_est read up to 56 % below the wagon with
the modulating bound alone, up to 11.5 % with the pressure bound; the most over both
matrices' low-adhesion runs is 15 % (`wsp sim --scenario MATRIX:CASE --ticks F.csv`,
v_est_mps against v_mps; docs/physics.md, "Every wheelset sliding together"). A bound
taken from the deceleration before the first runaway does not mend it: on rail that
comes back it holds v_est above every rolling wheel (stops up to 1.26-2.06 x WSP-off's),
as a pressure bound below the wagon's true deceleration does.
"""

from __future__ import annotations

from firmware.faults import (
    FACTOR_OUT_OF_BAND,
    FACTORS_REJECTED,
    FACTORS_UNLEARNED,
    NOT_READY,
    WHEEL_FAULTY_MASK,
    WHEEL_FAULTY_SHIFT,
    WHEEL_INVALID_MASK,
    WHEEL_INVALID_SHIFT,
)
from firmware.fixed import (
    ACCEL_FILTER_SHIFT,
    I32_MAX,
    PRESS_SEGS,
    Q16_ONE,
    WHEEL_FACTOR_ONE,
    div_trunc,
    violations_i32,
    violations_i64,
)
from firmware.safety import (
    bogie_faults,
    bogie_guard,
    check_recovery,
)
from firmware.slide_logic import BOGIE_FILL, BOGIE_HOLD, BOGIE_OFF, BOGIE_RELEASE
from firmware.state import (
    N_BOGIES,
    N_WHEELSETS,
    PRESS_POINTS,
    CoreInputs,
    CoreOutputs,
    CoreState,
)
from firmware.tick_end import finish
from firmware.tick_start import start_tick

RUN_MAX = 0xFFFF  # uint16 saturation of learn_run, learn_ticks
STEP_MAX = 0xFF  # uint8 saturation of step_count
FAR = 1 << 30  # int32 sentinel above any creep or speed change used here
TRUST_TICKS = 4  # learning updates after which the band is no longer added to the limits
# Q16 creep (50 %) above which a wheelset re-accelerating against v_est counts as
# recovering only while its own speed rises: a wheel stalled in a deep slide, or
# locked, changes speed by about 0 while v_est falls with the wagon, and "gains" on it
# by the wagon's whole deceleration (module doc, "recovering").
DEEP_SLIDE = Q16_ONE >> 1
# Bogies at the full application (not modulating) from which v_est's deceleration bound
# is the full brake's (amin_dt_ad) even while another bogie modulates: with two of the
# three on rail that takes the full brake (about 1 m/s^2) and one at the degraded peak
# (about 0.66), the wagon decelerates about 0.89 m/s^2, past the modulating bound, which
# would hold v_est above the wagon and read creep that grows on every wheelset; with
# one, about 0.77, within it (module doc, "Speed reference").
FULL_BOUND_BOGIES = 2
# Release ticks of a bogie's power-up probe after its pressure estimate reads empty: a
# wheelset of an empty wagon on the lowest rail (about 2 % of its 56 kN at the rail,
# 90 kg m^2, R 0.46 m) spins up past the 3 km/h cut-off in about 0.3 s, and a turning
# wheel has a measured speed two readings after its first new edge (firmware.
# wheel_speed, "Seeding"): 5 ticks.
PROBE_SPIN_TICKS = 5
PROBE_UNDECIDED = N_BOGIES + 1  # probe_bogie after reset: the probe is not decided yet


def step_adaptive(st: CoreState, inputs: CoreInputs, out: CoreOutputs) -> None:
    """One tick of the adaptive logic: read ``inputs``, update ``st``, write ``out``."""
    fresh = st.fresh
    viol_before = st.width_violations

    prev_v = st.v_est  # int32 Q16.16
    prev_ready = st.v_est_ready
    valid = inputs.valid
    clean = 1  # every reading arrived this tick
    j = 0
    while j < N_WHEELSETS:
        if valid[j] != 1:
            clean = 0
        j += 1
    if clean == 0:
        st.clean_run = 0
    elif st.clean_run < STEP_MAX:
        st.clean_run += 1
    amin = decel_bound(st)  # int32 Q16.16 per tick
    # Corrected speeds; v_max the second fastest until the factors are learned.
    faults = start_tick(st, inputs, out, 1, 1 if st.factors_learned == 0 else 0, amin)
    v_est = st.v_est
    unusable = (faults & WHEEL_INVALID_MASK) >> WHEEL_INVALID_SHIFT  # uint8 bit j: unusable
    n_fresh = 0  # uint8, wheelsets measured and trusted this tick
    j = 0
    while j < N_WHEELSETS:
        if fresh[j] != 0 and not unusable >> j & 1:
            n_fresh += 1
        j += 1
    dv_est = 0  # int32 Q16.16 per tick
    if prev_ready != 0 and st.v_est_ready != 0:
        dv_est = v_est - prev_v
    # accel_f = ACCEL_FILTER_GAIN x (first-order filtered dv_est), time constant 8 ticks.
    st.accel_f += dv_est - div_trunc(st.accel_f, 1 << ACCEL_FILTER_SHIFT)
    if st.debug:
        st.width_violations += violations_i32(dv_est) + violations_i32(st.accel_f)
    creep = out.creep

    faults |= learn(st, v_est, n_fresh, unusable)
    if st.factors_learned == 0:
        faults |= FACTORS_UNLEARNED
        if st.factor_status != 0:
            faults |= FACTORS_REJECTED

    probed = probe_turn(st)  # uint8, the bogie under the power-up probe, or N_BOGIES
    bogie_state = out.bogie_state
    no_cmd = out.no_cmd
    nc_cmd = out.nc_cmd
    if st.v_est_ready == 0:
        faults |= NOT_READY
        b = 0
        while b < N_BOGIES:
            mode = BOGIE_RELEASE if b == probed else BOGIE_FILL
            bogie_state[b] = mode
            no_cmd[b] = 1 if mode == BOGIE_RELEASE else 0
            nc_cmd[b] = no_cmd[b]
            out.pulse_ms[b] = 0
            st.pulse[b] = 0
            st.prev_mode[b] = mode
            track_pressure(st, b, mode)
            b += 1
    else:
        active = 0 if v_est < st.cutoff else 1
        margin = st.band_margin
        if st.factors_learned != 0 or st.learn_ticks >= TRUST_TICKS:
            margin = st.learned_margin
        hold_limit = st.safety_ticks - 1  # a break before the safety timer
        if st.clean_run < st.safety_ticks:
            if st.clean_run != st.tick:
                # A reading missing within the safety timer: the bus may lose this
                # break and the next too, and the one after still comes in time.
                hold_limit = st.safety_ticks // 3 - 1
            else:
                # Within the timer of power-up, no reading missed yet: room for one
                # lost break.
                hold_limit = (st.safety_ticks >> 1) - 1
        b = 0
        while b < N_BOGIES:
            a = 2 * b
            lim = st.target[b] + margin  # int32 Q16
            st.pulse[b] = 0
            found = check_recovery(
                st,
                b,
                recovery_creep(st, a, creep[a], dv_est, lim),
                recovery_creep(st, a + 1, creep[a + 1], dv_est, lim),
                lim,
                active,
            )
            faults |= found
            unusable |= (found & WHEEL_FAULTY_MASK) >> WHEEL_FAULTY_SHIFT
            bad = 1 if unusable & (3 << a) else 0
            if bad != 0 and active != 0 and awaited(st, b, unusable) != 0:
                # A reading missing while the bogie modulates: hold until it is back.
                bad = 0
                mode = BOGIE_HOLD
                if st.step_count[b] < STEP_MAX:
                    st.step_count[b] += 1
            elif b == probed:
                mode = BOGIE_RELEASE
                st.mod_active[b] = 0
                st.prevent[b] = 0
            else:
                runaway = release_is_runaway(st, b)  # before modulate changes it
                mode = anticipate(st, b, modulate(st, b, creep, dv_est, lim, active), runaway)
            if mode == BOGIE_HOLD and st.out_run[b] >= hold_limit:
                # A hold that reached its limit ends in one fill step.
                mode = BOGIE_FILL
                st.step_count[b] = 0
                st.pulse[b] = st.break_pulse
            if active != 0 and bogie_guard(st, b, mode, bad, 1 if mode >= BOGIE_HOLD else 0):
                mode = BOGIE_OFF
                st.mod_active[b] = 0
            faults |= bogie_faults(st, b)
            if mode != BOGIE_FILL:
                st.pulse[b] = 0
            bogie_state[b] = mode
            no_cmd[b] = 1 if mode >= BOGIE_HOLD else 0
            nc_cmd[b] = 1 if mode == BOGIE_RELEASE else 0
            out.pulse_ms[b] = st.pulse[b]
            st.prev_mode[b] = mode
            track_pressure(st, b, mode)
            b += 1

    if probed < N_BOGIES:
        probe_advance(st, probed)
    finish(st, out, faults, v_est, viol_before, amin)


def decel_bound(st: CoreState) -> int:
    """This tick's deceleration bound of v_est (Q16.16 m/s per tick, < 0; module doc,
    "Speed reference"), from the previous tick's bogie states and pressure estimates
    and this tick's ``clean_run``."""
    amin = st.amin_dt_ad
    n_mod = 0  # uint8, bogies modulating
    n_full = 0  # uint8, bogies at the full application, not modulating
    b = 0
    while b < N_BOGIES:
        n_mod += st.mod_active[b]
        n_full += at_full_application(st, b)
        b += 1
    if n_mod != 0 and n_full < FULL_BOUND_BOGIES:
        amin = st.amin_dt_mod  # modulating: the rail is low, so is the deceleration
        if st.clean_run >= st.safety_ticks:
            # No faster than the brakes' pressure can decelerate the wagon (while no
            # reading was missed for a safety timer: a bus that loses readings loses
            # commands too, and the cylinders then hold what p_est does not know).
            brake = pressure_bound(st)
            if -brake > amin:
                amin = -brake
    return amin


def pressure_bound(st: CoreState) -> int:
    """The most the wagon can decelerate at this tick's pressure estimates (Q16.16 m/s
    per tick, > 0): ``rest_dec_dt`` plus ``full_dec_dt`` times their mean over the full
    application (module doc, "Speed reference")."""
    total = 0  # int32: three Q16 pressures of at most p_full
    b = 0
    while b < N_BOGIES:
        total += st.p_est[b]
        b += 1
    prod = st.full_dec_dt * total  # int64 < 2**18 * 2**22; both >= 0
    if st.debug:
        st.width_violations += violations_i64(prod)
    return st.rest_dec_dt + prod // (N_BOGIES * st.p_full)  # p_full > 0


def release_is_runaway(st: CoreState, b: int) -> int:
    """1 if a release of bogie b now is a runaway (the wheels could not take the
    pressure): it has filled since its last release, or does not modulate; else 0 (a
    further pulse of the same release)."""
    return 1 if st.filled[b] != 0 or st.mod_active[b] == 0 else 0


def at_full_application(st: CoreState, b: int) -> int:
    """1 if bogie b is at the full application and not modulating, else 0."""
    return 1 if st.mod_active[b] == 0 and st.p_est[b] >= st.p_end else 0


def probe_turn(st: CoreState) -> int:
    """The bogie under the power-up probe this tick (module doc, "Power-up probe"), or
    N_BOGIES for none.  The probe is decided on the first tick that either measures a
    speed (v_est ready) or has every wheelset's reading bound its speed below the
    cut-off: no probe if v_est is at least the cut-off, no wheelset's reading came
    without a new edge (a bound only: standing or locked), and at least two were
    measured with speeds within twice the wear band (the wagon rolls without a slide);
    else the first bogie with both wheelsets ready, its pressure estimate taken as the
    full application (the brake and the valves' fallback may have filled it)."""
    b = st.probe_bogie
    if b != PROBE_UNDECIDED:
        return b
    speed = st.speed
    j = 0
    if st.v_est_ready == 0:
        while j < N_WHEELSETS:
            if st.ready[j] == 0 or speed[j] >= st.cutoff:
                return N_BOGIES  # not yet: a wheelset still has no bound below the cut-off
            j += 1
    elif st.v_est >= st.cutoff:
        lo = I32_MAX
        hi = 0
        n = 0  # wheelsets measured and trusted
        stalled = 0  # wheelsets read without a new edge: standing, or locked
        while j < N_WHEELSETS:
            s = speed[j]
            if st.fresh[j] != 0:
                if st.faulty[j] == 0:
                    n += 1
                    if s < lo:
                        lo = s
                    if s > hi:
                        hi = s
            elif st.ready[j] != 0:
                stalled += 1
            j += 1
        # A wheelset not read yet (a lost frame) is no evidence either way.  Two
        # wheelsets at the band's opposite edges read 2 x band apart.
        if stalled == 0 and n >= 2 and (hi - lo) * WHEEL_FACTOR_ONE <= 2 * st.factor_band * hi:
            st.probe_bogie = N_BOGIES
            return N_BOGIES
    b = 0
    while b < N_BOGIES:
        if st.ready[2 * b] != 0 and st.ready[2 * b + 1] != 0:
            st.probe_bogie = b
            st.probe_run = 0
            st.p_est[b] = st.p_full
            return b
        b += 1
    st.probe_bogie = N_BOGIES
    return N_BOGIES


def probe_advance(st: CoreState, b: int) -> None:
    """After bogie b's probe tick: once its pressure estimate is within half a table
    step of empty, PROBE_SPIN_TICKS more release ticks, and the probe is over."""
    if st.probe_run == 0:
        if st.p_est[b] <= st.p_seg >> 1:
            st.probe_run = 1
        return
    st.probe_run += 1
    if st.probe_run > PROBE_SPIN_TICKS:
        st.probe_bogie = N_BOGIES


def awaited(st: CoreState, b: int, unusable: int) -> int:
    """1 if bogie b modulates and each of its wheelsets unusable this tick (bit j of
    ``unusable``) is only missing: not judged faulty, its last speed still held
    (``ready``, at most ``max_gap_ticks`` ticks old).  Such a bogie holds instead of
    going passive (module doc, "Missing readings")."""
    if st.mod_active[b] == 0:
        return 0
    j = 2 * b
    while j < 2 * b + 2:
        if unusable >> j & 1 and (st.faulty[j] != 0 or st.ready[j] == 0):
            return 0
        j += 1
    return 1


def learn(st: CoreState, v_est: int, n_fresh: int, unusable: int) -> int:
    """Diameter learning on this tick, if its conditions hold (module doc); returns
    FACTOR_OUT_OF_BAND or 0.  Uses the previous tick's bogie states."""
    quiet = 1
    if n_fresh != N_WHEELSETS or unusable != 0 or st.v_est_ready == 0:
        quiet = 0
    elif v_est < st.learn_speed:
        quiet = 0
    elif st.accel_f > st.learn_accel or st.accel_f < -st.learn_accel:
        quiet = 0
    else:
        b = 0
        while b < N_BOGIES:
            if st.prev_mode[b] != BOGIE_FILL or st.mod_active[b] != 0:
                quiet = 0
            b += 1
    if quiet == 0:
        st.learn_run = 0
        return 0
    if st.learn_run < RUN_MAX:
        st.learn_run += 1
    if st.learn_run <= st.learn_settle:
        return 0
    speed = st.speed
    factor = st.wheel_factor
    total = 0  # int64 sum of six int32 speeds
    j = 0
    while j < N_WHEELSETS:
        total += speed[j]
        j += 1
    mean = total // N_WHEELSETS  # >= 0: C truncation; int32
    lo = WHEEL_FACTOR_ONE - st.factor_band
    hi = WHEEL_FACTOR_ONE + st.factor_band
    gain = 1 << st.learn_shift  # int32, 1..4096
    n = st.learn_ticks  # uint16, updates so far (0 after init or load_factors)
    if st.factors_learned != 0:
        n = gain  # loaded or learned: the slow gain only
    faults = 0
    j = 0
    while j < N_WHEELSETS:
        s = speed[j]
        if s > 0:
            t = mean * WHEEL_FACTOR_ONE // s  # int64 < 2**55, both >= 0
            if st.debug:
                st.width_violations += violations_i64(mean * WHEEL_FACTOR_ONE)
            if t < lo:
                t = lo
                faults = FACTOR_OUT_OF_BAND
            elif t > hi:
                t = hi
                faults = FACTOR_OUT_OF_BAND
            f = factor[j]
            if n < gain:
                factor[j] = f + div_trunc(t - f, n + 1)  # running mean of the first samples
            else:
                factor[j] = f + div_trunc(t - f, gain)
        j += 1
    if st.learn_ticks < RUN_MAX:
        st.learn_ticks += 1
    if st.learn_ticks >= st.learned_ticks:
        st.factors_learned = 1
        st.factor_status = 0
    # Bumpless: the corrected speeds and v_est move to the new factors now, so that the
    # next tick's speed changes are the wheels' own, not the factors'.
    corr = st.corr_speed
    v_max = -1  # int32 Q16.16
    v_2nd = -1
    j = 0
    while j < N_WHEELSETS:
        c = speed[j] * factor[j] // WHEEL_FACTOR_ONE  # int64, both >= 0
        if c > I32_MAX:
            c = I32_MAX
        corr[j] = c
        if c > v_max:
            v_2nd = v_max
            v_max = c
        elif c > v_2nd:
            v_2nd = c
        j += 1
    st.v_est = v_max if st.factors_learned != 0 else v_2nd
    return faults


def modulate(st: CoreState, b: int, creep: list[int], dv_est: int, lim: int, active: int) -> int:
    """Bogie b's state this tick (module doc).  ``creep``: this tick's creep per
    wheelset (Q16); ``dv_est``: v_est's change (Q16.16 per tick); ``lim``: the bogie's
    creep limit (Q16).  Updates mod_active, step_count, hold_len, p_slip and target of
    b; p_est is what the previous ticks' commands left in the cylinder."""
    if active == 0:
        st.mod_active[b] = 0
        st.follow[b] = 0
        return BOGIE_OFF
    f = st.follow[b]
    if f > 0:
        # The distance of this tick (v_est Q16.16 m/s x tick_ms; int64 product).
        f -= div_trunc(st.v_est * st.tick_ms, 1000)
        st.follow[b] = f if f > 0 else 0
    ready = st.ready
    fresh = st.fresh
    dvs = st.wheel_dv
    exc = -FAR  # int32 Q16, largest creep - lim of the bogie's wheelsets
    cmax = 0  # int32 Q16, largest creep
    rel_min = 0  # int32 Q16.16 per tick, lowest wheel dv - v_est dv (0: none measured)
    over = 0  # uint8, wheelsets over the limit or running away, not recovering
    recovering = 0  # uint8, wheelsets re-accelerating faster than reacc_dv
    sliding = 0  # uint8, wheelsets running away (deceleration rule)
    rising = 0  # uint8, wheelsets re-accelerating with their own speed rising
    spinning = 0  # uint8, of those, wheelsets spinning up faster than back_dv
    easing = 0  # uint8, wheelsets over the limit decelerating less than v_est
    # The creep a runaway must also show: half the lowest target while the bogie
    # modulates, a quarter from the full application (a wheel entering low rail there
    # locks within a second, so a tick earlier counts; a rolling wheel shows neither).
    gate = st.target_min >> 1 if st.mod_active[b] != 0 else st.target_min >> 2
    j = 2 * b
    while j < 2 * b + 2:
        if ready[j] != 0:
            c = creep[j]
            e = c - lim
            if e > exc:
                exc = e
            if c > cmax:
                cmax = c
            r = 0
            if fresh[j] != 0:
                r = dvs[j] - dv_est
                if r < rel_min:
                    rel_min = r
            slide_j = 1 if r < -st.slide_dv and c > gate else 0
            sliding += slide_j
            if r > st.reacc_dv and dvs[j] > 0:
                rising += 1
                if r > st.back_dv:
                    spinning += 1
            if r > st.reacc_dv and (dvs[j] > 0 or c <= DEEP_SLIDE):
                recovering += 1
            elif e > 0 or slide_j != 0:
                over += 1
                if r > 0 and slide_j == 0:
                    easing += 1
        j += 1
    prev = st.prev_mode[b]
    p = st.p_est[b]  # int32 Q16 bar
    if prev == BOGIE_RELEASE:
        st.since_release[b] = 0
    elif st.since_release[b] < STEP_MAX:
        st.since_release[b] += 1
    if (
        spinning != 0
        and st.rising[b] == 0
        and sliding == 0
        and st.mod_active[b] != 0
        and st.since_release[b] > st.reapply_hold
    ):
        # A wheel starts to spin up, and fast, long after the last release could act:
        # the rail under it came back.
        st.rail_back[b] = 1
    st.rising[b] = 1 if rising != 0 else 0
    if exc > 0 or sliding != 0:
        if over == 0:
            mode = BOGIE_HOLD  # every wheelset over the limit is coming back
        elif (
            exc <= lim
            and st.filled[b] == 0
            and (st.step_count[b] < st.reapply_hold or easing == over)
        ):
            # A one-tick pulse, then watch it act as long as a step takes to, and on
            # while it turns every wheel over the limit.
            mode = BOGIE_HOLD
            if st.step_count[b] < STEP_MAX:
                st.step_count[b] += 1
        else:
            mode = BOGIE_RELEASE
        if sliding != 0 and exc <= 0 and prev != BOGIE_RELEASE:
            # A runaway below the limit: the peak is at or below this creep.
            t = st.target[b]
            if cmax < t:
                t = cmax
            if t < st.target_min:
                t = st.target_min
            st.target[b] = t
        if mode == BOGIE_RELEASE:
            st.rail_back[b] = 0
            st.follow[b] = 0  # its own wheels on that rail decide from now
            # The first release since a fill: the wheel could not take this pressure.
            if release_is_runaway(st, b):
                st.p_slip[b] = p
                st.near_hold[b] = near_spacing(st, b)
            st.mod_active[b] = 1
            st.step_count[b] = 0
            st.hold_len[b] = st.near_hold[b]
        return mode
    if st.mod_active[b] == 0:
        return BOGIE_FILL
    if p >= st.p_end:
        st.mod_active[b] = 0  # back at the full application: modulation is over
        st.rail_back[b] = 0
        st.follow[b] = 0
        return BOGIE_FILL
    if recovering != 0:
        return BOGIE_HOLD
    if exc > -(lim >> 2) and rel_min >= -(st.slide_dv >> 1):
        # Stable within a quarter of the limit: the peak is higher; climb.
        t = st.target[b] + st.target_rise
        if t > st.target_max:
            t = st.target_max
        st.target[b] = t
    # Quick steps back to just below the pressure of the last runaway, then slow ones,
    # each spaced less than the one before while none causes a runaway.
    slip = st.p_slip[b]
    aim = slip - slip * st.reapply_gap // Q16_ONE  # int64 product, both >= 0
    tick_rise = press_step(st.fill_step, b, p, st.p_seg)
    rise = pulse_share(st, tick_rise, step_pulse(st, p, tick_rise, st.quick_pulse))
    quick = 1 if p + rise <= aim or st.rail_back[b] != 0 else 0
    hold = st.reapply_hold if quick != 0 else st.hold_len[b]
    # The lowest creep of the wagon's wheelsets (>= 0): what they all show is v_est's
    # error (v_est follows wheels that all creep), not this bogie's pressure.
    low = FAR  # int32 Q16
    j = 0
    while j < N_WHEELSETS:
        if ready[j] != 0 and creep[j] < low:
            low = creep[j]
        j += 1
    if low < 0 or low == FAR:
        low = 0
    room = 1 if quick != 0 or cmax - low < st.target[b] >> 1 else 0
    if st.step_count[b] >= hold and room != 0 and st.follow[b] == 0:
        st.step_count[b] = 0
        pulse = st.quick_pulse if quick != 0 else st.step_pulse
        st.pulse[b] = step_pulse(st, p, tick_rise, pulse)
        if quick == 0:
            h = st.hold_len[b] >> 1
            if h < st.reapply_hold:
                h = st.reapply_hold
            st.hold_len[b] = h
        return BOGIE_FILL
    if st.step_count[b] < STEP_MAX:
        st.step_count[b] += 1
    return BOGIE_HOLD


def near_spacing(st: CoreState, b: int) -> int:
    """Hold ticks before bogie b's first slow step after the runaway of this tick (its
    first release since a fill), from its modulation state before the tick: a runaway
    within ``step_runaway`` hold ticks of a step was that step's (the pressure just
    below the peak holds; stepping it again soon costs a release and its air each
    time): twice the last spacing, up to ``near_max``.  A runaway from the full
    application, or later after a step (the rail changed), restarts at
    ``reapply_hold_near``, and so does every runaway while a reading has been missing
    within the safety timer (``clean_run``): a bus that loses readings loses valve
    commands too, and a lost step after a long hold would leave the valves holding
    past the timer."""
    if st.mod_active[b] == 0 or st.step_count[b] > st.step_runaway:
        return st.reapply_hold_near
    if st.clean_run < st.safety_ticks:
        return st.reapply_hold_near
    n = st.near_hold[b]  # 0 before the bogie's first runaway (an anticipated release)
    if n < st.reapply_hold_near:
        n = st.reapply_hold_near
    n += n
    if n > st.near_max:
        n = st.near_max
    return n


def anticipate(st: CoreState, b: int, mode: int, runaway: int) -> int:
    """Bogie b's state after the anticipation (module doc): ``mode`` as modulate
    decided it, ``runaway`` release_is_runaway(b) before this tick's modulate.  A
    runaway arms ``anticipate`` release ticks on every other bogie at the full
    application; an armed bogie releases them (unless its own wheels decide) and then
    re-applies as after a runaway."""
    if mode == BOGIE_RELEASE:
        st.prevent[b] = 0
        if runaway != 0:
            k = 0
            while k < N_BOGIES:
                if k != b and at_full_application(st, k) != 0:
                    st.prevent[k] = st.anticipate
                    if st.anticipate != 0:
                        d = k - b if k > b else b - k  # bogie pitches to the spot
                        st.follow[k] = st.bogie_pitch * d + st.follow_margin
                k += 1
        return mode
    if st.prevent[b] == 0 or mode == BOGIE_OFF:
        return mode
    st.prevent[b] -= 1
    st.rail_back[b] = 0
    p = st.p_est[b]
    # Re-apply around the pressure this release leaves, as after a runaway from it.
    st.p_slip[b] = p - press_step(st.vent_step, b, p, st.p_seg)
    st.mod_active[b] = 1
    st.step_count[b] = 0
    st.hold_len[b] = st.reapply_hold_near
    return BOGIE_RELEASE


def recovery_creep(st: CoreState, j: int, c: int, dv_est: int, lim: int) -> int:
    """Wheelset j's creep ``c`` as the no-recovery check (firmware.safety) sees it: at
    most ``lim`` while the wheel re-accelerates faster than ``reacc_dv`` (it is
    recovering; the adaptive logic holds then instead of venting, so its creep stays
    above the limit longer than under release).  Unlike modulate's hold, this does not
    ask a wheel above ``DEEP_SLIDE`` for its own speed to rise: a wheel locked on low
    rail beside a rolling partner is vented on, not faulty, and judged faulty it would
    make its bogie passive (the brake applied) with the wheel still locked.  An encoder
    reading slow follows v_est and never re-accelerates against it, so it is still
    caught."""
    if c > lim and st.fresh[j] != 0 and st.wheel_dv[j] - dv_est > st.reacc_dv:
        return lim
    return c


def press_step(table: list[int], b: int, p: int, seg: int) -> int:
    """Bogie b's per-tick pressure step (Q16 bar, >= 0) at pressure ``p`` (Q16 bar
    gauge, clamped to the table), interpolated linearly in ``table`` (fill_step or
    vent_step, spacing ``seg`` > 0)."""
    if p < 0:
        p = 0
    k = p // seg  # both >= 0
    if k >= PRESS_SEGS:
        return table[b * PRESS_POINTS + PRESS_SEGS]
    i = b * PRESS_POINTS + k
    lo = table[i]
    return lo + div_trunc((table[i + 1] - lo) * (p - k * seg), seg)


def step_pulse(st: CoreState, p: int, tick_rise: int, pulse: int) -> int:
    """The pulse of a re-application step from pressure ``p`` (Q16 bar gauge, >= 0)
    whose whole fill tick would add ``tick_rise`` (Q16 bar): ``pulse`` (ms) where that
    is more than ``pulse_above`` of ``p`` (a tick's step is large against the pressure
    the rail takes: low rail), else 0, the whole tick (near the full application a
    tick is a small step, and pulsing would only slow the re-application)."""
    if pulse == 0 or tick_rise * Q16_ONE <= p * st.pulse_above:  # int64, both >= 0
        return 0
    return pulse


def pulse_share(st: CoreState, step: int, pulse: int) -> int:
    """The part of a tick's pressure ``step`` (Q16 bar, >= 0) that a pulse of ``pulse``
    ms gives (0: the whole tick).  Linear in the pulse: the cylinder pressure changes
    little within a tick, and the solenoid's lag takes from the pulse's start about
    what it adds after its end (a first-order lag passes on the whole of its input)."""
    if pulse == 0 or pulse >= st.tick_ms:
        return step
    return step * pulse // st.tick_ms  # both >= 0; < 2**31 (step < 2**24, pulse < 256)


def track_pressure(st: CoreState, b: int, mode: int) -> None:
    """Advance bogie b's pressure estimate by one tick of ``mode`` (and its pulse,
    ``st.pulse[b]``): OFF and FILL fill toward the full application, RELEASE vents,
    HOLD keeps it."""
    p = st.p_est[b]
    if mode == BOGIE_RELEASE:
        p -= pulse_share(st, press_step(st.vent_step, b, p, st.p_seg), st.pulse[b])
        if p < 0:
            p = 0
        st.filled[b] = 0
    elif mode != BOGIE_HOLD:
        p += pulse_share(st, press_step(st.fill_step, b, p, st.p_seg), st.pulse[b])
        if p > st.p_full:
            p = st.p_full
        st.filled[b] = 1
    st.p_est[b] = p
