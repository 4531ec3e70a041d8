/*
 * board_link.c - the slcan adapter side of the board's UART (board_link.h).
 */
#include "board_link.h"

#include "board_slcan.h"
#include "board_uart.h"

typedef enum { LINK_CLOSED = 0, LINK_OPEN, LINK_LISTEN } link_state_t;

static const board_link_handlers_t *handlers;
static link_state_t state;
static uint32_t bitrate_code = 6u; /* S6: 500 kbit/s, the DBC bus's */
static char line[BOARD_SLCAN_MTU];
static uint32_t line_len;
static uint8_t line_overlong; /* bytes beyond the MTU were dropped: reject the line */
static board_link_counters_t counters;

/* Lawicel version reply: hardware 01, software 01. */
static const char VERSION_REPLY[] = "V0101\r";
static const char SERIAL_REPLY[] = "NWSP4\r";

static void reply(const char *text, uint32_t len)
{
    if (board_uart_write(text, len) != 0) {
        counters.tx_dropped++;
    }
}

static void ok(void) { reply("\r", 1u); }

static void refuse(void)
{
    counters.refused_commands++;
    reply("\a", 1u);
}

static int is_service(const wsp_frame_t *f)
{
    return (f->flags & WSP_FRAME_EXTENDED) && (f->flags & WSP_FRAME_REMOTE) &&
           (f->id == BOARD_SERVICE_COUNTERS_ID || f->id == BOARD_SERVICE_PROFILE_ID ||
            f->id == BOARD_SERVICE_CALIBRATION_ID);
}

static void status_reply(void)
{
    /* Lawicel status flags: bit 3 data overrun (the receive ring lost bytes). */
    static const char HEX[] = "0123456789ABCDEF";
    uint32_t flags = board_uart_rx_overruns() ? 0x08u : 0u;
    char text[4] = {'F', HEX[flags >> 4], HEX[flags & 0xFu], '\r'};
    reply(text, 4u);
}

static void handle_line(void)
{
    board_slcan_line_t parsed;
    board_slcan_parse(line, line_len, &parsed);
    switch (parsed.kind) {
    case SLCAN_EMPTY:
        ok();
        break;
    case SLCAN_OPEN:
    case SLCAN_LISTEN:
        if (state != LINK_CLOSED) {
            refuse();
        } else {
            state = parsed.kind == SLCAN_OPEN ? LINK_OPEN : LINK_LISTEN;
            counters.opens++;
            ok();
            handlers->on_open(state == LINK_LISTEN);
        }
        break;
    case SLCAN_CLOSE:
        if (state == LINK_CLOSED) {
            refuse();
        } else {
            handlers->on_close();
            state = LINK_CLOSED;
            counters.closes++;
            ok();
        }
        break;
    case SLCAN_BITRATE:
    case SLCAN_BTR:
        if (state != LINK_CLOSED) {
            refuse();
        } else {
            bitrate_code = parsed.kind == SLCAN_BITRATE ? parsed.arg : 0xFFu;
            ok();
        }
        break;
    case SLCAN_VERSION:
        reply(VERSION_REPLY, sizeof VERSION_REPLY - 1u);
        break;
    case SLCAN_SERIAL:
        reply(SERIAL_REPLY, sizeof SERIAL_REPLY - 1u);
        break;
    case SLCAN_STATUS:
        status_reply();
        break;
    case SLCAN_FRAME:
        if (is_service(&parsed.frame)) {
            ok();
            handlers->on_service(parsed.frame.id);
        } else if (state == LINK_CLOSED) {
            refuse();
        } else {
            counters.frames_in++;
            ok();
            handlers->on_frame(&parsed.frame);
        }
        break;
    case SLCAN_UNSUPPORTED:
        counters.unsupported_lines++;
        refuse();
        break;
    case SLCAN_MALFORMED:
    default:
        counters.malformed_lines++;
        refuse();
        break;
    }
}

void board_link_init(const board_link_handlers_t *h)
{
    handlers = h;
    state = LINK_CLOSED;
    line_len = 0u;
    line_overlong = 0u;
}

void board_link_poll(void)
{
    int c;
    while ((c = board_uart_getc()) >= 0) {
        if (c == '\r') {
            if (line_overlong) {
                counters.malformed_lines++;
                refuse();
            } else {
                handle_line();
            }
            line_len = 0u;
            line_overlong = 0u;
        } else if (line_len < sizeof line) {
            line[line_len++] = (char)c;
        } else {
            line_overlong = 1u;
        }
    }
}

static int send_line(const wsp_frame_t *frame)
{
    char text[BOARD_SLCAN_MTU];
    uint32_t n = board_slcan_format(frame, text);
    if (board_uart_write(text, n) != 0) {
        counters.tx_dropped++;
        return -1;
    }
    counters.frames_out++;
    return 0;
}

int board_link_send(const wsp_frame_t *frame)
{
    if (state != LINK_OPEN) {
        return -1;
    }
    return send_line(frame);
}

int board_link_send_service(const wsp_frame_t *frame) { return send_line(frame); }

const board_link_counters_t *board_link_counters(void) { return &counters; }

int board_link_is_open(void) { return state != LINK_CLOSED; }
