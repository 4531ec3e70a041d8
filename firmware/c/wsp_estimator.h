/*
 * Vehicle speed estimate v_est, paper eq (15)-(17) (firmware/estimator.py: the reading
 * of eq (17), the error bound and the limits are explained there).  Q16.16 m/s.
 */
#ifndef WSP_ESTIMATOR_H
#define WSP_ESTIMATOR_H

#include <stdint.h>

/* v_est (>= 0) from this tick's v_max and the previous v_est; prev_ready == 0: v_max. */
int32_t wsp_estimate(int32_t v_max, int32_t v_prev, uint32_t prev_ready, int32_t amin_dt);

/* v_est when no wheelset was measured this tick: eq (16) second branch, >= 0. */
int32_t wsp_extrapolate(int32_t v_prev, int32_t amin_dt);

#endif /* WSP_ESTIMATOR_H */
