"""The core's records: caller-owned state, inputs and outputs (C structs).

All three are allocated once (``CoreInputs()``, ``CoreOutputs()``, ``core.init``) and
then written in place; ``step`` never creates one.  The state is an instance in the
CMSIS manner: ``CoreState`` holds the constants ``init`` derives and inherits the
changing part, ``CoreVars``, which alone ``reset`` zeroes and a snapshot copies.
Every field is an int or a list of ints of fixed length, with its C type in the
comment.  Wheelsets are indexed 0..5, bogies 0..2,
``BOGIE_OF_WHEELSET = (0, 0, 1, 1, 2, 2)`` (docs/seams.md).

These classes do not validate what a caller writes into them: ``step`` range-checks the
input values and reports faults, but replacing a list by one of another length or type
is a programming error outside the core's contract.
"""

from __future__ import annotations

from firmware.fixed import PRESS_SEGS, WHEEL_FACTOR_ONE

N_WHEELSETS = 6
N_BOGIES = 3
PRESS_POINTS = PRESS_SEGS + 1  # tabulated pressures per bogie (firmware.adaptive)
PRESS_TABLE = N_BOGIES * PRESS_POINTS  # length of fill_step / vent_step
N_FAULT_BITS = 32
BOGIE_OF_WHEELSET = (0, 0, 1, 1, 2, 2)


class CoreInputs:
    """One tick's encoder readings, as the adapter latched them (docs/seams.md).

    pulse_count[6]:    uint16, 12-bit wrapping pulse count.
    edge_time_us[6]:   uint32, 20-bit wrapping encoder-clock time of the latest edge.
    sample_time_us[6]: uint32, 20-bit wrapping encoder-clock time of the sample.
    valid[6]:          uint8, 1 if a reading arrived for this tick and passed its checks.
    """

    __slots__ = ("pulse_count", "edge_time_us", "sample_time_us", "valid")

    def __init__(self) -> None:
        self.pulse_count: list[int] = [0] * N_WHEELSETS
        self.edge_time_us: list[int] = [0] * N_WHEELSETS
        self.sample_time_us: list[int] = [0] * N_WHEELSETS
        self.valid: list[int] = [0] * N_WHEELSETS


class CoreOutputs:
    """One tick's results, written in place by ``step``.

    no_cmd[3], nc_cmd[3]: uint8, valve solenoids per bogie, 1 = energised.
    pulse_ms[3]:    uint8, ms the bogie's fill or release lasts before it holds for the
                    rest of the tick (ValveCommand PulseN); 0 = the whole tick.
    v_est:          int32, Q16.16 m/s, estimated vehicle speed (0 while NOT_READY).
    wheel_speed[6]: int32, Q16.16 m/s, peripheral speed of each wheelset (0 = none yet).
    creep[6]:       int32, Q16 (65536 = 100 %), eq (14); 0 for a wheelset without speed.
    bogie_state[3]: uint8, 0 OFF, 1 FILL, 2 HOLD, 3 RELEASE (firmware.slide_logic).
    faults:         uint32, this tick's bits of firmware.faults.
    tick:           uint16, index of this step since reset, wrapping (first step = 0).
    """

    __slots__ = (
        "no_cmd",
        "nc_cmd",
        "v_est",
        "wheel_speed",
        "creep",
        "bogie_state",
        "faults",
        "tick",
        "pulse_ms",
    )

    def __init__(self) -> None:
        self.no_cmd: list[int] = [0] * N_BOGIES
        self.nc_cmd: list[int] = [0] * N_BOGIES
        self.pulse_ms: list[int] = [0] * N_BOGIES
        self.v_est: int = 0
        self.wheel_speed: list[int] = [0] * N_WHEELSETS
        self.creep: list[int] = [0] * N_WHEELSETS
        self.bogie_state: list[int] = [0] * N_BOGIES
        self.faults: int = 0
        self.tick: int = 0


