/*
 * Cortex-M4 measurement of every step of the vector runner, printed at the end:
 *
 * - instructions: SysTick (SYST_CVR, a 24-bit down counter on the processor clock)
 *   read before and after the call.  QEMU has no cycle counter; run it with
 *   `-icount shift=N` so that its virtual clock, and with it SysTick, advances by a
 *   fixed amount per executed instruction.  Calibrated at start: an empty measurement
 *   (the overhead) and one of a block of CALIB_NOPS nops give ticks per instruction.
 *   These are instructions, not cycles of a real M4 (no wait states, no pipeline).
 * - stack: the words below the caller's stack pointer are painted before the call and
 *   the deepest overwritten one found after it (libgcc helpers included, which
 *   -fstack-usage does not see).
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wsp_measure.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MASK 0x00FFFFFFu
#define PAINT 0xA5C3E1F7u
#define PAINT_WORDS 1024u /* 4 KiB below the caller */
#define MAX_STEPS 4096u
#define CALIB_NOPS 1000u

static uint32_t ticks_of_step[MAX_STEPS];
static uint32_t n_steps;
static uint32_t overhead_ticks;
static uint32_t ticks_per_kilo_nops;
static uint32_t worst_stack_bytes;
static int started;

static inline uint32_t sp_now(void)
{
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

static uint32_t elapsed(uint32_t t0, uint32_t t1)
{
    return (t0 - t1) & SYST_MASK; /* down counter */
}

__attribute__((noinline)) static void start_systick(void)
{
    SYST_CSR = 0;
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
    {
        uint32_t t0 = SYST_CVR;
        uint32_t t1 = SYST_CVR;
        overhead_ticks = elapsed(t0, t1);
        t0 = SYST_CVR;
        __asm__ volatile(".rept 1000\n\tnop\n\t.endr");
        t1 = SYST_CVR;
        ticks_per_kilo_nops = elapsed(t0, t1) - overhead_ticks;
    }
    started = 1;
}

__attribute__((noinline)) void wsp_measured_step(wsp_core_state_t *st,
                                                 const wsp_core_inputs_t *in,
                                                 wsp_core_outputs_t *out)
{
    uint32_t sp;
    uint32_t *bottom;
    uint32_t i;
    uint32_t t0;
    uint32_t t1;
    if (!started) {
        start_systick();
    }
    sp = sp_now();
    bottom = (uint32_t *)(sp - 4u * PAINT_WORDS);
    for (i = 0; i < PAINT_WORDS; i++) {
        bottom[i] = PAINT;
    }
    t0 = SYST_CVR;
    wsp_core_step(st, in, out);
    t1 = SYST_CVR;
    for (i = 0; i < PAINT_WORDS && bottom[i] == PAINT; i++) {
    }
    if (sp - (uint32_t)(uintptr_t)&bottom[i] > worst_stack_bytes) {
        worst_stack_bytes = sp - (uint32_t)(uintptr_t)&bottom[i];
    }
    if (n_steps < MAX_STEPS) {
        ticks_of_step[n_steps] = elapsed(t0, t1) - overhead_ticks;
        n_steps++;
    }
}

/* Instructions of a tick count, to the nearest. */
static uint32_t instructions(uint32_t ticks)
{
    return (uint32_t)(((uint64_t)ticks * CALIB_NOPS + ticks_per_kilo_nops / 2u) /
                      ticks_per_kilo_nops);
}

static int cmp_u32(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a;
    uint32_t y = *(const uint32_t *)b;
    return (x > y) - (x < y);
}

void wsp_measure_report(void)
{
    uint32_t worst;
    uint32_t median;
    if (n_steps == 0u || ticks_per_kilo_nops == 0u) {
        printf("measure: no steps (or SysTick does not advance: run QEMU with -icount)\n");
        return;
    }
    qsort(ticks_of_step, n_steps, sizeof ticks_of_step[0], cmp_u32);
    worst = ticks_of_step[n_steps - 1u];
    median = ticks_of_step[n_steps / 2u];
    printf("measure: steps=%" PRIu32 " ticks_per_%u_nops=%" PRIu32 " overhead_ticks=%" PRIu32
           "\n",
           n_steps, CALIB_NOPS, ticks_per_kilo_nops, overhead_ticks);
    printf("measure: instructions_per_step median=%" PRIu32 " worst=%" PRIu32
           " min=%" PRIu32 "\n",
           instructions(median), instructions(worst), instructions(ticks_of_step[0]));
    printf("measure: stack_bytes worst=%" PRIu32 "\n", worst_stack_bytes);
}
