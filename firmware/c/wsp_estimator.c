/* Vehicle speed estimate (firmware/estimator.py, line for line). */
#include "wsp_estimator.h"

/* Widths: v_max and v_prev in [0, INT32_MAX], amin_dt in [-327680, 0): int64 sums. */
int32_t wsp_estimate(int32_t v_max, int32_t v_prev, uint32_t prev_ready, int32_t amin_dt)
{
    int64_t v;
    if (prev_ready == 0u) {
        return v_max;
    }
    if ((int64_t)v_max - v_prev > amin_dt) { /* a_est > a_min */
        return v_max;
    }
    v = (int64_t)v_prev + amin_dt; /* a_est <= a_min: follow the a_min slope */
    if (v < 0) {
        v = 0;
    }
    return (int32_t)v;
}

int32_t wsp_extrapolate(int32_t v_prev, int32_t amin_dt)
{
    int64_t v = (int64_t)v_prev + amin_dt;
    if (v < 0) {
        v = 0;
    }
    return (int32_t)v;
}
