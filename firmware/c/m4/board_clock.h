/*
 * board_clock.h - SysTick: the board's monotonic clock and its 10 Hz tick.
 *
 * SysTick runs on the processor clock (BOARD_CPU_HZ, 25 MHz) with a reload of one
 * tick period (the calibration's, 100 ms; at most 2^24 counts, 671 ms); its interrupt
 * counts periods. The monotonic count is
 * periods * reload + the counter's progress in the current period: one count = 40 ns
 * of board time. In realtime builds the interrupt also raises the tick flag the main
 * loop waits for; in lockstep builds the tick comes from Sync and the flag is unused.
 *
 * Under QEMU with -icount shift=N the board's time advances by 2^N ns per executed
 * instruction, so a difference of counts is a count of instructions (calibrated at
 * boot, see board_clock_calibrate); without -icount it follows the host's clock.
 */
#ifndef BOARD_CLOCK_H
#define BOARD_CLOCK_H

#include <stdint.h>

#include "board_regs.h"

#define BOARD_COUNTS_PER_US (BOARD_CPU_HZ / 1000000u)
#define BOARD_CLOCK_CALIB_NOPS 200

void board_clock_init(uint32_t period_us);

/* SysTick counts since boot (40 ns each). Call with interrupts enabled. */
uint64_t board_clock_counts(void);

/* Tick periods begun since the previous call (0 if none): more than 1 means the main
 * loop missed some. */
uint32_t board_clock_take_ticks(void);

/* Whether a tick period has begun that board_clock_take_ticks has not taken. */
int board_clock_tick_pending(void);

/* The count at which the current SysTick period began. */
uint64_t board_clock_period_start(void);

/* Counts of an empty measurement (overhead) and of BOARD_CLOCK_CALIB_NOPS nops. */
typedef struct {
    uint32_t overhead_counts;
    uint32_t nops_counts;
} board_clock_calibration_t;
board_clock_calibration_t board_clock_calibrate(void);

void board_systick_isr(void);

#endif /* BOARD_CLOCK_H */
