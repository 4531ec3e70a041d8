/*
 * The WSP controller core: init / reset / step (firmware/core.py, line for line; the
 * paper's controller, the NOT_READY start and the safety layer are described there).
 */
#include "wsp_core.h"

#include <string.h>

#include "wsp_estimator.h"
#include "wsp_faults.h"
#include "wsp_fixed.h"
#include "wsp_safety.h"
#include "wsp_slide_logic.h"
#include "wsp_wheel_speed.h"

#define WSP_FAULT_COUNT_MAX 0xFFFFu /* uint16 saturation of vars.fault_count */

void wsp_core_init(wsp_core_state_t *st, const wsp_core_consts_t *consts)
{
    memcpy(&st->c, consts, sizeof st->c);
    wsp_core_reset(st);
}

void wsp_core_reset(wsp_core_state_t *st)
{
    memset(&st->v, 0, sizeof st->v);
}

void wsp_core_step(wsp_core_state_t *st, const wsp_core_inputs_t *in, wsp_core_outputs_t *out)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    uint32_t faults = 0;
    int32_t v_max = -1;
    int32_t v_2nd = -1;
    int32_t v_est;
    uint32_t moving;
    uint32_t unusable = 0; /* bit j: wheelset j unusable or judged faulty this tick */
    uint32_t rising;
    uint16_t tick = v->tick;
    int j;
    int b;

    out->tick = tick;
    v->tick = (uint16_t)(tick + 1u);

    /* Wheel speeds, plausibility, and eq (15): the fastest trusted wheelset measured
     * this tick (v_max) and the second fastest (v_2nd). */
    moving = (v->v_est_ready != 0 && v->v_est >= c->cutoff) ? 1u : 0u;
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        int32_t prev_speed = v->speed[j];
        uint32_t prev_fresh = v->fresh[j];
        uint32_t bits = wsp_update_wheel(st, j, in->pulse_count[j], in->edge_time_us[j],
                                         in->sample_time_us[j], in->valid[j]);
        bits |= wsp_check_wheel(st, j, bits, prev_speed, prev_fresh, moving);
        faults |= bits;
        if (bits & (WSP_WHEEL_INVALID_0 << j)) {
            unusable |= 1u << j;
        } else if (v->fresh[j] != 0) {
            int32_t s = v->speed[j];
            if (s > v_max) {
                v_2nd = v_max;
                v_max = s;
            } else if (s > v_2nd) {
                v_2nd = s;
            }
        }
    }
    if (c->reference_rank == 2 && v_2nd >= 0) {
        v_max = v_2nd;
    }

    /* Eq (16)-(17). */
    if (v_max >= 0) {
        v_est = wsp_estimate(v_max, v->v_est, v->v_est_ready, c->amin_dt);
        v->v_est = v_est;
        v->v_est_ready = 1;
    } else if (v->v_est_ready != 0) {
        v_est = wsp_extrapolate(v->v_est, c->amin_dt);
        v->v_est = v_est;
        faults |= WSP_NO_VALID_WHEEL;
    } else {
        v_est = 0;
    }

    if (v_max >= 0 && v_est < c->cutoff) {
        /* Standstill seen on a trusted wheelset: the safety latches clear. */
        wsp_standstill_reset(st);
    }

    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        out->wheel_speed[j] = v->speed[j];
        out->creep[j] = (v->ready[j] != 0) ? wsp_creep_q16(v_est, v->speed[j]) : 0;
    }

    if (v->v_est_ready == 0) {
        faults |= WSP_NOT_READY;
        for (b = 0; b < WSP_N_BOGIES; b++) {
            out->bogie_state[b] = (uint8_t)WSP_BOGIE_FILL;
            out->no_cmd[b] = 0;
            out->nc_cmd[b] = 0;
        }
    } else {
        int32_t thr = wsp_threshold_q16(c->band_lower, c->threshold, c->n_bands, v_est);
        uint32_t active = (v_est < c->cutoff) ? 0u : 1u;
        for (b = 0; b < WSP_N_BOGIES; b++) {
            int a = 2 * b;
            uint32_t found =
                wsp_check_recovery(st, b, out->creep[a], out->creep[a + 1], thr, active);
            uint32_t mode;
            uint32_t bad;
            faults |= found;
            unusable |= (found & WSP_WHEEL_FAULTY_MASK) >> WSP_WHEEL_FAULTY_SHIFT;
            mode = wsp_bogie_decision(out->creep[a], v->ready[a], out->creep[a + 1],
                                      v->ready[a + 1], thr, active);
            bad = (unusable & (3u << a)) ? 1u : 0u;
            if (active != 0u &&
                wsp_bogie_guard(st, b, mode, bad, mode >= WSP_BOGIE_HOLD ? 1u : 0u) != 0u) {
                mode = WSP_BOGIE_OFF;
            }
            faults |= wsp_bogie_faults(st, b);
            out->bogie_state[b] = (uint8_t)mode;
            out->no_cmd[b] = (mode >= WSP_BOGIE_HOLD) ? 1u : 0u;
            out->nc_cmd[b] = (mode == WSP_BOGIE_RELEASE) ? 1u : 0u;
        }
    }

    /* v_est is an int32 already; Python's debug width checks of v_est and amin_dt are
     * identities here, so width_violations and WIDTH_VIOLATION stay 0, as in Python. */
    out->v_est = v_est;
    out->faults = faults;
    rising = faults & ~v->prev_faults;
    v->prev_faults = faults;
    if (rising != 0u) {
        int k;
        for (k = 0; k < WSP_N_FAULT_BITS; k++) {
            if ((rising & (1u << k)) != 0u && v->fault_count[k] < WSP_FAULT_COUNT_MAX) {
                v->fault_count[k] = (uint16_t)(v->fault_count[k] + 1u);
            }
        }
    }
}
