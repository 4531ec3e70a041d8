/*
 * Creep (eq 14), the Table 2 threshold and the bogie valve decision
 * (firmware/slide_logic.py: bands, decision rules and error bounds are stated there).
 */
#ifndef WSP_SLIDE_LOGIC_H
#define WSP_SLIDE_LOGIC_H

#include <stdint.h>

#define WSP_BOGIE_OFF 0u
#define WSP_BOGIE_FILL 1u
#define WSP_BOGIE_HOLD 2u
#define WSP_BOGIE_RELEASE 3u

/* Eq (14) in Q16 from Q16.16 speeds; 0 when v_est <= 0; saturating int32. */
int32_t wsp_creep_q16(int32_t v_est, int32_t v);

/* Table 2 creep threshold (Q16) for v_est: the highest band v_est reaches. */
int32_t wsp_threshold_q16(const int32_t *band_lower, const int32_t *threshold,
                          uint32_t n_bands, int32_t v_est);

/* Bogie state from its two wheelsets' creep and readiness, the threshold, activity. */
uint32_t wsp_bogie_decision(int32_t creep_a, uint32_t ready_a, int32_t creep_b,
                            uint32_t ready_b, int32_t thr, uint32_t active);

#endif /* WSP_SLIDE_LOGIC_H */
