/*
 * The vector runner's step call: on the host (wsp_measure_none.c) it is wsp_core_step;
 * on the Cortex-M4 (m4/wsp_measure_m4.c) it also counts the instructions of the step
 * and measures its stack depth by painting.
 */
#ifndef WSP_MEASURE_H
#define WSP_MEASURE_H

#include "wsp_core.h"

void wsp_measured_step(wsp_core_state_t *st, const wsp_core_inputs_t *in,
                       wsp_core_outputs_t *out);
/* Print what was measured (nothing on the host). */
void wsp_measure_report(void);

#endif /* WSP_MEASURE_H */
