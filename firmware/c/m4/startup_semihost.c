/*
 * Start-up of the semihosted Cortex-M4 images (QEMU mps2-an386): the vector table, a
 * reset handler that enters newlib's rdimon _start (which sets up the stack and heap
 * from semihosting, zeroes .bss, builds argv from QEMU's -append and calls main), and
 * fault handlers that end the run with exit status 3 (QEMU's exit status), so a
 * fault is a failed test rather than a hang.  No interrupt is enabled.
 */
#include <stdint.h>
#include <stdlib.h>

extern void _start(void);

void wsp_reset_handler(void);
void wsp_fault_handler(void);

void wsp_reset_handler(void)
{
    _start();
    exit(4); /* _start returned: cannot happen */
}

void wsp_fault_handler(void)
{
    _Exit(3);
}

typedef void (*wsp_vector_t)(void);

#define INITIAL_SP 0x20400000u /* top of RAM; rdimon replaces it */

__attribute__((section(".vectors"), used)) const wsp_vector_t wsp_vectors[16] = {
    (wsp_vector_t)INITIAL_SP,
    wsp_reset_handler,
    wsp_fault_handler, /* NMI */
    wsp_fault_handler, /* HardFault */
    wsp_fault_handler, /* MemManage */
    wsp_fault_handler, /* BusFault */
    wsp_fault_handler, /* UsageFault */
    0, 0, 0, 0,
    wsp_fault_handler, /* SVCall */
    wsp_fault_handler, /* DebugMonitor */
    0,
    wsp_fault_handler, /* PendSV */
    wsp_fault_handler, /* SysTick (never enabled as an interrupt) */
};
