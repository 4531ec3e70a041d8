/*
 * board_uart.h - UART0 of the board (CMSDK APB UART), interrupt driven, with a receive
 * and a transmit ring in RAM.
 *
 * The receive interrupt moves each byte into the receive ring (a byte that finds the
 * ring full is dropped and counted: an overrun). The transmit side takes whole lines
 * (board_uart_write queues all of a line or none of it) and the transmit interrupt
 * sends them byte by byte once board_uart_kick started it. The baud rate matters on a
 * real board only: QEMU's UART moves bytes as fast as the host takes them.
 */
#ifndef BOARD_UART_H
#define BOARD_UART_H

#include <stdint.h>

#define BOARD_UART_BAUD 115200u
#define BOARD_UART_RX_RING 512u /* power of two */
#define BOARD_UART_TX_RING 1024u /* power of two */

void board_uart_init(void);

/* Next received byte, or -1 when the receive ring is empty. Main loop only. */
int board_uart_getc(void);

/* Queue `len` bytes; returns 0, or -1 (nothing queued) when they do not fit. */
int board_uart_write(const char *bytes, uint32_t len);

/* Bytes the transmit ring can take now. */
uint32_t board_uart_tx_space(void);

/* Start the transmit interrupt on what is queued (no-op when it runs already). */
void board_uart_kick(void);

/* Whether anything waits in the receive ring. */
int board_uart_rx_pending(void);

/* Bytes dropped by the receive interrupt for a full ring, since boot. */
uint32_t board_uart_rx_overruns(void);

void board_uart_rx_isr(void);
void board_uart_tx_isr(void);

#endif /* BOARD_UART_H */
