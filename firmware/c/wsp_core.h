/*
 * WSP controller core, C99: init / reset / step over caller-owned records.
 *
 * The same code as the Python core (firmware/core.py and the modules it calls), one
 * C file per Python module, held to it bit for bit (tests/vectors/, tests/test_port_*.py).
 *
 *     static wsp_core_state_t st;                 once
 *     static const wsp_core_consts_t cal = WSP_CALIBRATION_CONSTS;   (wsp_calibration.h)
 *     wsp_core_init(&st, &cal);                   once: copy the constants, reset
 *     wsp_core_load_factors(&st, saved, 6);       optional: learned wheel factors
 *     every 100 ms: fill in ; wsp_core_step(&st, &in, &out) ; send out
 *
 * The constants come from `python -m firmware.calibration --emit-c FILE`, which writes
 * exactly the integers Python's core.init derives from a calibration file: the float
 * conversion happens once, in Python, never on the board.
 *
 * Every record below mirrors firmware/state.py field for field (the names are checked
 * by tests/test_port_headers.py), with the C type its docstring gives; the units and
 * formats are stated there and in firmware/fixed.py.  Nothing here allocates, recurses, uses floating point or calls
 * libc beyond string.h; step never fails: abnormal inputs become bits of out->faults
 * (wsp_faults.h).  Saving and restoring the controller is one memcpy of `v`.
 *
 * The struct bodies are also read by firmware/calibration_c.py (the emitter and the
 * ctypes mirror of the tests): one field per line, `type name;` or `type name[N];`
 * with N a number or a macro defined in this file.
 */
#ifndef WSP_CORE_H
#define WSP_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define WSP_N_WHEELSETS 6
#define WSP_N_BOGIES 3
#define WSP_N_FAULT_BITS 32
#define WSP_MAX_BANDS 8 /* firmware.calibration.MAX_BANDS */
#define WSP_MODE_PAPER 0u    /* consts.mode: the paper's logic (firmware/core.py) */
#define WSP_MODE_ADAPTIVE 1u /* consts.mode: firmware/adaptive.py */
#define WSP_PRESS_SEGS 16    /* fixed.PRESS_SEGS: segments of the pressure-step tables */
#define WSP_PRESS_POINTS 17  /* state.PRESS_POINTS: tabulated pressures per bogie */
#define WSP_PRESS_TABLE 51   /* state.PRESS_TABLE: 3 bogies x 17 points */

/* One tick's encoder readings as the adapter latched them (CoreInputs). */
typedef struct wsp_core_inputs {
    uint16_t pulse_count[WSP_N_WHEELSETS];    /* 12-bit wrapping pulse count */
    uint32_t edge_time_us[WSP_N_WHEELSETS];   /* 20-bit wrapping us, latest edge */
    uint32_t sample_time_us[WSP_N_WHEELSETS]; /* 20-bit wrapping us, the sample */
    uint8_t valid[WSP_N_WHEELSETS];           /* 1 = arrived and passed its checks */
} wsp_core_inputs_t;

/* One tick's results, written by wsp_core_step (CoreOutputs). */
typedef struct wsp_core_outputs {
    uint8_t no_cmd[WSP_N_BOGIES];          /* NO solenoid, 1 = energised */
    uint8_t nc_cmd[WSP_N_BOGIES];          /* NC solenoid, 1 = energised */
    int32_t v_est;                         /* Q16.16 m/s */
    int32_t wheel_speed[WSP_N_WHEELSETS];  /* Q16.16 m/s */
    int32_t creep[WSP_N_WHEELSETS];        /* Q16, 65536 = 100 % */
    uint8_t bogie_state[WSP_N_BOGIES];     /* 0 OFF, 1 FILL, 2 HOLD, 3 RELEASE */
    uint32_t faults;                       /* wsp_faults.h bits, this tick */
    uint16_t tick;                         /* step index since reset, wrapping */
    /* ms the bogie's fill or release lasts before it holds for the rest of the tick
     * (ValveCommand PulseN); 0 = the whole tick */
    uint8_t pulse_ms[WSP_N_BOGIES];
} wsp_core_outputs_t;

