/* The adaptive logic (firmware/adaptive.py, line for line). */
#include "wsp_adaptive.h"

#include "wsp_faults.h"
#include "wsp_fixed.h"
#include "wsp_safety.h"
#include "wsp_slide_logic.h"
#include "wsp_tick_end.h"
#include "wsp_tick_start.h"

static uint32_t wsp_near_spacing(const wsp_core_state_t *st, int b);

/* 1 if bogie b is at the full application and not modulating (adaptive.at_full_application). */
static uint32_t wsp_at_full(const wsp_core_state_t *st, int b)
{
    return (st->v.mod_active[b] == 0 && st->v.p_est[b] >= st->c.p_end) ? 1u : 0u;
}

/* 1 if a release of bogie b now is a runaway: it has filled since its last release, or
 * does not modulate; 0 for a further pulse of the same release
 * (adaptive.release_is_runaway). */
static uint32_t wsp_release_is_runaway(const wsp_core_state_t *st, int b)
{
    return (st->v.filled[b] != 0 || st->v.mod_active[b] == 0) ? 1u : 0u;
}

/* 1 if bogie b modulates and each of its wheelsets unusable this tick (bit j of
 * unusable) is only missing: not faulty, its last speed still held (adaptive.awaited). */
static uint32_t wsp_awaited(const wsp_core_state_t *st, int b, uint32_t unusable)
{
    const wsp_core_vars_t *v = &st->v;
    int j;
    if (v->mod_active[b] == 0) {
        return 0;
    }
    for (j = 2 * b; j < 2 * b + 2; j++) {
        if (((unusable >> j) & 1u) != 0u && (v->faulty[j] != 0 || v->ready[j] == 0)) {
            return 0;
        }
    }
    return 1;
}

int32_t wsp_decel_bound(const wsp_core_state_t *st)
{
    const wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    int32_t amin = c->amin_dt_ad;
    uint32_t n_mod = 0;  /* bogies modulating */
    uint32_t n_full = 0; /* bogies at the full application, not modulating */
    int b;
    for (b = 0; b < WSP_N_BOGIES; b++) {
        n_mod += v->mod_active[b] != 0 ? 1u : 0u;
        n_full += wsp_at_full(st, b);
    }
    if (n_mod != 0u && n_full < WSP_AD_FULL_BOUND_BOGIES) {
        amin = c->amin_dt_mod; /* modulating: the rail is low, so is the deceleration */
        if ((uint32_t)v->clean_run >= (uint32_t)c->safety_ticks) {
            /* no faster than the brakes' pressure can decelerate the wagon (no reading
             * missed for a safety timer: a lossy bus loses commands too) */
            int32_t brake = wsp_pressure_bound(st);
            if (-brake > amin) {
                amin = -brake;
            }
        }
    }
    return amin;
}

int32_t wsp_pressure_bound(const wsp_core_state_t *st)
{
    int64_t total = 0; /* three Q16 pressures of at most p_full */
    int b;
    for (b = 0; b < WSP_N_BOGIES; b++) {
        total += st->v.p_est[b];
    }
    /* both >= 0, p_full > 0: the C division truncates as Python's floor does */
    return (int32_t)(st->c.rest_dec_dt +
                     (int64_t)st->c.full_dec_dt * total / ((int64_t)WSP_N_BOGIES * st->c.p_full));
}

