/*
 * wsp_e2e.h - AUTOSAR E2E Profile 2 as can_dbc/codec.py does it: the CRC in byte 0
 * and the 4-bit alive counter check (AliveCounterChecker's states).
 *
 * The parameters (polynomial, initial value, output xor, counter modulo) come from
 * the generated wsp_wire.h (python -m can_dbc.c_header), i.e. from crccheck's
 * CRC-8/AUTOSAR that the Python codec uses; the data ids are per message there too.
 * tests/test_port_board_e2e.py holds both to can_dbc on every golden frame and on
 * random payloads. No table: a bitwise loop is 8 shifts a byte, a few hundred
 * instructions a frame, and no 256-byte table in flash.
 */
#ifndef WSP_E2E_H
#define WSP_E2E_H

#include <stddef.h>
#include <stdint.h>

/* CRC over payload[1..length-1] then data_id (byte 0, where the CRC goes, is not
 * covered). length 0 gives the CRC of the data id alone. */
uint8_t wsp_e2e_crc(const uint8_t *payload, size_t length, uint8_t data_id);

/* 1 if byte 0 of payload is its CRC. */
int wsp_e2e_crc_ok(const uint8_t *payload, size_t length, uint8_t data_id);

/* Outcome of one counter check (can_dbc.codec.CounterStatus). */
typedef enum {
    WSP_E2E_INITIAL = 0,        /* first frame since start or reset */
    WSP_E2E_OK = 1,             /* advanced by exactly 1 */
    WSP_E2E_OK_SOME_LOST = 2,   /* advanced by 2..max_delta */
    WSP_E2E_REPEATED = 3,       /* same counter again: stale; reference kept */
    WSP_E2E_WRONG_SEQUENCE = 4  /* advanced by more: resynchronised on it */
} wsp_e2e_status_t;

/* One message's counter supervision; zero it (or wsp_e2e_counter_reset) to start. */
typedef struct {
    uint8_t last; /* last accepted counter */
    uint8_t seen; /* 0 until the first frame */
} wsp_e2e_counter_t;

void wsp_e2e_counter_reset(wsp_e2e_counter_t *c);

/* Record `counter` (0..modulo-1; higher bits are ignored) and classify it with
 * delta = (counter - last) mod 16: 1 OK, 0 REPEATED, 2..max_delta OK_SOME_LOST,
 * more WRONG_SEQUENCE. max_delta is 1..14 as in AliveCounterChecker. */
wsp_e2e_status_t wsp_e2e_counter_update(wsp_e2e_counter_t *c, uint8_t counter,
                                        uint8_t max_delta);

/* 1 for INITIAL, OK and OK_SOME_LOST (the data is fresh and in sequence). */
int wsp_e2e_status_ok(wsp_e2e_status_t s);

#endif /* WSP_E2E_H */