/* The changing state (CoreVars): zeroed by wsp_core_reset, written by every step. */
typedef struct wsp_core_vars {
    uint8_t seeded[WSP_N_WHEELSETS];
    uint8_t ready[WSP_N_WHEELSETS];
    uint8_t fresh[WSP_N_WHEELSETS];
    uint8_t age[WSP_N_WHEELSETS];
    uint16_t prev_count[WSP_N_WHEELSETS];
    uint32_t prev_sample[WSP_N_WHEELSETS];
    int32_t since_edge[WSP_N_WHEELSETS];
    uint8_t since_known[WSP_N_WHEELSETS];
    int32_t speed[WSP_N_WHEELSETS];
    int32_t v_est;
    uint8_t v_est_ready;
    uint16_t tick;
    uint32_t width_violations;
    uint8_t faulty[WSP_N_WHEELSETS];
    uint16_t zero_run[WSP_N_WHEELSETS];
    uint16_t norec_run[WSP_N_WHEELSETS];
    uint16_t out_run[WSP_N_BOGIES];
    uint8_t inhibited[WSP_N_BOGIES];
    uint8_t passive[WSP_N_BOGIES];
    uint32_t prev_faults;
    uint16_t fault_count[WSP_N_FAULT_BITS];
    /* Adaptive logic (firmware/adaptive.py). Kept by reset: wheel_factor,
     * factors_learned, factor_status, learn_ticks (they describe the wheels). */
    int32_t wheel_factor[WSP_N_WHEELSETS]; /* Q8.24, 1 << 24 = 1.0 */
    int32_t corr_speed[WSP_N_WHEELSETS];   /* Q16.16 m/s, speed x factor */
    int32_t wheel_dv[WSP_N_WHEELSETS];     /* Q16.16 m/s per tick */
    uint8_t factors_learned;
    uint8_t factor_status;
    uint16_t learn_run;
    uint16_t learn_ticks;
    int32_t accel_f; /* Q16.16 m/s per tick x 8, filtered */
    uint8_t clean_run; /* consecutive ticks with every reading valid (saturating) */
    uint8_t probe_bogie; /* the power-up probe's bogie; WSP_N_BOGIES: over */
    uint8_t probe_run;   /* 0: venting toward empty; 1..: ticks since it read empty */
    uint8_t mod_active[WSP_N_BOGIES];
    uint8_t step_count[WSP_N_BOGIES];
    int32_t target[WSP_N_BOGIES]; /* Q16 creep target */
    uint8_t prev_mode[WSP_N_BOGIES];
    int32_t p_est[WSP_N_BOGIES];  /* Q16 bar gauge, estimated cylinder pressure */
    int32_t p_slip[WSP_N_BOGIES]; /* Q16 bar gauge, p_est at the last runaway */
    uint8_t hold_len[WSP_N_BOGIES];
    uint8_t near_hold[WSP_N_BOGIES]; /* hold before the first slow step after a runaway */
    uint8_t filled[WSP_N_BOGIES];
    uint8_t prevent[WSP_N_BOGIES]; /* anticipated release ticks still to come */
    uint8_t since_release[WSP_N_BOGIES]; /* ticks since the last release (saturating) */
    uint8_t rising[WSP_N_BOGIES];    /* a wheelset re-accelerated on the previous tick */
    uint8_t rail_back[WSP_N_BOGIES]; /* the rail came back: quick steps to full */
    int32_t follow[WSP_N_BOGIES];    /* Q16.16 m to travel before stepping up again */
    uint8_t pulse[WSP_N_BOGIES];     /* ms of this tick's fill, then hold (0: whole tick) */
} wsp_core_vars_t;

/* The constants wsp_core_init copies (CoreState's own fields); step only reads them.
 * band_lower and threshold hold n_bands entries, the rest is zero. */