void wsp_step_adaptive(wsp_core_state_t *st, const wsp_core_inputs_t *in,
                       wsp_core_outputs_t *out)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    uint32_t faults;
    uint32_t n_fresh = 0; /* wheelsets measured and trusted this tick */
    uint32_t unusable;    /* bit j: wheelset j unusable or judged faulty this tick */
    int32_t prev_v = v->v_est;
    uint8_t prev_ready = v->v_est_ready;
    int32_t v_est;
    int32_t dv_est = 0;           /* Q16.16 per tick */
    int32_t amin;      /* Q16.16 per tick, this tick's deceleration bound */
    uint8_t clean = 1; /* every reading arrived this tick */
    uint32_t probed;     /* the bogie under the power-up probe, or WSP_N_BOGIES */
    int j;
    int b;

    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        if (in->valid[j] != 1u) {
            clean = 0;
        }
    }
    if (clean == 0) {
        v->clean_run = 0;
    } else if (v->clean_run < WSP_AD_STEP_MAX) {
        v->clean_run = (uint8_t)(v->clean_run + 1u);
    }
    amin = wsp_decel_bound(st);
    /* Corrected speeds; v_max the second fastest until the factors are learned. */
    faults = wsp_start_tick(st, in, out, 1u, v->factors_learned == 0 ? 1u : 0u, amin);
    v_est = v->v_est;
    unusable = (faults & WSP_WHEEL_INVALID_MASK) >> WSP_WHEEL_INVALID_SHIFT;
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        if (v->fresh[j] != 0 && (unusable & (1u << j)) == 0u) {
            n_fresh++;
        }
    }
    if (prev_ready != 0 && v->v_est_ready != 0) {
        dv_est = (int32_t)((int64_t)v_est - prev_v);
    }
    /* accel_f = 8 x (first-order filtered dv_est), time constant 8 ticks. */
    v->accel_f = (int32_t)((int64_t)v->accel_f + dv_est -
                           v->accel_f / (1 << WSP_ACCEL_FILTER_SHIFT));

    faults |= wsp_learn(st, v_est, n_fresh, unusable);
    if (v->factors_learned == 0) {
        faults |= WSP_FACTORS_UNLEARNED;
        if (v->factor_status != 0) {
            faults |= WSP_FACTORS_REJECTED;
        }
    }

    probed = wsp_probe_turn(st);
    if (v->v_est_ready == 0) {
        faults |= WSP_NOT_READY;
        for (b = 0; b < WSP_N_BOGIES; b++) {
            uint32_t mode = (b == (int)probed) ? WSP_BOGIE_RELEASE : WSP_BOGIE_FILL;
            out->bogie_state[b] = (uint8_t)mode;
            out->no_cmd[b] = (mode == WSP_BOGIE_RELEASE) ? 1u : 0u;
            out->nc_cmd[b] = out->no_cmd[b];
            out->pulse_ms[b] = 0;
            v->pulse[b] = 0;
            v->prev_mode[b] = (uint8_t)mode;
            wsp_track_pressure(st, b, mode);
        }
    } else {
        uint32_t active = (v_est < c->cutoff) ? 0u : 1u;
        int32_t margin = c->band_margin;
        int32_t hold_limit = (int32_t)c->safety_ticks - 1; /* a break before the safety timer */
        if (v->factors_learned != 0 || v->learn_ticks >= WSP_AD_TRUST_TICKS) {
            margin = c->learned_margin;
        }
        if (v->clean_run < c->safety_ticks) {
            if ((uint32_t)v->clean_run != (uint32_t)v->tick) {
                /* A reading missing within the safety timer: the bus may lose this
                 * break and the next too, and the one after still comes in time. */
                hold_limit = (int32_t)(c->safety_ticks / 3u) - 1;
            } else {
                /* Within the timer of power-up, no reading missed yet: room for one
                 * lost break. */
                hold_limit = (int32_t)(c->safety_ticks >> 1) - 1;
            }
        }
        for (b = 0; b < WSP_N_BOGIES; b++) {
            int a = 2 * b;
            int32_t lim = wsp_sat32((int64_t)v->target[b] + margin);
            uint32_t found;
            uint32_t mode;
            uint32_t runaway;
            uint32_t bad;
            v->pulse[b] = 0;
            found = wsp_check_recovery(
                st, b, wsp_recovery_creep(st, a, out->creep[a], dv_est, lim),
                wsp_recovery_creep(st, a + 1, out->creep[a + 1], dv_est, lim), lim, active);
            faults |= found;
            unusable |= (found & WSP_WHEEL_FAULTY_MASK) >> WSP_WHEEL_FAULTY_SHIFT;
            bad = (unusable & (3u << a)) ? 1u : 0u;
            if (bad != 0u && active != 0u && wsp_awaited(st, b, unusable) != 0u) {
                /* A reading missing while the bogie modulates: hold until it is back. */
                bad = 0;
                mode = WSP_BOGIE_HOLD;
                if (v->step_count[b] < WSP_AD_STEP_MAX) {
                    v->step_count[b] = (uint8_t)(v->step_count[b] + 1u);
                }
            } else if (b == (int)probed) {
                mode = WSP_BOGIE_RELEASE;
                v->mod_active[b] = 0;
                v->prevent[b] = 0;
            } else {
                runaway = wsp_release_is_runaway(st, b); /* before modulate changes it */
                mode = wsp_anticipate(
                    st, b, wsp_modulate(st, b, out->creep, dv_est, lim, active), runaway);
            }
            if (mode == WSP_BOGIE_HOLD && (int32_t)v->out_run[b] >= hold_limit) {
                /* A hold that reached its limit ends in one fill step. */
                mode = WSP_BOGIE_FILL;
                v->step_count[b] = 0;
                v->pulse[b] = c->break_pulse;
            }
            if (active != 0u &&
                wsp_bogie_guard(st, b, mode, bad, mode >= WSP_BOGIE_HOLD ? 1u : 0u) != 0u) {
                mode = WSP_BOGIE_OFF;
                v->mod_active[b] = 0;
            }
            faults |= wsp_bogie_faults(st, b);
            if (mode != WSP_BOGIE_FILL) {
                v->pulse[b] = 0;
            }
            out->bogie_state[b] = (uint8_t)mode;
            out->no_cmd[b] = (mode >= WSP_BOGIE_HOLD) ? 1u : 0u;
            out->nc_cmd[b] = (mode == WSP_BOGIE_RELEASE) ? 1u : 0u;
            out->pulse_ms[b] = v->pulse[b];
            v->prev_mode[b] = (uint8_t)mode;
            wsp_track_pressure(st, b, mode);
        }
    }

    if (probed < (uint32_t)WSP_N_BOGIES) {
        wsp_probe_advance(st, (int)probed);
    }
    wsp_finish(st, out, faults, v_est);
}

