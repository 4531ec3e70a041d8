/* Plausibility and safety timer (firmware/safety.py, line for line). */
#include "wsp_safety.h"

#include "wsp_faults.h"

/* runs[i] + 1, saturating at WSP_RUN_MAX, stored back; returns the new value. */
static uint32_t count_run(uint16_t *runs, int i)
{
    uint32_t r = runs[i];
    if (r < WSP_RUN_MAX) {
        r += 1u;
        runs[i] = (uint16_t)r;
    }
    return r;
}

uint32_t wsp_check_wheel(wsp_core_state_t *st, int j, uint32_t bits, int32_t prev_speed,
                         uint32_t prev_fresh, uint32_t moving)
{
    wsp_core_vars_t *v = &st->v;
    uint32_t faults = 0;
    uint32_t usable = 1;
    int b = j >> 1;
    if (bits & WSP_WHEEL_STALE) {
        v->faulty[j] = 1;
    }
    if (bits & (WSP_WHEEL_INVALID_0 << j)) {
        usable = 0;
    }
    if (usable != 0u && v->fresh[j] != 0 && prev_fresh != 0u) {
        if ((int64_t)prev_speed - v->speed[j] > st->c.jump_max) {
            v->faulty[j] = 1;
            faults |= WSP_WHEEL_JUMP;
        }
    }
    if (usable != 0u && v->ready[j] != 0 && moving != 0u && v->passive[b] == 0) {
        if (v->speed[j] < st->c.zero_speed) {
            if (count_run(v->zero_run, j) > st->c.zero_ticks) {
                if (v->faulty[j] == 0) {
                    faults |= WSP_WHEEL_ZERO;
                }
                v->faulty[j] = 1;
            }
        } else {
            v->zero_run[j] = 0;
        }
    } else if (usable != 0u) {
        v->zero_run[j] = 0;
    }
    if (v->faulty[j] != 0) {
        faults |= WSP_WHEEL_IMPLAUSIBLE | (WSP_WHEEL_FAULTY_0 << j) | (WSP_WHEEL_INVALID_0 << j);
    }
    return faults;
}

/* One wheelset of wsp_check_recovery: count, and judge it faulty past norec_ticks. */
static uint32_t no_recovery(wsp_core_state_t *st, int j, int32_t mine, int32_t partner,
                            int32_t thr)
{
    wsp_core_vars_t *v = &st->v;
    if (mine <= thr || partner > thr / 4) { /* thr > 0: Python's thr >> 2 */
        v->norec_run[j] = 0;
        return 0;
    }
    if (count_run(v->norec_run, j) <= st->c.norec_ticks) {
        return 0;
    }
    v->faulty[j] = 1;
    return WSP_WHEEL_NO_RECOVERY | WSP_WHEEL_IMPLAUSIBLE | (WSP_WHEEL_FAULTY_0 << j) |
           (WSP_WHEEL_INVALID_0 << j);
}

uint32_t wsp_check_recovery(wsp_core_state_t *st, int b, int32_t creep_a, int32_t creep_b,
                            int32_t thr, uint32_t active)
{
    wsp_core_vars_t *v = &st->v;
    int a = 2 * b;
    if (active == 0u || v->out_run[b] == 0 || v->ready[a] == 0 || v->ready[a + 1] == 0 ||
        v->faulty[a] != 0 || v->faulty[a + 1] != 0) {
        v->norec_run[a] = 0;
        v->norec_run[a + 1] = 0;
        return 0;
    }
    return no_recovery(st, a, creep_a, creep_b, thr) |
           no_recovery(st, a + 1, creep_b, creep_a, thr);
}

uint32_t wsp_bogie_guard(wsp_core_state_t *st, int b, uint32_t mode, uint32_t unusable,
                         uint32_t out_of_fill)
{
    wsp_core_vars_t *v = &st->v;
    uint32_t off = 0;
    (void)mode; /* the decision itself does not change the guard (as in Python) */
    if (v->inhibited[b] != 0 || unusable != 0u) {
        off = 1;
    } else if (out_of_fill != 0u) {
        if (count_run(v->out_run, b) > st->c.safety_ticks) {
            v->inhibited[b] = 1;
            off = 1;
        }
    }
    if (off != 0u || out_of_fill == 0u) {
        v->out_run[b] = 0;
    }
    v->passive[b] = (uint8_t)off;
    return off;
}

uint32_t wsp_bogie_faults(const wsp_core_state_t *st, int b)
{
    if (st->v.inhibited[b] != 0) {
        return WSP_SAFETY_TIMER | (WSP_BOGIE_INHIBITED_0 << b);
    }
    return 0;
}

void wsp_standstill_reset(wsp_core_state_t *st)
{
    wsp_core_vars_t *v = &st->v;
    int j;
    int b;
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        v->faulty[j] = 0;
        v->zero_run[j] = 0;
        v->norec_run[j] = 0;
    }
    for (b = 0; b < WSP_N_BOGIES; b++) {
        v->inhibited[b] = 0;
        v->out_run[b] = 0;
        v->passive[b] = 0;
    }
}
