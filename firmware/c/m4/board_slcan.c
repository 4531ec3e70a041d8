/*
 * board_slcan.c - slcan (Lawicel) line parsing and frame formatting (board_slcan.h).
 */
#include "board_slcan.h"

#include <string.h>

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* `n` hex digits at s into *value; 0 on success, -1 if one is not a hex digit. */
static int hex_field(const char *s, uint32_t n, uint32_t *value)
{
    uint32_t v = 0u;
    for (uint32_t i = 0; i < n; i++) {
        int d = hex_value(s[i]);
        if (d < 0) {
            return -1;
        }
        v = (v << 4) | (uint32_t)d;
    }
    *value = v;
    return 0;
}

static void parse_frame(const char *line, uint32_t len, board_slcan_line_t *out)
{
    int extended = (line[0] == 'T' || line[0] == 'R');
    int remote = (line[0] == 'r' || line[0] == 'R');
    uint32_t id_len = extended ? 8u : 3u;
    uint32_t id, dlc;
    out->kind = SLCAN_MALFORMED;
    if (len < 1u + id_len + 1u || hex_field(line + 1, id_len, &id) != 0 ||
        hex_field(line + 1 + id_len, 1u, &dlc) != 0) {
        return;
    }
    if (id > (extended ? 0x1FFFFFFFu : 0x7FFu) || dlc > WSP_FRAME_MAX_DLC) {
        return;
    }
    uint32_t data_at = 2u + id_len;
    uint32_t data_len = remote ? 0u : 2u * dlc;
    if (len != data_at + data_len) {
        return;
    }
    memset(&out->frame, 0, sizeof out->frame);
    for (uint32_t i = 0; i < data_len / 2u; i++) {
        uint32_t byte;
        if (hex_field(line + data_at + 2u * i, 2u, &byte) != 0) {
            return;
        }
        out->frame.data[i] = (uint8_t)byte;
    }
    out->frame.id = id;
    out->frame.dlc = (uint8_t)dlc;
    out->frame.flags = (uint8_t)((extended ? WSP_FRAME_EXTENDED : 0u) |
                                 (remote ? WSP_FRAME_REMOTE : 0u));
    out->kind = SLCAN_FRAME;
}

void board_slcan_parse(const char *line, uint32_t len, board_slcan_line_t *out)
{
    uint32_t v;
    out->arg = 0u;
    if (len == 0u) {
        out->kind = SLCAN_EMPTY;
        return;
    }
    out->kind = SLCAN_MALFORMED;
    switch (line[0]) {
    case 'O':
    case 'L':
    case 'C':
    case 'V':
    case 'N':
    case 'F':
        if (len == 1u) {
            static const board_slcan_kind_t kinds[] = {SLCAN_OPEN, SLCAN_LISTEN, SLCAN_CLOSE,
                                                       SLCAN_VERSION, SLCAN_SERIAL, SLCAN_STATUS};
            static const char letters[] = "OLCVNF";
            out->kind = kinds[strchr(letters, line[0]) - letters];
        }
        return;
    case 'S':
        if (len == 2u && line[1] >= '0' && line[1] <= '8') {
            out->kind = SLCAN_BITRATE;
            out->arg = (uint32_t)(line[1] - '0');
        }
        return;
    case 's':
        if (len == 5u && hex_field(line + 1, 4u, &v) == 0) {
            out->kind = SLCAN_BTR;
            out->arg = v;
        }
        return;
    case 't':
    case 'T':
    case 'r':
    case 'R':
        parse_frame(line, len, out);
        return;
    case 'M':
    case 'm':
    case 'Z':
    case 'X':
    case 'W':
    case 'P':
    case 'A':
    case 'U':
    case 'Q':
    case 'v':
    case 'Y':
    case 'd':
    case 'D':
    case 'b':
    case 'B':
        out->kind = SLCAN_UNSUPPORTED;
        return;
    default:
        return;
    }
}

static const char HEX[] = "0123456789ABCDEF";

uint32_t board_slcan_format(const wsp_frame_t *f, char *out)
{
    int extended = (f->flags & WSP_FRAME_EXTENDED) != 0u;
    int remote = (f->flags & WSP_FRAME_REMOTE) != 0u;
    uint32_t id_len = extended ? 8u : 3u;
    uint32_t n = 0u;
    uint8_t dlc = f->dlc > WSP_FRAME_MAX_DLC ? (uint8_t)WSP_FRAME_MAX_DLC : f->dlc;
    out[n++] = remote ? (extended ? 'R' : 'r') : (extended ? 'T' : 't');
    for (uint32_t i = 0; i < id_len; i++) {
        out[n++] = HEX[(f->id >> (4u * (id_len - 1u - i))) & 0xFu];
    }
    out[n++] = HEX[dlc];
    if (!remote) {
        for (uint32_t i = 0; i < dlc; i++) {
            out[n++] = HEX[f->data[i] >> 4];
            out[n++] = HEX[f->data[i] & 0xFu];
        }
    }
    out[n++] = '\r';
    return n;
}
