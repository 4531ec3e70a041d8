/*
 * wsp_board_nvm.h - the learned wheel factors' record in non-volatile memory, as
 * firmware/nvm.py writes and reads it (the C twin: tests/test_port_board.py holds the
 * two to each other on every outcome):
 *
 *     offset  size  field
 *     0       4     magic "WSPF"
 *     4       2     version, uint16
 *     6       2     count, uint16 = the number of wheelsets
 *     8       4*n   wheel_factor[j], int32, the core's format
 *     8+4n    4     CRC-32 (IEEE 802.3, zlib's crc32) of bytes 0..8+4n-1
 *     all little-endian.
 *
 * Where the record is kept is the board's: a flash sector, an EEPROM, a file (the
 * Linux process). The glue never does the I/O: the board reads the record at power
 * up and hands the bytes to wsp_board_power_up (wsp_board.h); it writes the record
 * wsp_board_nvm_record gives whenever wsp_board_t.nvm_save_due is set, and at a
 * controlled shutdown.
 */
#ifndef WSP_BOARD_NVM_H
#define WSP_BOARD_NVM_H

#include <stddef.h>
#include <stdint.h>

#include "wsp_core.h"

#define WSP_NVM_RECORD_BYTES (8u + 4u * WSP_N_WHEELSETS + 4u)

/* CRC-32/ISO-HDLC (zlib.crc32). */
uint32_t wsp_nvm_crc32(const uint8_t *data, size_t length);

/* The record of `factors`; returns its length (WSP_NVM_RECORD_BYTES). */
size_t wsp_nvm_encode(const int32_t factors[WSP_N_WHEELSETS], uint8_t out[WSP_NVM_RECORD_BYTES]);

/* Check a record; on success copy its factors out. Returns the NvmLoad code of the
 * outcome (wsp_wire.h WSP_NVM_*: LOADED, TRUNCATED, BAD_FORMAT, BAD_VERSION, BAD_CRC),
 * decided in firmware/nvm.py's order. */
uint8_t wsp_nvm_decode(const uint8_t *data, size_t length, int32_t factors[WSP_N_WHEELSETS]);

#endif /* WSP_BOARD_NVM_H */
