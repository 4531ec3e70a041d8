/* Creep, threshold and bogie decision (firmware/slide_logic.py, line for line). */
#include "wsp_slide_logic.h"

#include "wsp_fixed.h"

int32_t wsp_creep_q16(int32_t v_est, int32_t v)
{
    int64_t num;
    int64_t c;
    if (v_est <= 0) {
        return 0;
    }
    num = ((int64_t)v_est - v) * WSP_Q16_ONE; /* |v_est - v| < 2**32: < 2**48 */
    c = num / v_est;                          /* C truncation, as fixed.div_trunc */
    return wsp_sat32(c);
}

int32_t wsp_threshold_q16(const int32_t *band_lower, const int32_t *threshold,
                          uint32_t n_bands, int32_t v_est)
{
    uint32_t i = n_bands - 1u;
    while (i > 0u && v_est < band_lower[i]) {
        i -= 1u;
    }
    return threshold[i];
}

uint32_t wsp_bogie_decision(int32_t creep_a, uint32_t ready_a, int32_t creep_b,
                            uint32_t ready_b, int32_t thr, uint32_t active)
{
    if (active == 0u) {
        return WSP_BOGIE_OFF;
    }
    if ((ready_a != 0u && creep_a > thr) || (ready_b != 0u && creep_b > thr)) {
        return WSP_BOGIE_RELEASE;
    }
    return WSP_BOGIE_FILL;
}
