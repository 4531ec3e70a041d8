/*
 * board_startup.c - reset and exception vectors of the WSP board image (mps2-an386).
 *
 * No semihosting and no C library start-up: the vector table's first word is the
 * initial stack pointer, the reset handler copies .data from its load address in flash,
 * zeroes .bss, enables the FPU when the image is built for one, and calls main.
 *
 * A fault (HardFault, MemManage, BusFault, UsageFault, NMI) drives every solenoid
 * de-energised (fill: brakes applied) and parks the CPU with interrupts masked. The
 * board then stops answering, and the valve drivers fall back to fill by themselves
 * once its commands stop, as for any board that hangs.
 */
#include <stdint.h>

#include "board_regs.h"
#include "board_uart.h"
#include "board_clock.h"

extern uint32_t __data_start__, __data_end__, __data_load__;
extern uint32_t __bss_start__, __bss_end__;
extern uint32_t __stack_top__;

int main(void);
void board_reset_handler(void);

__attribute__((noreturn)) static void board_fault_handler(void)
{
    board_irq_disable();
    FPGAIO_LED0 = 0u; /* solenoids de-energised */
    for (;;) {
        board_wait_for_interrupt();
    }
}

void board_reset_handler(void)
{
    const uint32_t *src = &__data_load__;
    for (uint32_t *dst = &__data_start__; dst < &__data_end__;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &__bss_start__; dst < &__bss_end__;) {
        *dst++ = 0u;
    }
#if defined(__ARM_FP)
    SCB_CPACR |= 0xFu << 20; /* CP10 and CP11: full access */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    (void)main();
    board_fault_handler(); /* main never returns; if it did, stop safe */
}

typedef void (*board_vector_t)(void);

/* Exceptions 1..15, then the external interrupts up to UART0 TX (IRQ 1). */
__attribute__((section(".vectors"), used)) static const board_vector_t board_vectors[18] = {
    (board_vector_t)(uintptr_t)&__stack_top__, /* initial SP */
    board_reset_handler,
    board_fault_handler, /* NMI */
    board_fault_handler, /* HardFault */
    board_fault_handler, /* MemManage */
    board_fault_handler, /* BusFault */
    board_fault_handler, /* UsageFault */
    0, 0, 0, 0,          /* reserved */
    board_fault_handler, /* SVCall: unused */
    0, 0,                /* debug monitor, reserved */
    board_fault_handler, /* PendSV: unused */
    board_systick_isr,
    board_uart_rx_isr, /* IRQ 0: UART0 RX */
    board_uart_tx_isr, /* IRQ 1: UART0 TX */
};