uint32_t wsp_probe_turn(wsp_core_state_t *st)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    uint32_t b = v->probe_bogie;
    int j;
    if (b != WSP_AD_PROBE_UNDECIDED) {
        return b;
    }
    if (v->v_est_ready == 0) {
        for (j = 0; j < WSP_N_WHEELSETS; j++) {
            if (v->ready[j] == 0 || v->speed[j] >= c->cutoff) {
                return WSP_N_BOGIES; /* not yet: a wheelset has no bound below the cut-off */
            }
        }
    } else if (v->v_est >= c->cutoff) {
        int32_t lo = WSP_I32_MAX;
        int32_t hi = 0;
        uint32_t n = 0;       /* wheelsets measured and trusted */
        uint32_t stalled = 0; /* read without a new edge: standing, or locked */
        for (j = 0; j < WSP_N_WHEELSETS; j++) {
            int32_t s = v->speed[j];
            if (v->fresh[j] != 0) {
                if (v->faulty[j] == 0) {
                    n++;
                    if (s < lo) {
                        lo = s;
                    }
                    if (s > hi) {
                        hi = s;
                    }
                }
            } else if (v->ready[j] != 0) {
                stalled++;
            }
        }
        /* A wheelset not read yet is no evidence either way.  Two wheelsets at the
         * band's opposite edges read 2 x band apart. */
        if (stalled == 0u && n >= 2u &&
            ((int64_t)hi - lo) * WSP_WHEEL_FACTOR_ONE <= 2 * (int64_t)c->factor_band * hi) {
            v->probe_bogie = WSP_N_BOGIES;
            return WSP_N_BOGIES;
        }
    }
    for (b = 0; b < (uint32_t)WSP_N_BOGIES; b++) {
        if (v->ready[2 * b] != 0 && v->ready[2 * b + 1] != 0) {
            v->probe_bogie = (uint8_t)b;
            v->probe_run = 0;
            v->p_est[b] = c->p_full;
            return b;
        }
    }
    v->probe_bogie = WSP_N_BOGIES;
    return WSP_N_BOGIES;
}

void wsp_probe_advance(wsp_core_state_t *st, int b)
{
    wsp_core_vars_t *v = &st->v;
    if (v->probe_run == 0) {
        if (v->p_est[b] <= (st->c.p_seg >> 1)) {
            v->probe_run = 1;
        }
        return;
    }
    v->probe_run = (uint8_t)(v->probe_run + 1u);
    if (v->probe_run > WSP_AD_PROBE_SPIN_TICKS) {
        v->probe_bogie = WSP_N_BOGIES;
    }
}

