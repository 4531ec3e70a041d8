/*
 * Linker script of the WSP board image on QEMU's mps2-an386 (Cortex-M4, FPGA image
 * AN386): code, read-only data and the initial values of .data in "flash" (SSRAM1 from
 * 0x00000000), .data, .bss and the stack in RAM (SSRAM2/3 from 0x20000000).
 *
 * Unlike the semihosting vector-test image (mps2_an386.ld), this one is laid out as a
 * real MCU's: .data has its load address in flash and board_startup.c copies it to RAM
 * and zeroes .bss before main; the initial stack pointer is the vector table's first
 * word. The regions are cut to the size of a small MCU (256 KiB flash, 64 KiB RAM) so
 * that an image that would not fit one fails to link.
 */
ENTRY(board_reset_handler)

MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 256K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 64K
}

BOARD_STACK_BYTES = 4K;

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    .data :
    {
        . = ALIGN(4);
        __data_start__ = .;
        *(.data*)
        . = ALIGN(4);
        __data_end__ = .;
    } > RAM AT > FLASH
    __data_load__ = LOADADDR(.data);

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        __bss_start__ = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end__ = .;
    } > RAM

    .stack (NOLOAD) :
    {
        . = ALIGN(8);
        __stack_limit__ = .;
        . += BOARD_STACK_BYTES;
        __stack_top__ = .;
    } > RAM

    /DISCARD/ : { *(.ARM.attributes) *(.comment) }
}
