/*
 * board_link.h - the board's serial link as an slcan adapter would present it: the
 * channel state (closed, open, listen-only), the replies to the commands python-can's
 * `slcan` interface sends (open, bitrate, version, close, ...), received frames handed
 * to the board, the board's frames sent as lines, and the link's counters.
 *
 * Replies: CR when a command is done, BEL when refused (bad state: O when open, S when
 * open, C when closed, a frame when closed; a malformed or unsupported line), as the
 * Lawicel protocol has it. A received frame gets CR (CANable 2 style, no z/Z). After
 * power-on the channel is closed with bitrate S6 (500 kbit/s).
 */
#ifndef BOARD_LINK_H
#define BOARD_LINK_H

#include <stdint.h>

#include "board_service.h"
#include "wsp_hal.h"

typedef struct {
    /* a frame received on an open channel, not a service request */
    void (*on_frame)(const wsp_frame_t *frame);
    /* the host opened the channel (O or L on a closed one: the bus came on), after
     * the CR reply; `listen_only` for L (the board may not transmit) */
    void (*on_open)(int listen_only);
    /* the host closed the channel (C on an open channel), before the CR reply */
    void (*on_close)(void);
    /* a remote frame on a service identifier (board_service.h) */
    void (*on_service)(uint32_t service_id);
} board_link_handlers_t;

typedef struct {
    uint32_t malformed_lines;
    uint32_t unsupported_lines;
    uint32_t refused_commands;
    uint32_t frames_in;
    uint32_t frames_out;
    uint32_t tx_dropped; /* a line that did not fit the transmit ring */
    uint32_t opens;
    uint32_t closes;
} board_link_counters_t;

void board_link_init(const board_link_handlers_t *handlers);

/* Take every byte received so far; handles each complete line in order. */
void board_link_poll(void);

/* Send a frame as a line: 0, or -1 when the channel is not open for transmission
 * (closed or listen-only) or the line does not fit the transmit ring. */
int board_link_send(const wsp_frame_t *frame);

/* The same for the service channel: also when the channel is closed. */
int board_link_send_service(const wsp_frame_t *frame);

const board_link_counters_t *board_link_counters(void);

/* Whether the channel is open (O or L, not closed since). */
int board_link_is_open(void);

#endif /* BOARD_LINK_H */