uint32_t wsp_learn(wsp_core_state_t *st, int32_t v_est, uint32_t n_fresh, uint32_t unusable)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    uint32_t quiet = 1;
    uint32_t faults = 0;
    int64_t total = 0;
    int64_t mean;
    int64_t lo;
    int64_t hi;
    int64_t gain;
    int64_t n;
    int j;
    int b;
    if (n_fresh != (uint32_t)WSP_N_WHEELSETS || unusable != 0u || v->v_est_ready == 0) {
        quiet = 0;
    } else if (v_est < c->learn_speed) {
        quiet = 0;
    } else if (v->accel_f > c->learn_accel || (int64_t)v->accel_f < -(int64_t)c->learn_accel) {
        quiet = 0;
    } else {
        for (b = 0; b < WSP_N_BOGIES; b++) {
            if (v->prev_mode[b] != WSP_BOGIE_FILL || v->mod_active[b] != 0) {
                quiet = 0;
            }
        }
    }
    if (quiet == 0u) {
        v->learn_run = 0;
        return 0;
    }
    if (v->learn_run < WSP_AD_RUN_MAX) {
        v->learn_run = (uint16_t)(v->learn_run + 1u);
    }
    if (v->learn_run <= c->learn_settle) {
        return 0;
    }
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        total += v->speed[j];
    }
    mean = total / WSP_N_WHEELSETS; /* >= 0 */
    lo = (int64_t)WSP_WHEEL_FACTOR_ONE - c->factor_band;
    hi = (int64_t)WSP_WHEEL_FACTOR_ONE + c->factor_band;
    gain = (int64_t)1 << c->learn_shift; /* 1..4096 */
    n = v->learn_ticks;                  /* updates so far (0 after init or load_factors) */
    if (v->factors_learned != 0) {
        n = gain; /* loaded or learned: the slow gain only */
    }
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        int32_t s = v->speed[j];
        if (s > 0) {
            int64_t t = mean * WSP_WHEEL_FACTOR_ONE / s; /* < 2**55, both >= 0 */
            int32_t f = v->wheel_factor[j];
            if (t < lo) {
                t = lo;
                faults = WSP_FACTOR_OUT_OF_BAND;
            } else if (t > hi) {
                t = hi;
                faults = WSP_FACTOR_OUT_OF_BAND;
            }
            /* C's / truncates toward zero, as fixed.div_trunc */
            if (n < gain) {
                v->wheel_factor[j] = (int32_t)(f + (t - f) / (n + 1)); /* running mean */
            } else {
                v->wheel_factor[j] = (int32_t)(f + (t - f) / gain);
            }
        }
    }
    if (v->learn_ticks < WSP_AD_RUN_MAX) {
        v->learn_ticks = (uint16_t)(v->learn_ticks + 1u);
    }
    if (v->learn_ticks >= c->learned_ticks) {
        v->factors_learned = 1;
        v->factor_status = 0;
    }
    /* Bumpless: the corrected speeds and v_est move to the new factors now, so that the
     * next tick's speed changes are the wheels' own, not the factors'. */
    {
        int32_t v_max = -1;
        int32_t v_2nd = -1;
        for (j = 0; j < WSP_N_WHEELSETS; j++) {
            int64_t cs = (int64_t)v->speed[j] * v->wheel_factor[j] / WSP_WHEEL_FACTOR_ONE;
            int32_t cc = cs > WSP_I32_MAX ? WSP_I32_MAX : (int32_t)cs;
            v->corr_speed[j] = cc;
            if (cc > v_max) {
                v_2nd = v_max;
                v_max = cc;
            } else if (cc > v_2nd) {
                v_2nd = cc;
            }
        }
        v->v_est = v->factors_learned != 0 ? v_max : v_2nd;
    }
    return faults;
}

