/*
 * wsp_board.h - the board glue around the C core: what firmware/board.py and the
 * frame handling of firmware/process.py do in Python, for any board behind wsp_hal.h.
 *
 *     static wsp_board_t board;
 *     wsp_board_init(&board, &cal, WSP_BOARD_CONTROLLER_ON);   once
 *     wsp_board_power_up(&board, status, record, length);      once: learned factors
 *                          from the NVM record, the power-up diagnostics
 *     CAN receive (interrupt or loop):  wsp_board_on_frame(&board, &frame, &tick)
 *     lockstep: on a Sync (on_frame returned WSP_BOARD_RX_SYNC): wsp_board_tick_at(&board, tick)
 *     realtime: wsp_board_rt_start(&board) once, then wsp_board_rt_poll(&board, &jitter)
 *               at (or after) every wsp_board_rt_deadline_us(&board) of the 10 Hz timer
 *     shutdown, bus lost, any fatal error: wsp_board_safe_state(&board)
 *
 * Receive: the frame checks of the Python process, in its order and with its
 * counters (wsp_board_reject_name): format (error, remote, extended id; FD too on
 * the board's own ids), identifier, DLC, E2E CRC, alive counter (up to
 * WSP_ENCODER_COUNTER_MAX_DELTA - 1 lost frames still fresh). An encoder reading that
 * passes goes into the latest-value buffers; the next tick takes every buffer, marks
 * it valid if a reading arrived since the previous tick (board.py), and runs
 * wsp_core_step. Frames of other nodes with a known id are ignored.
 *
 * Send: after each step ValveCommand (E2E protected, its own running alive counter),
 * WspStatus and WspCreep, packed by cantools' generated codec with the DBC's scaling
 * (wsp_wire.h), and the six solenoids through wsp_hal_set_valves with the core's
 * valve pulses (ValveCommand's PulseN) through wsp_hal_valve_pulses; after every
 * WSP_DIAG_EVERY_TICKS ticks (and at power-up) the diagnostics WspDiag1/WspDiag2
 * (learned wheel factors, learned flags, NVM load result, logic). With the controller
 * off the valves stay de-energised and every bogie is reported OFF (the process's
 * `--controller off`).
 *
 * Learned factors (wsp_board_nvm.h for the record): the board reads its NVM record at
 * power up and hands it to wsp_board_power_up; the glue sets nvm_save_due when v_est
 * falls below the WSP cut-off after running above it (the vehicle stops: nothing is
 * learned that slow), and the board then writes wsp_board_nvm_record's bytes (also at
 * a controlled shutdown).
 *
 * Nothing here allocates, blocks or prints; the board struct is the whole state
 * (1352 bytes on the host, the core 1056 of them). The fault log and the statistics
 * file of the Linux process are that process's (firmware/c/linux/).
 */
#ifndef WSP_BOARD_H
#define WSP_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "wsp_core.h"
#include "wsp_e2e.h"
#include "wsp_hal.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Why a received frame was refused (index of wsp_board_t.rejected). */
typedef enum {
    WSP_REJECT_FORMAT = 0,   /* error, remote, extended id (or FD on a board id) */
    WSP_REJECT_UNKNOWN = 1,  /* identifier not in the DBC */
    WSP_REJECT_LENGTH = 2,   /* DLC other than the DBC's */
    WSP_REJECT_CRC = 3,      /* E2E CRC mismatch */
    WSP_REJECT_REPEATED = 4, /* alive counter repeated: stale */
    WSP_REJECT_SEQUENCE = 5, /* alive counter jumped: frames lost */
    WSP_REJECT_KINDS = 6
} wsp_board_reject_t;

/* What wsp_board_on_frame did with a frame. */
typedef enum {
    WSP_BOARD_RX_IGNORED = 0,  /* another node's frame (known id), not for the board */
    WSP_BOARD_RX_ENCODER = 1,  /* an encoder reading, buffered */
    WSP_BOARD_RX_SYNC = 2,     /* a Sync: *sync_tick holds its Tick */
    WSP_BOARD_RX_REJECTED = 3  /* refused and counted in rejected[] */
} wsp_board_rx_t;

#define WSP_BOARD_CONTROLLER_ON ((uint8_t)1u) /* the core's valve commands drive the solenoids */
#define WSP_BOARD_CONTROLLER_OFF ((uint8_t)0u)/* valves never energised, every bogie OFF */

