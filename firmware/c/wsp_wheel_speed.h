/*
 * Wheelset peripheral speed from encoder readings (firmware/wheel_speed.py: the
 * edge-to-edge timing, seeding, stale readings and what it cannot do are explained
 * there).
 */
#ifndef WSP_WHEEL_SPEED_H
#define WSP_WHEEL_SPEED_H

#include <stdint.h>

#include "wsp_core.h"

#define WSP_AGE_MAX 255u /* uint8 saturation of vars.age */

/* Wheelset j had no usable reading: age it, forget it after max_gap_ticks. */
uint32_t wsp_drop_reading(wsp_core_state_t *st, int j);

/* Fold one reading of wheelset j into st; return this wheelset's fault bits. */
uint32_t wsp_update_wheel(wsp_core_state_t *st, int j, uint32_t count, uint32_t edge,
                          uint32_t sample, uint32_t valid);

#endif /* WSP_WHEEL_SPEED_H */
