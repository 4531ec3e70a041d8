/*
 * board_main.c - the WSP board on mps2-an386: the same core and glue as the host C
 * firmware (wsp_core.c, wsp_board.c, the generated codecs), reached through the
 * slcan link on UART0.
 *
 * Tick source, fixed at build (BOARD_LOCKSTEP):
 * - lockstep (1): a tick on each Sync frame, in the order the lines arrive (readings
 *   before the Sync are in that tick, readings after it in the next), as the Python
 *   firmware process does;
 * - realtime (0): a tick on each SysTick period (the calibration's tick, 100 ms) while
 *   the channel is open (a closed channel is a CAN controller not yet bus-on); periods
 *   the main loop could not take before the next one are counted as overruns and
 *   skipped.
 * BOARD_CONTROLLER (WSP_BOARD_CONTROLLER_ON or _OFF) is fixed at build too.
 *
 * The main loop sleeps (WFI) until an interrupt: a received byte or a SysTick period.
 * Interrupts are masked between the last check and WFI, so a wake-up cannot be lost
 * (WFI wakes on a pending interrupt also with PRIMASK set).
 */
#include <stdint.h>
#include <string.h>

#include "board_clock.h"
#include "board_link.h"
#include "board_regs.h"
#include "board_service.h"
#include "board_slcan.h"
#include "board_uart.h"
#include "wsp_board.h"
#include "wsp_board_facts.h"
#include "wsp_calibration.h"

#ifndef BOARD_LOCKSTEP
#error "build with -DBOARD_LOCKSTEP=1 (tick on Sync) or 0 (tick on SysTick)"
#endif
#ifndef BOARD_CONTROLLER
#define BOARD_CONTROLLER WSP_BOARD_CONTROLLER_ON
#endif

#define N_COUNTERS (BOARD_SERVICE_N_LINK + WSP_REJECT_KINDS + WSP_N_FAULT_BITS)
#define COUNTERS_IDLE 0xFFFFFFFFu

static wsp_board_t board;
static board_clock_calibration_t calibration;
static uint8_t profile_on;
static uint32_t overruns;

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void send_service(uint32_t id, uint32_t a, uint32_t b)
{
    wsp_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.dlc = 8u;
    f.flags = WSP_FRAME_EXTENDED;
    put_u32(f.data, a);
    put_u32(f.data + 4, b);
    (void)board_link_send_service(&f);
}

/* One tick, measured in SysTick counts; `period_start` is the count at which the
 * tick's SysTick period began (realtime), or the tick's own start (lockstep). */
static void run_tick(int lockstep, uint16_t sync_tick, uint64_t period_start)
{
    uint64_t t0 = board_clock_counts();
    if (lockstep) {
        (void)wsp_board_tick_at(&board, sync_tick);
    } else {
        (void)wsp_board_tick(&board);
    }
    uint64_t t1 = board_clock_counts();
    if (profile_on) {
        send_service(BOARD_SERVICE_PROFILE_ID, (uint32_t)(t1 - t0), (uint32_t)(t0 - period_start));
    }
    board_uart_kick();
}

static void on_frame(const wsp_frame_t *frame)
{
    uint16_t sync_tick = 0u;
    wsp_board_rx_t rx = wsp_board_on_frame(&board, frame, &sync_tick);
    if (BOARD_LOCKSTEP && rx == WSP_BOARD_RX_SYNC) {
        run_tick(1, sync_tick, board_clock_counts());
    }
}

/* The glue powers up when the bus first comes on (the host's first O or L): its
 * power-up diagnostics are frames, and a closed channel is a CAN controller not yet
 * bus-on, so sent before they could only fail. Ticks need an open channel in both
 * tick sources, so this runs before the first tick. The emulated board has no
 * non-volatile memory: factors of 1, NvmLoad NO_NVM (a real board reads its record
 * and passes WSP_BOARD_NVM_RECORD). A later open (after C) is the same powered
 * board's bus coming back: no second power-up. */
static uint8_t powered_up;

static void on_open(int listen_only)
{
    (void)listen_only; /* listen-only: the pair is counted in send_errors */
    if (!powered_up) {
        powered_up = 1u;
        (void)wsp_board_power_up(&board, WSP_NVM_NO_NVM, NULL, 0);
        board_uart_kick();
    }
}

static void on_close(void) { wsp_board_safe_state(&board); }

/* Counters still to send of a COUNTERS answer: sent as the transmit ring has room
 * (the whole answer is larger than the ring). */
static uint32_t counters_next = COUNTERS_IDLE;

static uint32_t counter_value(uint32_t index)
{
    const board_link_counters_t *c = board_link_counters();
    const uint32_t link[BOARD_SERVICE_N_LINK] = {
        c->malformed_lines, c->unsupported_lines, c->refused_commands, board_uart_rx_overruns(),
        c->frames_in,       c->frames_out,        c->tx_dropped,       board.ticks,
        board.send_errors,  overruns,             c->opens,            c->closes,
    };
    if (index < BOARD_SERVICE_N_LINK) {
        return link[index];
    }
    index -= BOARD_SERVICE_N_LINK;
    if (index < WSP_REJECT_KINDS) {
        return board.rejected[index];
    }
    return board.core.v.fault_count[index - WSP_REJECT_KINDS];
}

static void pump_counters(void)
{
    while (counters_next != COUNTERS_IDLE && board_uart_tx_space() >= BOARD_SLCAN_MTU) {
        if (counters_next < N_COUNTERS) {
            send_service(BOARD_SERVICE_COUNTERS_ID, counters_next, counter_value(counters_next));
            counters_next++;
        } else {
            send_service(BOARD_SERVICE_COUNTERS_ID, BOARD_SERVICE_END_INDEX, N_COUNTERS);
            counters_next = COUNTERS_IDLE;
        }
    }
}

static void on_service(uint32_t id)
{
    if (id == BOARD_SERVICE_COUNTERS_ID) {
        counters_next = 0u;
        pump_counters();
    } else if (id == BOARD_SERVICE_PROFILE_ID) {
        profile_on = 1u;
    } else if (id == BOARD_SERVICE_CALIBRATION_ID) {
        /* the block's length with the counts: the host needs no copy of it */
        send_service(id, BOARD_CLOCK_CALIB_NOPS | ((calibration.overhead_counts & 0xFFFFu) << 16),
                     calibration.nops_counts);
    }
    board_uart_kick();
}

static const board_link_handlers_t handlers = {on_frame, on_open, on_close, on_service};

int main(void)
{
    static const wsp_core_consts_t cal = WSP_CALIBRATION_CONSTS;
    board_clock_init((uint32_t)cal.tick_us);
    board_uart_init();
    wsp_board_init(&board, &cal, BOARD_CONTROLLER); /* powered up in on_open */
    calibration = board_clock_calibrate();
    board_link_init(&handlers);
    for (;;) {
        board_link_poll();
        if (!BOARD_LOCKSTEP) {
            uint32_t due = board_clock_take_ticks();
            if (due && board_link_is_open()) { /* a closed channel is a bus not yet on */
                overruns += due - 1u;
                run_tick(0, 0u, board_clock_period_start());
            }
        }
        pump_counters();
        board_uart_kick();
        board_irq_disable();
        if (!board_uart_rx_pending() && (BOARD_LOCKSTEP || !board_clock_tick_pending())) {
            board_wait_for_interrupt();
        }
        board_irq_enable();
    }
}
