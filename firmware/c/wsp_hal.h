/*
 * wsp_hal.h - what a board provides to the WSP board glue (wsp_board.c).
 *
 * Four functions, implemented once per board (firmware/c/linux/ on SocketCAN, an
 * MCU's CAN controller and GPIOs on a real board). The glue calls them from
 * wsp_board_tick() and wsp_board_safe_state() only, never from wsp_board_on_frame(),
 * so a board may feed received frames from its CAN receive interrupt and tick from
 * its 10 Hz timer (or its main loop) without re-entrancy in the HAL.
 *
 * Frames travel as wsp_frame_t: a classic CAN frame, 11-bit identifier. What the
 * receive path needs to know of a frame that is not a classic data frame (error,
 * remote, extended id, FD) is in `flags`, so the glue can count it as the Python
 * firmware process does (FrameFormatError).
 *
 * The glue needs nothing else from the board: no heap, no clock in the core, no
 * printf. Received frames are pushed in (wsp_board_on_frame); CAN acceptance filters
 * are the board's (wsp_board_rx_ids() lists the identifiers to accept).
 */
#ifndef WSP_HAL_H
#define WSP_HAL_H

#include <stdint.h>

#include "wsp_core.h"

#define WSP_FRAME_MAX_DLC 8u

/* wsp_frame_t.flags */
#define WSP_FRAME_EXTENDED 0x01u /* 29-bit identifier */
#define WSP_FRAME_REMOTE 0x02u   /* remote transmission request */
#define WSP_FRAME_ERROR 0x04u    /* error frame reported by the controller */
#define WSP_FRAME_FD 0x08u       /* CAN FD frame */

typedef struct {
    uint32_t id;                     /* arbitration id (11 bits unless EXTENDED) */
    uint8_t dlc;                     /* data length in bytes, 0..8 */
    uint8_t flags;                   /* WSP_FRAME_* bits; 0 for a classic data frame */
    uint8_t data[WSP_FRAME_MAX_DLC]; /* payload; bytes from dlc on are unspecified */
} wsp_frame_t;

/* Queue one frame for transmission. Returns 0 when the frame was accepted, a
 * negative value when it was not (transmit queue full, bus off); the glue counts
 * failures and goes on. WSP_HAL_SEND_GONE: the bus has gone away for good (a
 * SocketCAN interface removed or down): the glue asks the board to stop. Must not
 * block for longer than one frame time of a busy bus. */
#define WSP_HAL_SEND_FAILED (-1)
#define WSP_HAL_SEND_GONE (-2)
int wsp_hal_send(const wsp_frame_t *frame);

/* Drive the six solenoids: bit 2b is bogie b's NO (fill) valve, bit 2b+1 its NC
 * (vent) valve, b = 0..2; 1 = energised. 0 is the fail-safe state (fill, brakes
 * applied), the one a board's drivers must also reach on reset and on a watchdog.
 * The ordering is can_dbc's packed valve bits (BoardFrames.valve_bits). On the HIL
 * bench the solenoids are the plant's (it reads ValveCommand); the Linux HAL only
 * keeps the last value. */
void wsp_hal_set_valves(uint8_t bits);

/* The valve pulses of the command just set (called right after every
 * wsp_hal_set_valves): pulse_ms[b] is 0 when bogie b's solenoids stay as set until the
 * next wsp_hal_set_valves (the whole tick), else the ms its fill or release lasts from
 * the command taking effect, after which the board's output stage puts bogie b to hold
 * (NO = 1, NC = 0) until the next wsp_hal_set_valves. Never nonzero for a bogie that
 * holds; always 0 with the fail-safe 0 (wsp_board_safe_state). The same pulses as
 * ValveCommand's PulseN (in its steps, WSP_PULSE_STEP_MS); on the HIL bench the plant's
 * valve driver ends them from the frame. */
void wsp_hal_valve_pulses(const uint8_t pulse_ms[WSP_N_BOGIES]);

/* Monotonic time in microseconds since an arbitrary origin; never goes backwards,
 * wraps only after 2^64 us. Used by the glue for the realtime schedule (absolute
 * deadlines, jitter and overruns), never by the core. */
uint64_t wsp_hal_monotonic_us(void);

#endif /* WSP_HAL_H */