_VAR_SCALARS = (
    "v_est",
    "v_est_ready",
    "tick",
    "width_violations",
    "prev_faults",
    "factors_learned",
    "factor_status",
    "learn_run",
    "learn_ticks",
    "accel_f",
    "clean_run",
    "probe_bogie",
    "probe_run",
)
_VAR_LISTS = (
    "seeded",
    "ready",
    "fresh",
    "age",
    "prev_count",
    "prev_sample",
    "since_edge",
    "since_known",
    "speed",
    "faulty",
    "zero_run",
    "norec_run",
    "out_run",
    "inhibited",
    "passive",
    "fault_count",
    "wheel_factor",
    "corr_speed",
    "wheel_dv",
    "mod_active",
    "step_count",
    "target",
    "prev_mode",
    "p_est",
    "p_slip",
    "hold_len",
    "near_hold",
    "filled",
    "prevent",
    "since_release",
    "rising",
    "rail_back",
    "follow",
    "pulse",
)


class CoreVars:
    """The core's changing state: zeroed by ``reset``, written by every ``step``.

    This is the state buffer of a CMSIS-style instance: everything a tick changes, and
    nothing else, so that saving and restoring the controller is one plain copy
    (``copy_from``, a ``memcpy`` in C) and the constants are never copied or touched.

    Per wheelset j:
      seeded[j]       uint8  a previous reading is stored
      ready[j]        uint8  speed[j] holds a speed (or an upper bound of it) usable
                             for creep
      fresh[j]        uint8  speed[j] was measured on this tick (enters v_est)
      age[j]          uint8  ticks since the last usable reading (saturating)
      prev_count[j]   uint16 12-bit count of the last usable reading
      prev_sample[j]  uint32 20-bit sample time of the last usable reading
      since_edge[j]   int32  us from the latest edge to prev_sample (saturating)
      since_known[j]  uint8  since_edge is exact (an edge was seen after the seed);
                             before that it is only a lower bound
      speed[j]        int32  Q16.16 m/s
      faulty[j]       uint8  wheelset judged faulty (latched until standstill)
      zero_run[j]     uint16 consecutive ticks reading zero while moving (saturating)
      norec_run[j]    uint16 consecutive ticks above the threshold, bogie out of fill,
                             partner rolling (saturating)
    per bogie b:
      out_run[b]      uint16 consecutive ticks commanded out of fill (saturating)
      inhibited[b]    uint8  safety timer expired: WSP inhibited until standstill
      passive[b]      uint8  the bogie was OFF for a fault (passive/inhibited) last tick
    and: v_est (int32 Q16.16), v_est_ready (uint8), tick (uint16),
    width_violations (uint32, saturating; debug mode), prev_faults (uint32, last tick's
    faults), fault_count[32] (uint16 each, saturating: onsets of each fault bit).

    Adaptive logic (firmware.adaptive; the paper's logic leaves them as reset has them):
      wheel_factor[j] int32  Q8.24 learned diameter factor (fixed.WHEEL_FACTOR_ONE = 1).
                             Not zeroed by ``reset``: it describes the wheels, not the
                             run; ``init`` sets 1, ``core.load_factors`` the saved ones
      corr_speed[j]   int32  Q16.16 m/s, speed[j] corrected by its factor
      wheel_dv[j]     int32  Q16.16 m/s per tick, change of corr_speed since the last
                             tick (0 unless measured on both)
      factors_learned uint8  1: the factors are trusted (loaded, or learned long enough)
                             (kept by ``reset``, like the factors)
      factor_status   uint8  1: the last load_factors rejected its factors (kept by reset)
      learn_run       uint16 consecutive ticks the learning conditions held (saturating)
      learn_ticks     uint16 learning updates since init (saturating; kept by reset)
      accel_f         int32  filtered v_est change per tick, Q16.16 x ACCEL_FILTER_GAIN
      clean_run       uint8  consecutive ticks with every reading valid (saturating at
                             255; 0 after init and reset)
      probe_bogie     uint8  the bogie whose turn it is in the power-up probe
                             (firmware.adaptive, "Power-up probe"); N_BOGIES: over
      probe_run       uint8  0: that bogie's probe has not begun; 1: it vents toward
                             an empty cylinder; 2..: ticks since the estimate said empty
    per bogie b:
      mod_active[b]   uint8  the bogie is modulating (from a release until the pressure
                             estimate is back at the full application)
      step_count[b]   uint8  hold ticks since its last re-application step or release
      target[b]       int32  Q16 creep target (moves toward the adhesion peak)
      prev_mode[b]    uint8  last tick's bogie state
      p_est[b]        int32  Q16 bar gauge, estimated cylinder pressure after this
                             tick's command (firmware.adaptive, "Cylinder pressure")
      p_slip[b]       int32  Q16 bar gauge, p_est at the last runaway
      hold_len[b]     uint8  hold ticks before the next slow re-application step
      near_hold[b]    uint8  hold ticks before the first slow step after a runaway
                             (reapply_hold_near, doubled per runaway a step caused;
                             0 until the first runaway)
      filled[b]       uint8  a fill tick since the bogie's last release tick
      prevent[b]      uint8  release ticks still to come because another bogie ran
                             away while this one was at the full application
                             (firmware.adaptive)
      since_release[b] uint8 ticks since the bogie's last release tick (saturating
                             at 255)
      rising[b]       uint8  on the previous tick a wheelset of the bogie
                             re-accelerated with its own speed rising
      rail_back[b]    uint8  the rail under the bogie came back: it re-applies in
                             quick steps up to the full application (firmware.
                             adaptive, "rail coming back")
      follow[b]       int32  Q16.16 m the wagon still travels before the bogie has
                             passed the spot where another one ran away from the
                             full application; it steps no pressure up before
                             (firmware.adaptive, "anticipation"); 0: none
      pulse[b]        uint8  ms of this tick's fill before the bogie holds (0: the
                             whole tick; CoreOutputs.pulse_ms)
    """

    __slots__ = _VAR_SCALARS + _VAR_LISTS

    def __init__(self) -> None:
        self.seeded: list[int] = [0] * N_WHEELSETS
        self.ready: list[int] = [0] * N_WHEELSETS
        self.fresh: list[int] = [0] * N_WHEELSETS
        self.age: list[int] = [0] * N_WHEELSETS
        self.prev_count: list[int] = [0] * N_WHEELSETS
        self.prev_sample: list[int] = [0] * N_WHEELSETS
        self.since_edge: list[int] = [0] * N_WHEELSETS
        self.since_known: list[int] = [0] * N_WHEELSETS
        self.speed: list[int] = [0] * N_WHEELSETS
        self.v_est: int = 0
        self.v_est_ready: int = 0
        self.tick: int = 0
        self.width_violations: int = 0
        self.faulty: list[int] = [0] * N_WHEELSETS
        self.zero_run: list[int] = [0] * N_WHEELSETS
        self.norec_run: list[int] = [0] * N_WHEELSETS
        self.out_run: list[int] = [0] * N_BOGIES
        self.inhibited: list[int] = [0] * N_BOGIES
        self.passive: list[int] = [0] * N_BOGIES
        self.prev_faults: int = 0
        self.fault_count: list[int] = [0] * N_FAULT_BITS
        self.wheel_factor: list[int] = [WHEEL_FACTOR_ONE] * N_WHEELSETS
        self.corr_speed: list[int] = [0] * N_WHEELSETS
        self.wheel_dv: list[int] = [0] * N_WHEELSETS
        self.factors_learned: int = 0
        self.factor_status: int = 0
        self.learn_run: int = 0
        self.learn_ticks: int = 0
        self.accel_f: int = 0
        self.clean_run: int = 0
        self.probe_bogie: int = 0
        self.probe_run: int = 0
        self.mod_active: list[int] = [0] * N_BOGIES
        self.step_count: list[int] = [0] * N_BOGIES
        self.target: list[int] = [0] * N_BOGIES
        self.prev_mode: list[int] = [0] * N_BOGIES
        self.p_est: list[int] = [0] * N_BOGIES
        self.p_slip: list[int] = [0] * N_BOGIES
        self.hold_len: list[int] = [0] * N_BOGIES
        self.near_hold: list[int] = [0] * N_BOGIES
        self.filled: list[int] = [0] * N_BOGIES
        self.prevent: list[int] = [0] * N_BOGIES
        self.since_release: list[int] = [0] * N_BOGIES
        self.rising: list[int] = [0] * N_BOGIES
        self.rail_back: list[int] = [0] * N_BOGIES
        self.follow: list[int] = [0] * N_BOGIES
        self.pulse: list[int] = [0] * N_BOGIES

    def copy_from(self, other: CoreVars) -> None:
        """Overwrite this changing state with ``other``'s, in place (lists keep their
        identity, so references the caller holds stay valid). Constants are untouched:
        ``other`` may be a ``CoreState`` or a bare ``CoreVars`` saved from one."""
        for name in _VAR_SCALARS:
            setattr(self, name, getattr(other, name))
        for name in _VAR_LISTS:
            getattr(self, name)[:] = getattr(other, name)


