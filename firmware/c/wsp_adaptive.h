/*
 * The adaptive logic (calibration [logic] mode = "adaptive"; firmware/adaptive.py:
 * diameter factors and their learning, the speed reference, modulation per bogie and
 * the creep target, and what it cannot do, are described there).
 */
#ifndef WSP_ADAPTIVE_H
#define WSP_ADAPTIVE_H

#include <stdint.h>

#include "wsp_core.h"

#define WSP_AD_RUN_MAX 0xFFFFu /* uint16 saturation of learn_run, learn_ticks */
#define WSP_AD_STEP_MAX 0xFFu  /* uint8 saturation of step_count */
#define WSP_AD_FAR 0x40000000  /* int32 sentinel above any creep or speed change */
#define WSP_AD_TRUST_TICKS 4u  /* learning updates after which the band is not added */
/* Q16 creep (50 %) above which re-acceleration against v_est counts as recovery only
 * while the wheel's own speed rises (adaptive.DEEP_SLIDE: a locked wheel's speed
 * stays at about 0 while v_est falls). */
#define WSP_AD_DEEP_SLIDE 0x8000
/* Bogies at the full application from which v_est's bound is the full brake's even
 * while another bogie modulates (adaptive.FULL_BOUND_BOGIES). */
#define WSP_AD_FULL_BOUND_BOGIES 2u
/* Release ticks of the power-up probe after its bogie's pressure estimate reads empty
 * (adaptive.PROBE_SPIN_TICKS), and probe_bogie before the probe is decided
 * (adaptive.PROBE_UNDECIDED). */
#define WSP_AD_PROBE_SPIN_TICKS 5u
#define WSP_AD_PROBE_UNDECIDED (WSP_N_BOGIES + 1u)

/* One tick of the adaptive logic: read in, update st, write out. */
void wsp_step_adaptive(wsp_core_state_t *st, const wsp_core_inputs_t *in,
                       wsp_core_outputs_t *out);

/* Diameter learning on this tick if its conditions hold; FACTOR_OUT_OF_BAND or 0. */
uint32_t wsp_learn(wsp_core_state_t *st, int32_t v_est, uint32_t n_fresh, uint32_t unusable);

/* This tick's deceleration bound of v_est (Q16.16 m/s per tick, < 0;
 * adaptive.decel_bound). */
int32_t wsp_decel_bound(const wsp_core_state_t *st);

/* The most the wagon can decelerate at the pressure estimates (Q16.16 m/s per tick,
 * > 0; adaptive.pressure_bound). */
int32_t wsp_pressure_bound(const wsp_core_state_t *st);

/* The bogie under the power-up probe this tick, or WSP_N_BOGIES (adaptive.probe_turn);
 * decides the probe on its first tick. */
uint32_t wsp_probe_turn(wsp_core_state_t *st);

/* After bogie b's probe tick: counts the ticks since its estimate read empty and ends
 * the probe (adaptive.probe_advance). */
void wsp_probe_advance(wsp_core_state_t *st, int b);

/* Bogie b's state this tick; updates mod_active, step_count, hold_len, p_slip and
 * target of b. */
uint32_t wsp_modulate(wsp_core_state_t *st, int b, const int32_t *creep, int32_t dv_est,
                      int32_t lim, uint32_t active);

/* Bogie b's state after the anticipation (adaptive.anticipate): mode as modulate
 * decided it, runaway wsp_release_is_runaway(b) before this tick's modulate. */
uint32_t wsp_anticipate(wsp_core_state_t *st, int b, uint32_t mode, uint32_t runaway);

/* Wheelset j's creep c as the no-recovery check sees it: at most lim while the wheel
 * re-accelerates faster than reacc_dv, also above WSP_AD_DEEP_SLIDE (a locked wheel is
 * not faulty; adaptive.recovery_creep). */
int32_t wsp_recovery_creep(const wsp_core_state_t *st, int j, int32_t c, int32_t dv_est,
                           int32_t lim);

/* Bogie b's per-tick pressure step (Q16 bar, >= 0) at pressure p, interpolated in table
 * (fill_step or vent_step, spacing seg > 0). */
int32_t wsp_press_step(const int32_t *table, int b, int32_t p, int32_t seg);

/* The pulse of a re-application step from p (Q16 bar gauge, >= 0) whose whole fill tick
 * adds tick_rise (Q16 bar): pulse where that is more than pulse_above of p, else 0, the
 * whole tick (adaptive.step_pulse). */
uint32_t wsp_step_pulse(const wsp_core_state_t *st, int32_t p, int32_t tick_rise, uint32_t pulse);

/* The part of a tick's pressure step (Q16 bar, >= 0) that a pulse of `pulse` ms gives
 * (0, or at least the tick: the whole step); linear in the pulse (adaptive.pulse_share). */
int32_t wsp_pulse_share(const wsp_core_state_t *st, int32_t step, uint32_t pulse);

/* Advance bogie b's pressure estimate by one tick of mode and its pulse (v.pulse[b]). */
void wsp_track_pressure(wsp_core_state_t *st, int b, uint32_t mode);

#endif /* WSP_ADAPTIVE_H */
