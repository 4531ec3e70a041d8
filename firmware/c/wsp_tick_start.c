/* Start of a tick (firmware/tick_start.py, line for line). */
#include "wsp_tick_start.h"

#include "wsp_estimator.h"
#include "wsp_faults.h"
#include "wsp_fixed.h"
#include "wsp_safety.h"
#include "wsp_slide_logic.h"
#include "wsp_wheel_speed.h"

uint32_t wsp_start_tick(wsp_core_state_t *st, const wsp_core_inputs_t *in,
                        wsp_core_outputs_t *out, uint32_t correct, uint32_t rank2,
                        int32_t amin_dt)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    /* the speeds ranked and reported */
    const int32_t *src = correct != 0u ? v->corr_speed : v->speed;
    uint16_t tick = v->tick;
    uint32_t faults = 0;
    int32_t v_max = -1; /* fastest trusted speed measured this tick */
    int32_t v_2nd = -1; /* second fastest */
    int32_t prev_v = v->v_est;
    uint8_t prev_ready = v->v_est_ready;
    int32_t v_est;
    uint32_t moving;
    int j;

    out->tick = tick;
    v->tick = (uint16_t)(tick + 1u);

    moving = (prev_ready != 0 && prev_v >= c->cutoff) ? 1u : 0u;
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        int32_t prev_speed = v->speed[j];
        uint32_t prev_fresh = v->fresh[j];
        uint32_t trusted;
        int32_t s;
        uint32_t bits = wsp_update_wheel(st, j, in->pulse_count[j], in->edge_time_us[j],
                                         in->sample_time_us[j], in->valid[j]);
        bits |= wsp_check_wheel(st, j, bits, prev_speed, prev_fresh, moving);
        faults |= bits;
        trusted = (bits & (WSP_WHEEL_INVALID_0 << j)) ? 0u : v->fresh[j];
        s = v->speed[j];
        if (correct != 0u) {
            int64_t cs = (int64_t)s * v->wheel_factor[j] / WSP_WHEEL_FACTOR_ONE; /* >= 0 */
            s = cs > WSP_I32_MAX ? WSP_I32_MAX : (int32_t)cs;
            v->wheel_dv[j] = (trusted != 0u && prev_fresh != 0u)
                                 ? (int32_t)((int64_t)s - v->corr_speed[j])
                                 : 0;
            v->corr_speed[j] = s;
        }
        if (trusted != 0u) {
            if (s > v_max) {
                v_2nd = v_max;
                v_max = s;
            } else if (s > v_2nd) {
                v_2nd = s;
            }
        }
    }
    if (rank2 != 0u && v_2nd >= 0) {
        v_max = v_2nd;
    }

    /* Eq (16)-(17). */
    if (v_max >= 0) {
        v_est = wsp_estimate(v_max, prev_v, prev_ready, amin_dt);
        v->v_est = v_est;
        v->v_est_ready = 1;
        if (v_est < c->cutoff) {
            /* Standstill seen on a trusted wheelset: the safety latches clear. */
            wsp_standstill_reset(st);
        }
    } else if (prev_ready != 0) {
        v_est = wsp_extrapolate(prev_v, amin_dt);
        v->v_est = v_est;
        faults |= WSP_NO_VALID_WHEEL;
    } else {
        v_est = 0;
        v->v_est = 0;
    }

    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        out->wheel_speed[j] = src[j];
        out->creep[j] = (v->ready[j] != 0) ? wsp_creep_q16(v_est, src[j]) : 0;
    }
    return faults;
}
