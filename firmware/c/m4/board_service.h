/*
 * board_service.h - the board's service channel on its serial link: what the host
 * asks with a remote frame (slcan `R`, extended identifier) and the board answers
 * with data frames on the same identifier. The identifiers are outside the DBC's
 * (all 11-bit) and the HIL bridge (hil/pil/) never puts them on the CAN bus: they
 * are the link's, like an adapter's own commands. hil/pil/service.py reads the
 * identifiers and the counter names from this file.
 *
 * BOARD_SERVICE_COUNTERS_ID: one frame per counter, data = index (u8), 3 zero bytes,
 *   value (u32, little endian), in index order; then index 0xFF with the number of
 *   counters as value. Index i < BOARD_SERVICE_N_LINK is BOARD_SERVICE_LINK_NAMES[i];
 *   then the glue's reject counters (wsp_board_reject_t order), then the core's fault
 *   onset counters (bit 0..31).
 * BOARD_SERVICE_PROFILE_ID: turns the tick profile on. After each tick the board
 *   then sends data = SysTick counts the tick took (u32), counts from the start of
 *   the SysTick period to the start of the tick (u32; the realtime wake-up latency).
 * BOARD_SERVICE_CALIBRATION_ID: data = the number of nops of the calibration block
 *   (u16), the counts of an empty measurement (u16) and of the block (u32), taken at
 *   boot: counts per instruction under QEMU's -icount.
 */
#ifndef BOARD_SERVICE_H
#define BOARD_SERVICE_H

#define BOARD_SERVICE_COUNTERS_ID 0x1FFFFF00u
#define BOARD_SERVICE_PROFILE_ID 0x1FFFFF01u
#define BOARD_SERVICE_CALIBRATION_ID 0x1FFFFF02u
#define BOARD_SERVICE_END_INDEX 0xFFu

/* The link's own counters, in index order. */
#define BOARD_SERVICE_LINK_NAMES                                                          \
    {                                                                                     \
        "malformed_lines", "unsupported_lines", "refused_commands", "rx_overruns",        \
            "frames_in", "frames_out", "tx_dropped", "ticks", "send_errors", "overruns",  \
            "opens", "closes"                                                             \
    }
#define BOARD_SERVICE_N_LINK 12u

#endif /* BOARD_SERVICE_H */
