/*
 * The calibration of every golden vector file, as wsp_core_consts_t, looked up by run
 * name.  The table (wsp_vector_cals.c) is generated at build by tools/port_vector_cals.py
 * through the same emitter as a board's wsp_calibration.h, from each file's header
 * (calibration file + overrides), after checking that Python's core.init gives the
 * constants the header lists.
 */
#ifndef WSP_VECTOR_CALS_H
#define WSP_VECTOR_CALS_H

#include <stddef.h>

#include "wsp_core.h"

typedef struct wsp_vector_cal {
    const char *name; /* run name: the file's stem and its first header line */
    wsp_core_consts_t consts;
} wsp_vector_cal_t;

extern const wsp_vector_cal_t wsp_vector_cals[];
extern const size_t wsp_n_vector_cals;

#endif /* WSP_VECTOR_CALS_H */
