/*
 * board_regs.h - the registers of QEMU's mps2-an386 (Cortex-M4) the WSP board uses.
 *
 * Addresses from Arm's AN386 application note (the MPS2 FPGA image) and the Cortex-M4
 * architecture (SysTick, NVIC, SCB): the one place they are written down.
 */
#ifndef BOARD_REGS_H
#define BOARD_REGS_H

#include <stdint.h>

#define BOARD_REG(addr) (*(volatile uint32_t *)(addr))

/* Processor clock of the board (SYSCLK): SysTick's clock with CLKSOURCE = 1. */
#define BOARD_CPU_HZ 25000000u

/* CMSDK APB UART0 (the board's serial port to the host). */
#define UART0_BASE 0x40004000u
#define UART0_DATA BOARD_REG(UART0_BASE + 0x00u)
#define UART0_STATE BOARD_REG(UART0_BASE + 0x04u)
#define UART0_CTRL BOARD_REG(UART0_BASE + 0x08u)
#define UART0_INTSTATUS BOARD_REG(UART0_BASE + 0x0Cu) /* write 1s to clear */
#define UART0_BAUDDIV BOARD_REG(UART0_BASE + 0x10u)
#define UART_STATE_TX_FULL 0x01u
#define UART_STATE_RX_FULL 0x02u
#define UART_STATE_TX_OVERRUN 0x04u
#define UART_STATE_RX_OVERRUN 0x08u
#define UART_CTRL_TX_EN 0x01u
#define UART_CTRL_RX_EN 0x02u
#define UART_CTRL_TX_INT_EN 0x04u
#define UART_CTRL_RX_INT_EN 0x08u
#define UART_INT_TX 0x01u
#define UART_INT_RX 0x02u
/* NVIC interrupt numbers of UART0 on AN386 (exceptions 16 + n). */
#define UART0_RX_IRQN 0u
#define UART0_TX_IRQN 1u

/* FPGA IO LEDs: the six solenoid drive lines are shown on them (bit = wsp_hal_set_valves bit). */
#define FPGAIO_LED0 BOARD_REG(0x40028000u)

/* SysTick (ARMv7-M system timer): a 24-bit down counter. */
#define SYST_CSR BOARD_REG(0xE000E010u)
#define SYST_RVR BOARD_REG(0xE000E014u)
#define SYST_CVR BOARD_REG(0xE000E018u)
#define SYST_CSR_ENABLE 0x01u
#define SYST_CSR_TICKINT 0x02u
#define SYST_CSR_CLKSOURCE 0x04u /* 1: processor clock */
#define SYST_CSR_COUNTFLAG 0x10000u
#define SYST_MASK 0x00FFFFFFu

/* NVIC and SCB. */
#define NVIC_ISER0 BOARD_REG(0xE000E100u)
#define SCB_ICSR BOARD_REG(0xE000ED04u)
#define SCB_CPACR BOARD_REG(0xE000ED88u)
#define SCB_ICSR_PENDSTSET 0x04000000u

static inline void board_irq_disable(void) { __asm__ volatile("cpsid i" ::: "memory"); }
static inline void board_irq_enable(void) { __asm__ volatile("cpsie i" ::: "memory"); }
/* Sleep until an interrupt is pending (also with interrupts masked: see board_main.c). */
static inline void board_wait_for_interrupt(void) { __asm__ volatile("wfi" ::: "memory"); }

#endif /* BOARD_REGS_H */
