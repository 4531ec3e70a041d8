/*
 * board_hal.c - wsp_hal.h on the mps2-an386 board: CAN frames are lines of the slcan
 * link on UART0 (board_link.c), the six solenoid drive lines are FPGA IO LED bits,
 * the monotonic clock is SysTick's count (board_clock.c). The emulated board has no
 * solenoid output stage to end a valve pulse: it keeps the pulses of the command the
 * LEDs show (a real board's stage starts a timer per bogie there, which puts the bogie
 * to hold when it runs out); on the bench the plant's valve driver ends them from
 * ValveCommand's PulseN.
 */
#include "wsp_hal.h"

#include <string.h>

#include "board_clock.h"
#include "board_link.h"
#include "board_regs.h"

int wsp_hal_send(const wsp_frame_t *frame)
{
    return board_link_send(frame) == 0 ? 0 : WSP_HAL_SEND_FAILED;
}

void wsp_hal_set_valves(uint8_t bits) { FPGAIO_LED0 = bits; }

static uint8_t valve_pulse_ms[WSP_N_BOGIES]; /* of the command on the LEDs */

void wsp_hal_valve_pulses(const uint8_t pulse_ms[WSP_N_BOGIES])
{
    memcpy(valve_pulse_ms, pulse_ms, sizeof valve_pulse_ms);
}

uint64_t wsp_hal_monotonic_us(void) { return board_clock_counts() / BOARD_COUNTS_PER_US; }
