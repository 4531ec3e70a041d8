/*
 * wsp_scaling.h - a fixed-point value to the raw integer of a DBC signal, as
 * can_dbc.scaling.FixedToRaw computes it:
 *     raw = clamp(round_half_even((x * num - bias) / den), lo, hi),  den > 0,
 * with the constants generated from the DBC (wsp_wire.h: WSP_VEST_SCALE, ...).
 * The generator checks that x * num - bias fits int64 for every int32 x.
 */
#ifndef WSP_SCALING_H
#define WSP_SCALING_H

#include <stdint.h>

typedef struct {
    int64_t num;
    int64_t bias;
    int64_t den; /* > 0 */
    int64_t lo;
    int64_t hi;
} wsp_scale_t;

static inline int64_t wsp_fixed_to_raw(const wsp_scale_t *s, int32_t x)
{
    int64_t n = (int64_t)x * s->num - s->bias;
    int64_t q = n / s->den; /* C truncates: turn it into floor, r in [0, den) */
    int64_t r = n % s->den;
    if (r < 0) {
        r += s->den;
        q -= 1;
    }
    if (2 * r > s->den || (2 * r == s->den && (q & 1) != 0)) {
        q += 1;
    }
    if (q < s->lo) {
        return s->lo;
    }
    return q > s->hi ? s->hi : q;
}

#endif /* WSP_SCALING_H */
