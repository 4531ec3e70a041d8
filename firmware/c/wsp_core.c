/*
 * The WSP controller core: init / reset / step (firmware/core.py, line for line; the
 * paper's controller, the NOT_READY start and the safety layer are described there).
 */
#include "wsp_core.h"

#include <string.h>

#include "wsp_adaptive.h"
#include "wsp_faults.h"
#include "wsp_fixed.h"
#include "wsp_safety.h"
#include "wsp_slide_logic.h"
#include "wsp_tick_end.h"
#include "wsp_tick_start.h"

void wsp_core_init(wsp_core_state_t *st, const wsp_core_consts_t *consts)
{
    int j;
    memcpy(&st->c, consts, sizeof st->c);
    /* The adaptive logic's factors of 1 (core._init_adaptive). */
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        st->v.wheel_factor[j] = WSP_WHEEL_FACTOR_ONE;
    }
    st->v.factors_learned = 0;
    st->v.factor_status = 0;
    st->v.learn_ticks = 0;
    wsp_core_reset(st);
}

void wsp_core_reset(wsp_core_state_t *st)
{
    wsp_core_vars_t *v = &st->v;
    int32_t factor[WSP_N_WHEELSETS];
    uint8_t learned = v->factors_learned;
    uint8_t status = v->factor_status;
    uint16_t learn_ticks = v->learn_ticks;
    int b;
    memcpy(factor, v->wheel_factor, sizeof factor);
    memset(v, 0, sizeof *v);
    memcpy(v->wheel_factor, factor, sizeof factor);
    v->factors_learned = learned;
    v->factor_status = status;
    v->learn_ticks = learn_ticks;
    v->probe_bogie = (uint8_t)WSP_AD_PROBE_UNDECIDED;
    for (b = 0; b < WSP_N_BOGIES; b++) {
        v->target[b] = st->c.target_init;
    }
}

uint32_t wsp_core_load_factors(wsp_core_state_t *st, const int32_t *factors, size_t n)
{
    wsp_core_vars_t *v = &st->v;
    uint8_t ok = 1;
    int j;
    if (factors == NULL || n != (size_t)WSP_N_WHEELSETS) {
        ok = 0;
    } else {
        int64_t lo = (int64_t)WSP_WHEEL_FACTOR_ONE - st->c.factor_band;
        int64_t hi = (int64_t)WSP_WHEEL_FACTOR_ONE + st->c.factor_band;
        for (j = 0; j < WSP_N_WHEELSETS; j++) {
            if (factors[j] < lo || factors[j] > hi) {
                ok = 0;
            }
        }
    }
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        v->wheel_factor[j] = ok != 0 ? factors[j] : WSP_WHEEL_FACTOR_ONE;
    }
    v->factors_learned = ok;
    v->factor_status = (uint8_t)(1u - ok);
    v->learn_ticks = 0;
    return ok != 0 ? 0u : WSP_FACTORS_REJECTED;
}

void wsp_core_step(wsp_core_state_t *st, const wsp_core_inputs_t *in, wsp_core_outputs_t *out)
{
    wsp_core_vars_t *v = &st->v;
    const wsp_core_consts_t *c = &st->c;
    uint32_t faults;
    int32_t v_est;
    uint32_t unusable; /* bit j: wheelset j unusable or judged faulty this tick */
    int b;

    if (c->mode == WSP_MODE_ADAPTIVE) {
        wsp_step_adaptive(st, in, out);
        return;
    }
    faults = wsp_start_tick(st, in, out, 0u, c->reference_rank == 2 ? 1u : 0u, c->amin_dt);
    v_est = v->v_est;
    unusable = (faults & WSP_WHEEL_INVALID_MASK) >> WSP_WHEEL_INVALID_SHIFT;

    if (v->v_est_ready == 0) {
        faults |= WSP_NOT_READY;
        for (b = 0; b < WSP_N_BOGIES; b++) {
            out->bogie_state[b] = (uint8_t)WSP_BOGIE_FILL;
            out->no_cmd[b] = 0;
            out->nc_cmd[b] = 0;
            out->pulse_ms[b] = 0;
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
            out->pulse_ms[b] = 0; /* the paper's commands last the whole tick */
        }
    }

    wsp_finish(st, out, faults, v_est);
}