uint32_t wsp_modulate(wsp_core_state_t *st, int b, const int32_t *creep, int32_t dv_est,
                      int32_t lim, uint32_t active)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    int64_t exc = -WSP_AD_FAR; /* largest creep - lim of the bogie's wheelsets */
    int32_t cmax = 0;
    int64_t rel_min = 0;      /* lowest wheel dv - v_est dv (0: none measured) */
    uint32_t over = 0;        /* wheelsets over the limit or running away, not recovering */
    uint32_t recovering = 0;  /* wheelsets re-accelerating faster than reacc_dv */
    uint32_t sliding = 0;     /* wheelsets running away (deceleration rule) */
    uint32_t rising = 0;      /* wheelsets re-accelerating with their own speed rising */
    uint32_t spinning = 0;    /* of those, wheelsets spinning up faster than back_dv */
    uint32_t easing = 0;      /* wheelsets over the limit decelerating less than v_est */
    uint32_t prev;
    uint32_t mode;
    uint32_t hold;
    uint32_t quick;
    uint32_t room;
    int32_t low;
    int32_t p;
    int32_t rise;
    int32_t tick_rise;
    int64_t slip;
    int64_t aim;
    int32_t gate; /* the creep a runaway must also show (adaptive.modulate) */
    int j;
    if (active == 0u) {
        v->mod_active[b] = 0;
        v->follow[b] = 0;
        return WSP_BOGIE_OFF;
    }
    if (v->follow[b] > 0) {
        /* The distance of this tick (v_est Q16.16 m/s x tick_ms). */
        int64_t f = (int64_t)v->follow[b] - (int64_t)v->v_est * c->tick_ms / 1000;
        v->follow[b] = f > 0 ? (int32_t)f : 0;
    }
    gate = wsp_floor_shr(c->target_min, v->mod_active[b] != 0 ? 1u : 2u);
    for (j = 2 * b; j < 2 * b + 2; j++) {
        if (v->ready[j] != 0) {
            int32_t cj = creep[j];
            int64_t e = (int64_t)cj - lim;
            int64_t r = 0;
            uint32_t slide_j;
            if (e > exc) {
                exc = e;
            }
            if (cj > cmax) {
                cmax = cj;
            }
            if (v->fresh[j] != 0) {
                r = (int64_t)v->wheel_dv[j] - dv_est;
                if (r < rel_min) {
                    rel_min = r;
                }
            }
            slide_j = 0;
            if (r < -(int64_t)c->slide_dv && cj > gate) {
                slide_j = 1;
            }
            sliding += slide_j;
            if (r > c->reacc_dv && v->wheel_dv[j] > 0) {
                rising += 1u;
                if (r > c->back_dv) {
                    spinning += 1u;
                }
            }
            if (r > c->reacc_dv && (v->wheel_dv[j] > 0 || cj <= WSP_AD_DEEP_SLIDE)) {
                recovering += 1u;
            } else if (e > 0 || slide_j != 0u) {
                over += 1u;
                if (r > 0 && slide_j == 0u) {
                    easing += 1u;
                }
            }
        }
    }
    prev = v->prev_mode[b];
    p = v->p_est[b];
    if (prev == WSP_BOGIE_RELEASE) {
        v->since_release[b] = 0;
    } else if (v->since_release[b] < WSP_AD_STEP_MAX) {
        v->since_release[b] = (uint8_t)(v->since_release[b] + 1u);
    }
    if (spinning != 0u && v->rising[b] == 0 && sliding == 0u && v->mod_active[b] != 0 &&
        v->since_release[b] > c->reapply_hold) {
        /* A wheel starts to spin up, and fast, long after the last release could act:
         * the rail under it came back. */
        v->rail_back[b] = 1;
    }
    v->rising[b] = rising != 0u ? 1u : 0u;
    if (exc > 0 || sliding != 0u) {
        if (over == 0u) {
            mode = WSP_BOGIE_HOLD; /* every wheelset over the limit is coming back */
        } else if (exc <= lim && v->filled[b] == 0 &&
                   (v->step_count[b] < c->reapply_hold || easing == over)) {
            /* A one-tick pulse, then watch it act as long as a step takes to, and on
             * while it turns every wheel over the limit. */
            mode = WSP_BOGIE_HOLD;
            if (v->step_count[b] < WSP_AD_STEP_MAX) {
                v->step_count[b] = (uint8_t)(v->step_count[b] + 1u);
            }
        } else {
            mode = WSP_BOGIE_RELEASE;
        }
        if (sliding != 0u && exc <= 0 && prev != WSP_BOGIE_RELEASE) {
            /* A runaway below the limit: the peak is at or below this creep. */
            int32_t t = v->target[b];
            if (cmax < t) {
                t = cmax;
            }
            if (t < c->target_min) {
                t = c->target_min;
            }
            v->target[b] = t;
        }
        if (mode == WSP_BOGIE_RELEASE) {
            v->rail_back[b] = 0;
            v->follow[b] = 0; /* its own wheels on that rail decide from now */
            /* The first release since a fill: the wheel could not take this pressure. */
            if (wsp_release_is_runaway(st, b) != 0u) {
                v->p_slip[b] = p;
                v->near_hold[b] = (uint8_t)wsp_near_spacing(st, b);
            }
            v->mod_active[b] = 1;
            v->step_count[b] = 0;
            v->hold_len[b] = v->near_hold[b];
        }
        return mode;
    }
    if (v->mod_active[b] == 0) {
        return WSP_BOGIE_FILL;
    }
    if (p >= c->p_end) {
        v->mod_active[b] = 0; /* back at the full application: modulation is over */
        v->rail_back[b] = 0;
        v->follow[b] = 0;
        return WSP_BOGIE_FILL;
    }
    if (recovering != 0u) {
        return WSP_BOGIE_HOLD;
    }
    if (exc > -(int64_t)wsp_floor_shr(lim, 2) &&
        rel_min >= -(int64_t)wsp_floor_shr(c->slide_dv, 1)) {
        /* Stable within a quarter of the limit: the peak is higher; climb. */
        int64_t t = (int64_t)v->target[b] + c->target_rise;
        if (t > c->target_max) {
            t = c->target_max;
        }
        v->target[b] = (int32_t)t;
    }
    /* Quick steps back to just below the pressure of the last runaway, then slow ones,
     * each spaced less than the one before while none causes a runaway. */
    slip = v->p_slip[b];
    aim = slip - slip * c->reapply_gap / WSP_Q16_ONE; /* both >= 0 */
    tick_rise = wsp_press_step(c->fill_step, b, p, c->p_seg);
    rise = wsp_pulse_share(st, tick_rise, wsp_step_pulse(st, p, tick_rise, c->quick_pulse));
    quick = ((int64_t)p + rise <= aim || v->rail_back[b] != 0) ? 1u : 0u;
    hold = quick != 0u ? c->reapply_hold : v->hold_len[b];
    /* The lowest creep of the wagon's wheelsets (>= 0): what they all show is v_est's
     * error (v_est follows wheels that all creep), not this bogie's pressure. */
    low = WSP_AD_FAR;
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        if (v->ready[j] != 0 && creep[j] < low) {
            low = creep[j];
        }
    }
    if (low < 0 || low == WSP_AD_FAR) {
        low = 0;
    }
    room = (quick != 0u || (int64_t)cmax - low < wsp_floor_shr(v->target[b], 1)) ? 1u : 0u;
    if (v->step_count[b] >= hold && room != 0u && v->follow[b] == 0) {
        v->step_count[b] = 0;
        uint32_t pulse = quick != 0u ? c->quick_pulse : c->step_pulse;
        v->pulse[b] = (uint8_t)wsp_step_pulse(st, p, tick_rise, pulse);
        if (quick == 0u) {
            uint32_t h = (uint32_t)v->hold_len[b] >> 1;
            if (h < c->reapply_hold) {
                h = c->reapply_hold;
            }
            v->hold_len[b] = (uint8_t)h;
        }
        return WSP_BOGIE_FILL;
    }
    if (v->step_count[b] < WSP_AD_STEP_MAX) {
        v->step_count[b] = (uint8_t)(v->step_count[b] + 1u);
    }
    return WSP_BOGIE_HOLD;
}

