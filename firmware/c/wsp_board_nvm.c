/* wsp_board_nvm.c - see wsp_board_nvm.h. */
#include "wsp_board_nvm.h"

#include <string.h>

#include "wsp_board_facts.h"
#include "wsp_wire.h"

#define HEADER_BYTES 8u

uint32_t wsp_nvm_crc32(const uint8_t *data, size_t length)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < length; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++) {
            crc = (crc & 1u) ? (crc >> 1) ^ 0xEDB88320u : crc >> 1;
        }
    }
    return crc ^ 0xFFFFFFFFu;
}

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) {
        p[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
    }
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

size_t wsp_nvm_encode(const int32_t factors[WSP_N_WHEELSETS], uint8_t out[WSP_NVM_RECORD_BYTES])
{
    static const char magic[4] = WSP_NVM_MAGIC;
    memcpy(out, magic, 4);
    put_u16(out + 4, WSP_NVM_VERSION);
    put_u16(out + 6, WSP_N_WHEELSETS);
    for (unsigned j = 0; j < WSP_N_WHEELSETS; j++) {
        put_u32(out + HEADER_BYTES + 4u * j, (uint32_t)factors[j]); /* two's complement */
    }
    size_t body = HEADER_BYTES + 4u * WSP_N_WHEELSETS;
    put_u32(out + body, wsp_nvm_crc32(out, body));
    return WSP_NVM_RECORD_BYTES;
}

uint8_t wsp_nvm_decode(const uint8_t *data, size_t length, int32_t factors[WSP_N_WHEELSETS])
{
    static const char magic[4] = WSP_NVM_MAGIC;
    if (length < HEADER_BYTES) {
        size_t n = length < 4u ? length : 4u;
        return memcmp(data, magic, n) == 0 ? WSP_NVM_TRUNCATED : WSP_NVM_BAD_FORMAT;
    }
    if (memcmp(data, magic, 4) != 0) {
        return WSP_NVM_BAD_FORMAT;
    }
    unsigned version = (unsigned)data[4] | (unsigned)data[5] << 8;
    unsigned count = (unsigned)data[6] | (unsigned)data[7] << 8;
    if (version != WSP_NVM_VERSION) {
        return WSP_NVM_BAD_VERSION;
    }
    if (count != WSP_N_WHEELSETS) {
        return WSP_NVM_BAD_FORMAT;
    }
    if (length < WSP_NVM_RECORD_BYTES) {
        return WSP_NVM_TRUNCATED;
    }
    if (length > WSP_NVM_RECORD_BYTES) {
        return WSP_NVM_BAD_FORMAT;
    }
    size_t body = WSP_NVM_RECORD_BYTES - 4u;
    if (wsp_nvm_crc32(data, body) != get_u32(data + body)) {
        return WSP_NVM_BAD_CRC;
    }
    for (unsigned j = 0; j < WSP_N_WHEELSETS; j++) {
        uint32_t u = get_u32(data + HEADER_BYTES + 4u * j);
        /* int32 from its two's complement bits without implementation-defined casts */
        factors[j] = u <= 0x7FFFFFFFu ? (int32_t)u : -(int32_t)(0xFFFFFFFFu - u) - 1;
    }
    return WSP_NVM_LOADED;
}
