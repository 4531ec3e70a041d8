/*
 * Fault and status bits of wsp_core_outputs_t.faults (firmware/faults.py, which says
 * what each one means and what the core does about it).  Bits 0..15 go in the
 * WspStatus frame; bits 16..31 name the wheelset or bogie of a latched fault.
 * tests/test_port_headers.py checks every value here against firmware/faults.py.
 */
#ifndef WSP_FAULTS_H
#define WSP_FAULTS_H

#define WSP_NOT_READY 0x00000001u
#define WSP_INPUT_INVALID 0x00000002u
#define WSP_INPUT_RANGE 0x00000004u
#define WSP_WHEEL_RESEEDED 0x00000008u
#define WSP_NO_VALID_WHEEL 0x00000010u
#define WSP_SATURATED 0x00000020u
#define WSP_WIDTH_VIOLATION 0x00000040u
#define WSP_WHEEL_STALE 0x00000080u
#define WSP_WHEEL_INVALID_SHIFT 8
#define WSP_WHEEL_INVALID_0 0x00000100u /* << j: wheelset j unusable this tick */
#define WSP_WHEEL_INVALID_MASK 0x00003f00u
#define WSP_WHEEL_IMPLAUSIBLE 0x00004000u
#define WSP_SAFETY_TIMER 0x00008000u
#define WSP_WHEEL_FAULTY_SHIFT 16
#define WSP_WHEEL_FAULTY_0 0x00010000u /* << j: wheelset j judged faulty (latched) */
#define WSP_WHEEL_FAULTY_MASK 0x003f0000u
#define WSP_BOGIE_INHIBITED_SHIFT 22
#define WSP_BOGIE_INHIBITED_0 0x00400000u /* << b: bogie b inhibited (latched) */
#define WSP_BOGIE_INHIBITED_MASK 0x01c00000u
#define WSP_WHEEL_JUMP 0x10000000u
#define WSP_WHEEL_ZERO 0x20000000u
#define WSP_WHEEL_NO_RECOVERY 0x40000000u
#define WSP_STATUS_MASK 0x0000ffffu

#endif /* WSP_FAULTS_H */
