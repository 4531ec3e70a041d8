/* Host build of the vector runner: nothing measured. */
#include "wsp_measure.h"

void wsp_measured_step(wsp_core_state_t *st, const wsp_core_inputs_t *in,
                       wsp_core_outputs_t *out)
{
    wsp_core_step(st, in, out);
}

void wsp_measure_report(void) {}
