/*
 * The start of a tick, shared by both logics (firmware/tick_start.py: what it writes,
 * its three parameters and its returned fault bits are described there): the tick
 * counter, wheel speeds and plausibility, v_max of eq (15), v_est by eq (16)-(17), the
 * standstill reset, and the speeds and creeps out.
 */
#ifndef WSP_TICK_START_H
#define WSP_TICK_START_H

#include <stdint.h>

#include "wsp_core.h"

/* correct: 1 ranks and reports the factor-corrected speeds (writes corr_speed and
 * wheel_dv), 0 the measured ones; rank2: 1 takes the second fastest as v_max; amin_dt:
 * this tick's deceleration bound (Q16.16 per tick).  Returns the fault bits so far. */
uint32_t wsp_start_tick(wsp_core_state_t *st, const wsp_core_inputs_t *in,
                        wsp_core_outputs_t *out, uint32_t correct, uint32_t rank2,
                        int32_t amin_dt);

#endif /* WSP_TICK_START_H */