typedef struct wsp_core_consts {
    int64_t k_pulse[WSP_N_WHEELSETS];
    int32_t tick_us;
    uint8_t max_gap_ticks;
    int32_t amin_dt;
    uint8_t reference_rank;
    int32_t cutoff;
    int32_t band_lower[WSP_MAX_BANDS];
    int32_t threshold[WSP_MAX_BANDS];
    uint8_t n_bands;
    uint8_t debug;
    uint16_t safety_ticks;
    int32_t jump_max;
    int32_t zero_speed;
    uint16_t zero_ticks;
    uint16_t norec_ticks;
    int32_t min_advance_us;
    /* Adaptive logic (firmware/adaptive.py), computed by init whatever the mode. */
    uint8_t mode; /* WSP_MODE_PAPER or WSP_MODE_ADAPTIVE */
    int32_t factor_band;
    int32_t band_margin;
    int32_t learned_margin;
    int32_t learn_speed;
    int32_t learn_accel;
    uint16_t learn_settle;
    uint8_t learn_shift;
    uint16_t learned_ticks;
    int32_t amin_dt_ad;
    int32_t amin_dt_mod;
    int32_t full_dec_dt; /* Q16.16 m/s per tick, > 0: the full application's deceleration */
    int32_t rest_dec_dt; /* Q16.16 m/s per tick, >= 0: the unbraked wagon's */
    int32_t target_init;
    int32_t target_min;
    int32_t target_max;
    int32_t target_rise;
    int32_t slide_dv;
    int32_t reacc_dv;
    int32_t back_dv;     /* spin-up against v_est that marks the rail come back, > 0 */
    uint8_t reapply_hold;
    uint8_t reapply_hold_near;
    int32_t reapply_gap; /* Q16 fraction of p_slip */
    uint8_t step_runaway; /* hold ticks after a step within which a runaway is its */
    uint8_t near_max;     /* the most near_hold grows to */
    uint8_t anticipate;  /* release ticks of the others when one runs away from full */
    int32_t bogie_pitch;   /* Q16.16 m between neighbouring bogies' centres, > 0 */
    int32_t follow_margin; /* Q16.16 m a follower travels past the pitch, >= 0 */
    uint16_t tick_ms;    /* the tick period in ms (> 0; a pulse's share of a tick) */
    uint8_t step_pulse;  /* ms of a slow re-application step's fill (0: a whole tick) */
    uint8_t quick_pulse; /* ms of a quick re-application step's fill (0: a whole tick) */
    uint8_t break_pulse; /* ms of the fill that ends a hold at its limit (0: a whole tick) */
    int32_t pulse_above; /* Q16: a step is pulsed only where a tick adds more of the pressure */
    int32_t p_full;      /* Q16 bar gauge */
    int32_t p_seg;       /* Q16 bar, > 0 */
    int32_t p_end;       /* Q16 bar gauge */
    int32_t fill_step[WSP_PRESS_TABLE]; /* Q16 bar per fill tick at k * p_seg */
    int32_t vent_step[WSP_PRESS_TABLE]; /* Q16 bar per release tick at k * p_seg */
} wsp_core_consts_t;

/* The controller instance (CoreState): constants `c`, changing state `v`. */
typedef struct wsp_core_state {
    wsp_core_consts_t c;
    wsp_core_vars_t v;
} wsp_core_state_t;

/* Copy the constants into st and reset it. `consts` must come from the emitter (its
 * values are what a validated calibration gives; they are not checked here). */
void wsp_core_init(wsp_core_state_t *st, const wsp_core_consts_t *consts);

/* Zero the changing state, constants kept: the next step is a first tick.  The
 * diameter factors and their learned/status flags and learn_ticks are kept. */
void wsp_core_reset(wsp_core_state_t *st);

/* Load diameter factors (Q8.24, as saved from st->v.wheel_factor) read from
 * non-volatile memory; call after init.  Returns 0 if all n == 6 lie within 1 +- the
 * calibrated band (they then count as learned), else WSP_FACTORS_REJECTED with every
 * factor 1 (core.load_factors). */
uint32_t wsp_core_load_factors(wsp_core_state_t *st, const int32_t *factors, size_t n);

/* One 100 ms tick: read in, update st, write every field of out. Never fails. */
void wsp_core_step(wsp_core_state_t *st, const wsp_core_inputs_t *in, wsp_core_outputs_t *out);

#ifdef __cplusplus
}
#endif

#endif /* WSP_CORE_H */
