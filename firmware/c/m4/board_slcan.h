/*
 * board_slcan.h - the slcan (Lawicel) ASCII line protocol, board side: one received
 * line parsed into a command record, one CAN frame formatted as a line.
 *
 * A line is the bytes before a carriage return (CR, 0x0D). Lines the board knows:
 *   O  open the channel          L  open listen-only      C  close the channel
 *   Sn bitrate n = 0..8          sXXYY  BTR0/BTR1 (hex)    (empty)  no-op
 *   V  hardware/software version N  serial number          F  status flags
 *   tiiil<dd..>  standard data frame    Tiiiiiiiil<dd..>  extended data frame
 *   riiil        standard remote frame  Riiiiiiiil        extended remote frame
 * with iii/iiiiiiii the identifier and l the data length (0..8) in hex digits (either
 * case), dd two hex digits per data byte, exactly l of them. Anything else, or a line
 * longer than BOARD_SLCAN_MTU, is MALFORMED; a well-formed letter the board does not
 * implement (Lawicel's M, m, Z, X, W, P, A, U, Q, v and the CAN FD letters) is
 * UNSUPPORTED. The replies (CR for done, BEL 0x07 for refused) are the link's
 * (board_link.c); nothing here keeps state.
 */
#ifndef BOARD_SLCAN_H
#define BOARD_SLCAN_H

#include <stdint.h>

#include "wsp_hal.h"

/* The longest line: an extended frame with 8 bytes and a 4-digit timestamp, plus CR. */
#define BOARD_SLCAN_MTU 31u

typedef enum {
    SLCAN_EMPTY = 0,
    SLCAN_OPEN,
    SLCAN_LISTEN,
    SLCAN_CLOSE,
    SLCAN_BITRATE, /* arg: the n of Sn */
    SLCAN_BTR,     /* arg: BTR0 << 8 | BTR1 */
    SLCAN_VERSION,
    SLCAN_SERIAL,
    SLCAN_STATUS,
    SLCAN_FRAME, /* frame */
    SLCAN_UNSUPPORTED,
    SLCAN_MALFORMED
} board_slcan_kind_t;

typedef struct {
    board_slcan_kind_t kind;
    uint32_t arg;
    wsp_frame_t frame;
} board_slcan_line_t;

/* Parse one line (without its CR). */
void board_slcan_parse(const char *line, uint32_t len, board_slcan_line_t *out);

/* Format a classic frame (data or remote, standard or extended id) with its CR into
 * out[BOARD_SLCAN_MTU]; returns the number of bytes. */
uint32_t board_slcan_format(const wsp_frame_t *f, char *out);

#endif /* BOARD_SLCAN_H */
