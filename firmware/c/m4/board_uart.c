/*
 * board_uart.c - the CMSDK APB UART0 driver (see board_uart.h).
 *
 * Single producer, single consumer rings: the receive ring is written by the receive
 * interrupt only and read by the main loop only; the transmit ring the other way round.
 * Head and tail are free-running 32-bit counters (index = counter & (size - 1)).
 */
#include "board_uart.h"

#include "board_regs.h"

static volatile uint8_t rx_ring[BOARD_UART_RX_RING];
static volatile uint32_t rx_head; /* written by the ISR */
static volatile uint32_t rx_tail; /* written by the main loop */
static volatile uint32_t rx_overruns;

static volatile uint8_t tx_ring[BOARD_UART_TX_RING];
static volatile uint32_t tx_head; /* written by the main loop */
static volatile uint32_t tx_tail; /* written by the ISR */

void board_uart_init(void)
{
    UART0_BAUDDIV = BOARD_CPU_HZ / BOARD_UART_BAUD;
    UART0_CTRL = UART_CTRL_TX_EN | UART_CTRL_RX_EN | UART_CTRL_TX_INT_EN | UART_CTRL_RX_INT_EN;
    UART0_INTSTATUS = UART_INT_TX | UART_INT_RX;
    NVIC_ISER0 = (1u << UART0_RX_IRQN) | (1u << UART0_TX_IRQN);
}

void board_uart_rx_isr(void)
{
    UART0_INTSTATUS = UART_INT_RX;
    while (UART0_STATE & UART_STATE_RX_FULL) {
        uint8_t byte = (uint8_t)UART0_DATA;
        uint32_t head = rx_head;
        if (head - rx_tail < BOARD_UART_RX_RING) {
            rx_ring[head & (BOARD_UART_RX_RING - 1u)] = byte;
            rx_head = head + 1u;
        } else {
            rx_overruns++;
        }
    }
    if (UART0_STATE & UART_STATE_RX_OVERRUN) { /* the UART's own holding register */
        UART0_STATE = UART_STATE_RX_OVERRUN;
        rx_overruns++;
    }
}

/* Fill the UART while it takes bytes (one at a time on a real CMSDK UART, whose
 * transmit holding register is one byte; QEMU's empties it at once). Interrupts
 * masked or in the transmit interrupt. */
static void tx_fill(void)
{
    uint32_t tail = tx_tail;
    while (tail != tx_head && !(UART0_STATE & UART_STATE_TX_FULL)) {
        UART0_DATA = tx_ring[tail & (BOARD_UART_TX_RING - 1u)];
        tail++;
    }
    tx_tail = tail;
}

void board_uart_tx_isr(void)
{
    UART0_INTSTATUS = UART_INT_TX;
    tx_fill();
}

int board_uart_getc(void)
{
    uint32_t tail = rx_tail;
    if (tail == rx_head) {
        return -1;
    }
    int byte = rx_ring[tail & (BOARD_UART_RX_RING - 1u)];
    rx_tail = tail + 1u;
    return byte;
}

int board_uart_rx_pending(void) { return rx_tail != rx_head; }

uint32_t board_uart_rx_overruns(void) { return rx_overruns; }

int board_uart_write(const char *bytes, uint32_t len)
{
    uint32_t head = tx_head;
    if (len > BOARD_UART_TX_RING - (head - tx_tail)) {
        return -1;
    }
    for (uint32_t i = 0; i < len; i++) {
        tx_ring[(head + i) & (BOARD_UART_TX_RING - 1u)] = (uint8_t)bytes[i];
    }
    tx_head = head + len;
    return 0;
}

uint32_t board_uart_tx_space(void) { return BOARD_UART_TX_RING - (tx_head - tx_tail); }

void board_uart_kick(void)
{
    board_irq_disable();
    tx_fill(); /* the transmit interrupt goes on from there */
    board_irq_enable();
}