/* Hold ticks before bogie b's first slow step after this tick's runaway
 * (adaptive.near_spacing). */
static uint32_t wsp_near_spacing(const wsp_core_state_t *st, int b)
{
    const wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    uint32_t n;
    if (v->mod_active[b] == 0 || v->step_count[b] > c->step_runaway) {
        return c->reapply_hold_near;
    }
    if (v->clean_run < c->safety_ticks) {
        return c->reapply_hold_near; /* a bus that loses readings loses commands too */
    }
    n = v->near_hold[b]; /* 0 before the bogie's first runaway (an anticipated release) */
    if (n < c->reapply_hold_near) {
        n = c->reapply_hold_near;
    }
    n += n;
    if (n > c->near_max) {
        n = c->near_max;
    }
    return n;
}

uint32_t wsp_anticipate(wsp_core_state_t *st, int b, uint32_t mode, uint32_t runaway)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    int32_t p;
    int k;
    if (mode == WSP_BOGIE_RELEASE) {
        v->prevent[b] = 0;
        if (runaway != 0u) {
            for (k = 0; k < WSP_N_BOGIES; k++) {
                if (k != b && wsp_at_full(st, k) != 0u) {
                    v->prevent[k] = c->anticipate;
                    if (c->anticipate != 0u) {
                        int32_t d = k > b ? k - b : b - k; /* bogie pitches to the spot */
                        v->follow[k] = c->bogie_pitch * d + c->follow_margin;
                    }
                }
            }
        }
        return mode;
    }
    if (v->prevent[b] == 0 || mode == WSP_BOGIE_OFF) {
        return mode;
    }
    v->prevent[b] = (uint8_t)(v->prevent[b] - 1u);
    v->rail_back[b] = 0;
    p = v->p_est[b];
    /* Re-apply around the pressure this release leaves, as after a runaway from it. */
    v->p_slip[b] = p - wsp_press_step(c->vent_step, b, p, c->p_seg);
    v->mod_active[b] = 1;
    v->step_count[b] = 0;
    v->hold_len[b] = c->reapply_hold_near;
    return WSP_BOGIE_RELEASE;
}

