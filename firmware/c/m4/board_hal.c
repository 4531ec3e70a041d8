/*
 * board_hal.c - wsp_hal.h on the mps2-an386 board: CAN frames are lines of the slcan
 * link on UART0 (board_link.c), the six solenoid drive lines are FPGA IO LED bits,
 * the monotonic clock is SysTick's count (board_clock.c).
 */
#include "wsp_hal.h"

#include "board_clock.h"
#include "board_link.h"
#include "board_regs.h"

int wsp_hal_send(const wsp_frame_t *frame)
{
    return board_link_send(frame) == 0 ? 0 : WSP_HAL_SEND_FAILED;
}

void wsp_hal_set_valves(uint8_t bits) { FPGAIO_LED0 = bits; }

uint64_t wsp_hal_monotonic_us(void) { return board_clock_counts() / BOARD_COUNTS_PER_US; }
