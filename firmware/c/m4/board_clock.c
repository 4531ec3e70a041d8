/*
 * board_clock.c - SysTick as the monotonic clock and the 10 Hz tick (board_clock.h).
 */
#include "board_clock.h"

#include "board_regs.h"

#define BOARD_STR_(x) #x
#define BOARD_STR(x) BOARD_STR_(x)

static uint32_t period_counts;      /* SysTick counts per tick period */
static volatile uint32_t periods;    /* SysTick wraps since boot */
static volatile uint32_t tick_due;   /* periods not yet taken by the main loop */

void board_clock_init(uint32_t period_us)
{
    uint32_t counts = period_us * BOARD_COUNTS_PER_US;
    if (counts == 0u || counts > SYST_MASK + 1u) { /* beyond the 24-bit counter */
        counts = SYST_MASK + 1u;
    }
    period_counts = counts;
    SYST_RVR = counts - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}

void board_systick_isr(void)
{
    periods++;
    tick_due++;
}

uint64_t board_clock_counts(void)
{
    uint32_t p0, p1, cvr;
    do { /* a wrap between the two reads shows as a changed period count */
        p0 = periods;
        cvr = SYST_CVR & SYST_MASK;
        p1 = periods;
    } while (p0 != p1);
    return (uint64_t)p0 * period_counts + (period_counts - 1u - cvr);
}

uint32_t board_clock_take_ticks(void)
{
    board_irq_disable();
    uint32_t due = tick_due;
    tick_due = 0u;
    board_irq_enable();
    return due;
}

int board_clock_tick_pending(void) { return tick_due != 0u; }

uint64_t board_clock_period_start(void) { return (uint64_t)periods * period_counts; }

__attribute__((noinline)) static void nops(void)
{
    __asm__ volatile(".rept " BOARD_STR(BOARD_CLOCK_CALIB_NOPS) "\n\tnop\n\t.endr" ::: "memory");
}

__attribute__((noinline)) static void empty(void) { __asm__ volatile("" ::: "memory"); }

board_clock_calibration_t board_clock_calibrate(void)
{
    board_clock_calibration_t cal;
    uint64_t t0 = board_clock_counts();
    empty();
    uint64_t t1 = board_clock_counts();
    nops();
    uint64_t t2 = board_clock_counts();
    cal.overhead_counts = (uint32_t)(t1 - t0);
    cal.nops_counts = (uint32_t)(t2 - t1);
    return cal;
}