int32_t wsp_recovery_creep(const wsp_core_state_t *st, int j, int32_t c, int32_t dv_est,
                           int32_t lim)
{
    if (c > lim && st->v.fresh[j] != 0 &&
        (int64_t)st->v.wheel_dv[j] - dv_est > st->c.reacc_dv) {
        return lim;
    }
    return c;
}

int32_t wsp_press_step(const int32_t *table, int b, int32_t p, int32_t seg)
{
    int32_t k;
    int i;
    int32_t lo;
    if (p < 0) {
        p = 0;
    }
    k = p / seg; /* both >= 0 */
    if (k >= WSP_PRESS_SEGS) {
        return table[b * WSP_PRESS_POINTS + WSP_PRESS_SEGS];
    }
    i = b * WSP_PRESS_POINTS + (int)k;
    lo = table[i];
    /* C's / truncates toward zero, as fixed.div_trunc */
    return (int32_t)(lo + ((int64_t)table[i + 1] - lo) * ((int64_t)p - (int64_t)k * seg) / seg);
}

uint32_t wsp_step_pulse(const wsp_core_state_t *st, int32_t p, int32_t tick_rise, uint32_t pulse)
{
    /* both >= 0 */
    if (pulse == 0u || (int64_t)tick_rise * WSP_Q16_ONE <= (int64_t)p * st->c.pulse_above) {
        return 0u;
    }
    return pulse;
}

int32_t wsp_pulse_share(const wsp_core_state_t *st, int32_t step, uint32_t pulse)
{
    if (pulse == 0u || pulse >= st->c.tick_ms) {
        return step;
    }
    /* both >= 0, so C's / is Python's // here */
    return (int32_t)((int64_t)step * pulse / st->c.tick_ms);
}

void wsp_track_pressure(wsp_core_state_t *st, int b, uint32_t mode)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    int64_t p = v->p_est[b];
    if (mode == WSP_BOGIE_RELEASE) {
        p -= wsp_pulse_share(st, wsp_press_step(c->vent_step, b, (int32_t)p, c->p_seg),
                             v->pulse[b]);
        if (p < 0) {
            p = 0;
        }
        v->filled[b] = 0;
    } else if (mode != WSP_BOGIE_HOLD) {
        p += wsp_pulse_share(st, wsp_press_step(c->fill_step, b, (int32_t)p, c->p_seg),
                             v->pulse[b]);
        if (p > c->p_full) {
            p = c->p_full;
        }
        v->filled[b] = 1;
    }
    v->p_est[b] = (int32_t)p;
}
