/* Wheelset peripheral speed (firmware/wheel_speed.py, line for line). */
#include "wsp_wheel_speed.h"

#include "wsp_faults.h"
#include "wsp_fixed.h"

uint32_t wsp_drop_reading(wsp_core_state_t *st, int j)
{
    wsp_core_vars_t *v = &st->v;
    uint32_t a = v->age[j];
    if (a < WSP_AGE_MAX) {
        a += 1u;
        v->age[j] = (uint8_t)a;
    }
    v->fresh[j] = 0;
    if (a > st->c.max_gap_ticks) {
        v->seeded[j] = 0;
        v->ready[j] = 0;
        v->speed[j] = 0;
    }
    return WSP_INPUT_INVALID | (WSP_WHEEL_INVALID_0 << j);
}

/*
 * Widths: dc < 2**12 and k_pulse < 4.2e11 (calibration limits), so dc * k < 1.8e15 fits
 * int64; dt, since and v are held in int32 after saturation.  Python's debug mode
 * counts values that leave those widths; here each is already held in its C type, so
 * those checks are identities and vars.width_violations stays 0, as it does in Python.
 */
uint32_t wsp_update_wheel(wsp_core_state_t *st, int j, uint32_t count, uint32_t edge,
                          uint32_t sample, uint32_t valid)
{
    wsp_core_vars_t *v = &st->v;
    uint32_t prev_sample;
    uint32_t dc;
    uint32_t ds;
    int32_t since_prev;
    int64_t k;
    int32_t since;
    int32_t speed;
    uint32_t faults = 0;
    uint8_t ready = 1;
    uint8_t fresh = 1;

    if (valid != 1u) {
        return wsp_drop_reading(st, j);
    }
    if (count > WSP_COUNT_MASK || edge > WSP_CLOCK_MASK || sample > WSP_CLOCK_MASK) {
        return wsp_drop_reading(st, j) | WSP_INPUT_RANGE;
    }
    if (v->seeded[j] == 0) {
        /* First usable reading (after reset or a long gap): store it, no speed yet. */
        if (v->age[j] > st->c.max_gap_ticks) {
            faults = WSP_WHEEL_RESEEDED;
        }
        v->seeded[j] = 1;
        v->ready[j] = 0;
        v->fresh[j] = 0;
        v->age[j] = 0;
        v->speed[j] = 0;
        v->prev_count[j] = (uint16_t)count;
        v->prev_sample[j] = sample;
        v->since_edge[j] = (int32_t)wsp_delta_clock(sample, edge); /* a lower bound */
        v->since_known[j] = 0;
        return faults;
    }

    prev_sample = v->prev_sample[j];
    dc = wsp_delta_count(count, v->prev_count[j]);
    ds = wsp_delta_clock(sample, prev_sample);
    if ((int32_t)ds < st->c.min_advance_us) {
        /* Stale: the same latch again (a stuck input stage, a replayed frame). */
        return wsp_drop_reading(st, j) | WSP_WHEEL_STALE;
    }
    since_prev = v->since_edge[j];
    k = st->c.k_pulse[j];
    if (dc == 0u) {
        int64_t bound;
        since = wsp_sat32((int64_t)since_prev + (int64_t)ds);
        if (since < 1) {
            since = 1;
        }
        bound = k / since; /* both > 0 */
        if (bound > WSP_I32_MAX) {
            bound = WSP_I32_MAX;
        }
        speed = (int32_t)bound;
        if (v->since_known[j] == 0) {
            fresh = 0; /* an upper bound that may be too high: creep only, not v_est */
        } else if (v->ready[j] != 0 && v->speed[j] < bound) {
            speed = v->speed[j];
        }
    } else {
        uint32_t de = wsp_delta_clock(edge, prev_sample);
        int32_t dt;
        if (de > ds) {
            /* New pulses whose latest edge is after this sample: contradictory. */
            return wsp_drop_reading(st, j) | WSP_INPUT_RANGE;
        }
        dt = wsp_sat32((int64_t)since_prev + (int64_t)de); /* us, edge to edge */
        if (dt < 1) {
            dt = 1;
        }
        if (v->since_known[j] == 0) {
            speed = 0; /* the interval started at an edge of unknown age: no speed yet */
            ready = 0;
            fresh = 0;
            v->since_known[j] = 1;
        } else {
            int64_t q = ((int64_t)dc * k) / dt; /* both >= 0 */
            if (q > WSP_I32_MAX) {
                speed = WSP_I32_MAX;
                faults = WSP_SATURATED;
            } else {
                speed = (int32_t)q;
            }
        }
        since = (int32_t)(ds - de); /* us, latest edge -> this sample */
    }

    v->speed[j] = speed;
    v->since_edge[j] = since;
    v->prev_count[j] = (uint16_t)count;
    v->prev_sample[j] = sample;
    v->age[j] = 0;
    v->ready[j] = ready;
    v->fresh[j] = fresh;
    return faults;
}