typedef struct {
    wsp_core_state_t core;
    wsp_core_inputs_t in;
    wsp_core_outputs_t out;
    /* latest-value encoder buffers, per wheelset */
    uint16_t count[WSP_N_WHEELSETS];
    uint32_t edge_us[WSP_N_WHEELSETS];
    uint32_t sample_us[WSP_N_WHEELSETS];
    uint8_t fresh[WSP_N_WHEELSETS];
    wsp_e2e_counter_t counters[WSP_N_WHEELSETS];
    uint8_t controller;    /* WSP_BOARD_CONTROLLER_* */
    uint8_t valve_counter; /* next ValveCommand alive counter */
    uint8_t valves;        /* solenoid bits last set (wsp_hal_set_valves) */
    uint8_t pulse_ms[WSP_N_BOGIES]; /* their pulses, ms (wsp_hal_valve_pulses) */
    uint8_t bus_gone;      /* wsp_hal_send said the bus went away: stop */
    uint8_t nvm_code;      /* NvmLoad code of the power-up load (WSP_NVM_*) */
    uint8_t logic_code;    /* Logic code of the calibration's logic */
    uint8_t moving;        /* v_est was at or above the cut-off since the last stop */
    uint8_t nvm_save_due;  /* the vehicle stopped: write the NVM record, then clear */
    uint32_t ticks;        /* steps since init */
    uint32_t frames_in;    /* frames handed to wsp_board_on_frame */
    uint32_t send_errors;  /* frames wsp_hal_send refused */
    uint32_t rejected[WSP_REJECT_KINDS];
    uint32_t last_faults;  /* out.faults of the previous tick */
    /* realtime schedule: tick k at t0_us + k * tick_us (the calibration's period) */
    uint64_t t0_us;
    uint32_t rt_k;
    uint32_t overruns;     /* deadlines skipped because a tick came too late */
} wsp_board_t;

/* Initialise the core from `cal` (wsp_calibration.h), empty buffers, valves 0. */
void wsp_board_init(wsp_board_t *b, const wsp_core_consts_t *cal, uint8_t controller);

/* Status a board gives wsp_board_power_up when it could not read a record (else
 * WSP_BOARD_NVM_RECORD with the bytes read): WSP_NVM_NO_NVM (no NVM configured),
 * WSP_NVM_MISSING (never saved), WSP_NVM_BAD_FORMAT (unreadable). */
#define WSP_BOARD_NVM_RECORD 0xFFu

/* After init, before the first tick: the factors of a good record, rounded to the
 * diagnostics' resolution, go to the core (wsp_core_load_factors; rejected: factors
 * of 1 and OUT_OF_BAND); then the power-up diagnostics (Startup = 1). Returns the
 * NvmLoad code (also in b->nvm_code). */
uint8_t wsp_board_power_up(wsp_board_t *b, uint8_t read_status, const uint8_t *record,
                           size_t length);

/* The NVM record of the core's factors now; returns its length. */
size_t wsp_board_nvm_record(const wsp_board_t *b, uint8_t *out, size_t capacity);

/* The diagnostics frames now (Startup as given). */
void wsp_board_send_diagnostics(wsp_board_t *b, uint8_t startup);

/* Take one received frame (never calls the HAL; may run in a receive interrupt if
 * the tick does not run at the same time). */
wsp_board_rx_t wsp_board_on_frame(wsp_board_t *b, const wsp_frame_t *f, uint16_t *sync_tick);

/* One core step on the buffered readings, then the solenoids and the three frames.
 * Frames carry `tick` (lockstep: the Sync's Tick). Returns the core's outputs. */
const wsp_core_outputs_t *wsp_board_tick_at(wsp_board_t *b, uint16_t tick);

/* The same with the core's own tick count (realtime). */
const wsp_core_outputs_t *wsp_board_tick(wsp_board_t *b);

/* 1 when the faults of the last tick differ from the tick before (for a fault log). */
int wsp_board_faults_changed(const wsp_board_t *b, uint32_t previous);

/* Valves de-energised (fill, brakes applied, no pulses) and a ValveCommand saying so. */
void wsp_board_safe_state(wsp_board_t *b);

/* Realtime: the first deadline is one period after now. */
void wsp_board_rt_start(wsp_board_t *b);

/* The next deadline on the HAL's monotonic clock, us. */
uint64_t wsp_board_rt_deadline_us(const wsp_board_t *b);

/* If the deadline has come: tick, set *jitter_us to how late the tick started,
 * count (and skip) deadlines already past after it, return 1. Else return 0. */
int wsp_board_rt_poll(wsp_board_t *b, uint32_t *jitter_us);

/* The acceptance filter list: identifiers the board receives, and how many. */
const uint32_t *wsp_board_rx_ids(unsigned *n);

/* The name a reject kind has in the Python firmware's statistics. */
const char *wsp_board_reject_name(wsp_board_reject_t kind);

#ifdef __cplusplus
}
#endif

#endif /* WSP_BOARD_H */
