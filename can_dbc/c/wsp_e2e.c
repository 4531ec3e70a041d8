/* wsp_e2e.c - see wsp_e2e.h. */
#include "wsp_e2e.h"

#include "wsp_wire.h"

static uint8_t crc_byte(uint8_t crc, uint8_t byte)
{
    unsigned r = (unsigned)(crc ^ byte);
    for (int i = 0; i < 8; i++) {
        r = (r & 0x80u) ? ((r << 1) ^ WSP_E2E_CRC_POLY) : (r << 1);
    }
    return (uint8_t)(r & 0xFFu);
}

uint8_t wsp_e2e_crc(const uint8_t *payload, size_t length, uint8_t data_id)
{
    uint8_t crc = (uint8_t)WSP_E2E_CRC_INIT;
    for (size_t i = WSP_E2E_CRC_BYTE + 1u; i < length; i++) {
        crc = crc_byte(crc, payload[i]);
    }
    crc = crc_byte(crc, data_id);
    return (uint8_t)(crc ^ WSP_E2E_CRC_XOR_OUT);
}

int wsp_e2e_crc_ok(const uint8_t *payload, size_t length, uint8_t data_id)
{
    return length > WSP_E2E_CRC_BYTE &&
           wsp_e2e_crc(payload, length, data_id) == payload[WSP_E2E_CRC_BYTE];
}

void wsp_e2e_counter_reset(wsp_e2e_counter_t *c)
{
    c->last = 0;
    c->seen = 0;
}

wsp_e2e_status_t wsp_e2e_counter_update(wsp_e2e_counter_t *c, uint8_t counter,
                                        uint8_t max_delta)
{
    const unsigned mod = WSP_E2E_COUNTER_MODULO;
    unsigned now = counter % mod;
    if (!c->seen) {
        c->seen = 1;
        c->last = (uint8_t)now;
        return WSP_E2E_INITIAL;
    }
    unsigned delta = (now + mod - c->last) % mod;
    if (delta == 0u) {
        return WSP_E2E_REPEATED;
    }
    c->last = (uint8_t)now;
    if (delta == 1u) {
        return WSP_E2E_OK;
    }
    return delta <= max_delta ? WSP_E2E_OK_SOME_LOST : WSP_E2E_WRONG_SEQUENCE;
}

int wsp_e2e_status_ok(wsp_e2e_status_t s)
{
    return s == WSP_E2E_INITIAL || s == WSP_E2E_OK || s == WSP_E2E_OK_SOME_LOST;
}
