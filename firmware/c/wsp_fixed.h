/*
 * Integer limits, raw encoder widths and helpers of the C core (firmware/fixed.py).
 *
 * The formats (Q16.16 m/s speeds, Q16 creep, us times) are documented in
 * firmware/fixed.py.  Python's `//` is used there only on non-negative operands, where
 * it equals C's truncating `/`; `div_trunc` is C's `/` itself.  Wrapped differences are
 * unsigned subtractions masked to the raw width.
 */
#ifndef WSP_FIXED_H
#define WSP_FIXED_H

#include <stdint.h>

#define WSP_I32_MAX INT32_MAX
#define WSP_I32_MIN INT32_MIN
#define WSP_COUNT_BITS 12
#define WSP_COUNT_MASK 0xFFFu /* 4095 */
#define WSP_CLOCK_BITS 20
#define WSP_CLOCK_MOD 0x100000 /* 2**20 us */
#define WSP_CLOCK_MASK 0xFFFFFu
#define WSP_Q16_SHIFT 16
#define WSP_Q16_ONE 65536

/* Saturate an int64 intermediate to int32 (fixed.sat32). */
static inline int32_t wsp_sat32(int64_t x)
{
    if (x > WSP_I32_MAX) {
        return WSP_I32_MAX;
    }
    if (x < WSP_I32_MIN) {
        return WSP_I32_MIN;
    }
    return (int32_t)x;
}

/* Pulses between two 12-bit wrapped counts (fixed.delta_count). */
static inline uint32_t wsp_delta_count(uint32_t now, uint32_t old)
{
    return (now - old) & WSP_COUNT_MASK;
}

/* Microseconds between two 20-bit wrapped times (fixed.delta_clock). */
static inline uint32_t wsp_delta_clock(uint32_t now, uint32_t old)
{
    return (now - old) & WSP_CLOCK_MASK;
}

#endif /* WSP_FIXED_H */
