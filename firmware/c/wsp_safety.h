/*
 * Input plausibility per wheelset and the bogie safety timer (firmware/safety.py: the
 * tests, their thresholds, the reset at standstill and what they cannot detect are
 * explained there).
 */
#ifndef WSP_SAFETY_H
#define WSP_SAFETY_H

#include <stdint.h>

#include "wsp_core.h"

#define WSP_RUN_MAX 0xFFFFu /* uint16 saturation of zero_run / norec_run / out_run */

/* Plausibility of wheelset j after its reading was folded in; returns fault bits. */
uint32_t wsp_check_wheel(wsp_core_state_t *st, int j, uint32_t bits, int32_t prev_speed,
                         uint32_t prev_fresh, uint32_t moving);

/* Bogie b out of fill: a wheelset sliding on beside a rolling partner is faulty. */
uint32_t wsp_check_recovery(wsp_core_state_t *st, int b, int32_t creep_a, int32_t creep_b,
                            int32_t thr, uint32_t active);

/* Passivity and the safety timer for bogie b's mode; 1 if the bogie must be OFF. */
uint32_t wsp_bogie_guard(wsp_core_state_t *st, int b, uint32_t mode, uint32_t unusable,
                         uint32_t out_of_fill);

/* Fault bits of bogie b's safety state this tick. */
uint32_t wsp_bogie_faults(const wsp_core_state_t *st, int b);

/* Standstill seen on a trusted wheelset: clear the latches and the runs. */
void wsp_standstill_reset(wsp_core_state_t *st);

#endif /* WSP_SAFETY_H */