ADAPTIVE_CONSTANTS = (
    "mode",
    "factor_band",
    "band_margin",
    "learned_margin",
    "learn_speed",
    "learn_accel",
    "learn_settle",
    "learn_shift",
    "learned_ticks",
    "amin_dt_ad",
    "amin_dt_mod",
    "full_dec_dt",
    "rest_dec_dt",
    "target_init",
    "target_min",
    "target_max",
    "target_rise",
    "slide_dv",
    "reacc_dv",
    "back_dv",
    "reapply_hold",
    "reapply_hold_near",
    "reapply_gap",
    "step_runaway",
    "near_max",
    "anticipate",
    "bogie_pitch",
    "follow_margin",
    "tick_ms",
    "step_pulse",
    "quick_pulse",
    "break_pulse",
    "pulse_above",
    "p_full",
    "p_seg",
    "p_end",
    "fill_step",
    "vent_step",
)
"""The constants ``core.init`` sets for the adaptive logic only (CoreState's last
slots; the vector files of adaptive runs list them in their header)."""


class CoreState(CoreVars):
    """The controller instance: the constants ``init`` derives, and (inherited from
    ``CoreVars``) the changing state. ``step`` reads the constants and never writes
    them; ``reset`` zeroes only the changing state.

    Constants (fixed point, computed once by ``firmware.core.init``):
      k_pulse[6]      int64  distance per pulse, speed_q16 = dc * k_pulse // dt_us
      tick_us         int32  nominal tick period, us
      max_gap_ticks   uint8  longest run of unusable readings after which the 20-bit
                             clock can still be differenced (else re-seed)
      amin_dt         int32  Q16.16 m/s, a_min * tick period (negative)
      reference_rank  uint8  1: v_max is the fastest measured wheelset; 2: the second
                             fastest (the fastest when only one was measured)
      cutoff          int32  Q16.16 m/s, WSP off below it
      band_lower[n]   int32  Q16.16 m/s, lower edge of each Table 2 band
      threshold[n]    int32  Q16, creep threshold of each band
      n_bands         uint8
      debug           bool   check intermediates against their C widths
      safety_ticks    uint16 safety timer in ticks (a bogie may be out of fill this many
                             consecutive ticks, no more)
      jump_max        int32  Q16.16 m/s, largest plausible speed change per tick
      zero_speed      int32  Q16.16 m/s, below it a wheelset "reads zero"
      zero_ticks      uint16 ticks a wheelset may read zero while moving
      norec_ticks     uint16 ticks a wheelset of a released bogie may show creep above
                             the threshold while its partner rolls
      min_advance_us  int32  a usable reading's sample time must advance at least this
    Adaptive logic (firmware.adaptive), all computed by init whatever the mode:
      mode            uint8  MODE_PAPER 0 or MODE_ADAPTIVE 1 (firmware.core)
      factor_band     int32  Q8.24, learnable band: factors within ONE +- factor_band
      band_margin     int32  Q16 creep, the same band as creep (allowed while unlearned)
      learned_margin  int32  Q16 creep, margin once learned
      learn_speed     int32  Q16.16 m/s, no learning below it
      learn_accel     int32  Q16.16 m/s per tick x ACCEL_FILTER_GAIN, |accel_f| limit
      learn_settle    uint16 ticks the learning conditions must hold first
      learn_shift     uint8  factor += (target - factor) / 2**learn_shift per update
      learned_ticks   uint16 learning updates after which the factors count as learned
      amin_dt_ad      int32  Q16.16 m/s per tick, the adaptive v_est deceleration bound
      amin_dt_mod     int32  Q16.16 m/s per tick, the same while a bogie modulates
      full_dec_dt     int32  Q16.16 m/s per tick (> 0), the full application's most
                             deceleration (the pressure bound of firmware.adaptive)
      rest_dec_dt     int32  Q16.16 m/s per tick (>= 0), the unbraked wagon's most
      target_init, target_min, target_max  int32 Q16 creep target and its bounds
      target_rise     int32  Q16 per tick, climb of the target while stable
      slide_dv        int32  Q16.16 m/s per tick (> 0), wheel-below-vehicle decel limit
      reacc_dv        int32  Q16.16 m/s per tick (> 0), re-acceleration that means recovery
      back_dv         int32  Q16.16 m/s per tick (> 0), spin-up that marks the rail come back
      reapply_hold    uint8  hold ticks between two quick fill steps, and the shortest
                             spacing of the slow ones
      reapply_hold_near uint8 hold ticks before the first slow step after a runaway
      reapply_gap     int32  Q16 fraction of p_slip below which quick steps stop
      step_runaway    uint8  a runaway at most this many hold ticks after a fill step
                             was caused by it (near_hold doubles)
      near_max        uint8  the most near_hold grows to: 2 (safety_ticks - 5) / 3, so
                             that a slow step lost on the bus still leaves the next
                             one before the safety timer; at least reapply_hold_near
      anticipate      uint8  release ticks of the other bogies at the full application
                             when one runs away from it
      bogie_pitch     int32  Q16.16 m between neighbouring bogies' centres (> 0)
      follow_margin   int32  Q16.16 m (>= 0) a follower travels past the pitch before
                             it steps up again after an anticipated release
      tick_ms         uint16 the tick period in ms (> 0; a pulse's share of a tick)
      step_pulse      uint8  ms of a slow re-application step's fill (0: a whole tick)
      quick_pulse     uint8  ms of a quick re-application step's fill (0: a whole tick)
      break_pulse     uint8  ms of the fill that ends a hold at its limit (0: a whole
                             tick)
      pulse_above     int32  Q16 fraction: a step is pulsed only where a whole fill
                             tick would add more than this share of the pressure
      p_full          int32  Q16 bar gauge, the full application (model source)
      p_seg           int32  Q16 bar, p_full / PRESS_SEGS (table spacing, > 0)
      p_end           int32  Q16 bar gauge, p_est at or above which modulation ends
      fill_step[3*17] int32  Q16 bar, pressure rise of one fill tick at pressure
                             k * p_seg (bogie b: entries 17 b .. 17 b + 16)
      vent_step[3*17] int32  Q16 bar, pressure fall of one release tick, the same way
    """

    __slots__ = (
        "k_pulse",
        "tick_us",
        "max_gap_ticks",
        "amin_dt",
        "reference_rank",
        "cutoff",
        "band_lower",
        "threshold",
        "n_bands",
        "debug",
        "safety_ticks",
        "jump_max",
        "zero_speed",
        "zero_ticks",
        "norec_ticks",
        "min_advance_us",
        *ADAPTIVE_CONSTANTS,
    )

    def __init__(self) -> None:
        super().__init__()
        self.k_pulse: list[int] = [0] * N_WHEELSETS
        self.tick_us: int = 0
        self.max_gap_ticks: int = 0
        self.amin_dt: int = 0
        self.reference_rank: int = 1
        self.cutoff: int = 0
        self.band_lower: list[int] = []
        self.threshold: list[int] = []
        self.n_bands: int = 0
        self.debug: bool = False
        self.safety_ticks: int = 0
        self.jump_max: int = 0
        self.zero_speed: int = 0
        self.zero_ticks: int = 0
        self.norec_ticks: int = 0
        self.min_advance_us: int = 0
        self.mode: int = 0
        self.factor_band: int = 0
        self.band_margin: int = 0
        self.learned_margin: int = 0
        self.learn_speed: int = 0
        self.learn_accel: int = 0
        self.learn_settle: int = 0
        self.learn_shift: int = 0
        self.learned_ticks: int = 0
        self.amin_dt_ad: int = 0
        self.amin_dt_mod: int = 0
        self.full_dec_dt: int = 0
        self.rest_dec_dt: int = 0
        self.target_init: int = 0
        self.target_min: int = 0
        self.target_max: int = 0
        self.target_rise: int = 0
        self.slide_dv: int = 0
        self.reacc_dv: int = 0
        self.back_dv: int = 0
        self.reapply_hold: int = 0
        self.reapply_hold_near: int = 0
        self.reapply_gap: int = 0
        self.step_runaway: int = 0
        self.near_max: int = 0
        self.anticipate: int = 0
        self.bogie_pitch: int = 0
        self.follow_margin: int = 0
        self.tick_ms: int = 100
        self.step_pulse: int = 0
        self.quick_pulse: int = 0
        self.break_pulse: int = 0
        self.pulse_above: int = 0
        self.p_full: int = 0
        self.p_seg: int = 1
        self.p_end: int = 0
        self.fill_step: list[int] = [0] * PRESS_TABLE
        self.vent_step: list[int] = [0] * PRESS_TABLE
