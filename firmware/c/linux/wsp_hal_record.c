/*
 * wsp_hal_record.c - a HAL that records what the glue asks of it, and one board
 * instance on the default calibration, for driving wsp_board.c from Python (ctypes,
 * tests/test_port_board*.py). Not part of any firmware.
 */
#include <string.h>

#include "wsp_board.h"
#include "wsp_calibration.h"

#define REC_MAX 64u

static wsp_frame_t sent[REC_MAX];
static unsigned n_sent;
static uint8_t valves;
static uint8_t pulses[WSP_N_BOGIES];
static uint64_t now_us;
static int send_result;
static wsp_board_t board;

int wsp_hal_send(const wsp_frame_t *frame)
{
    if (n_sent < REC_MAX) {
        sent[n_sent++] = *frame;
    }
    return send_result;
}

void wsp_hal_set_valves(uint8_t bits)
{
    valves = bits;
}

void wsp_hal_valve_pulses(const uint8_t pulse_ms[WSP_N_BOGIES])
{
    memcpy(pulses, pulse_ms, sizeof pulses);
}

uint64_t wsp_hal_monotonic_us(void)
{
    return now_us;
}

/* --- the test's handles --- */

/* The board on these constants (a calibration's, firmware.c_core.consts_of). */
void wsp_rec_init_consts(const wsp_core_consts_t *cal, uint8_t controller)
{
    wsp_board_init(&board, cal, controller);
    n_sent = 0;
    valves = 0xFFu;
    memset(pulses, 0xFF, sizeof pulses);
    send_result = 0;
}

/* The board on the default calibration. */
void wsp_rec_init(uint8_t controller)
{
    static const wsp_core_consts_t cal = WSP_CALIBRATION_CONSTS;
    wsp_rec_init_consts(&cal, controller);
}

wsp_board_t *wsp_rec_board(void)
{
    return &board;
}

/* Copy out up to max recorded frames, forget them; returns how many. */
unsigned wsp_rec_take(wsp_frame_t *out, unsigned max)
{
    unsigned n = n_sent < max ? n_sent : max;
    memcpy(out, sent, n * sizeof sent[0]);
    n_sent = 0;
    return n;
}

uint8_t wsp_rec_valves(void)
{
    return valves;
}

/* Bogie b's pulse in ms last set (wsp_hal_valve_pulses; 0xFF before any). */
uint8_t wsp_rec_pulse_ms(unsigned b)
{
    return b < WSP_N_BOGIES ? pulses[b] : 0xFFu;
}

void wsp_rec_set_time_us(uint64_t t)
{
    now_us = t;
}

void wsp_rec_set_send_result(int rc)
{
    send_result = rc;
}

uint32_t wsp_rec_rejected(unsigned kind)
{
    return kind < WSP_REJECT_KINDS ? board.rejected[kind] : 0u;
}

uint32_t wsp_rec_overruns(void)
{
    return board.overruns;
}

uint32_t wsp_rec_ticks(void)
{
    return board.ticks;
}

uint8_t wsp_rec_bus_gone(void)
{
    return board.bus_gone;
}

/* The DBC scalings the glue applies (wsp_scaling.h with wsp_wire.h's constants). */
#include "wsp_scaling.h"
#include "wsp_board_facts.h"
#include "wsp_board_nvm.h"

int64_t wsp_rec_vest_raw(int32_t x)
{
    static const wsp_scale_t s = WSP_VEST_SCALE;
    return wsp_fixed_to_raw(&s, x);
}

int64_t wsp_rec_creep_raw(int32_t x)
{
    static const wsp_scale_t s = WSP_CREEP_SCALE;
    return wsp_fixed_to_raw(&s, x);
}

int64_t wsp_rec_factor_raw(int32_t x)
{
    static const wsp_scale_t s = WSP_FACTOR_SCALE;
    return wsp_fixed_to_raw(&s, x);
}

/* The NVM record (wsp_board_nvm.c) for the tests. */
size_t wsp_rec_nvm_encode(const int32_t *factors, uint8_t *out)
{
    return wsp_nvm_encode(factors, out);
}

uint8_t wsp_rec_nvm_decode(const uint8_t *data, size_t length, int32_t *factors)
{
    return wsp_nvm_decode(data, length, factors);
}

uint8_t wsp_rec_power_up(uint8_t read_status, const uint8_t *record, size_t length)
{
    return wsp_board_power_up(&board, read_status, record, length);
}

void wsp_rec_wheel_factors(int32_t *out)
{
    memcpy(out, board.core.v.wheel_factor, sizeof board.core.v.wheel_factor);
}

uint8_t wsp_rec_nvm_save_due(void)
{
    uint8_t due = board.nvm_save_due;
    board.nvm_save_due = 0;
    return due;
}
