/*
 * Linker script of the Cortex-M4 images on QEMU's mps2-an386 board (MPS2 FPGA image
 * AN386): code and read-only data from 0x00000000 (4 MiB SSRAM1, the "flash"), data,
 * bss and the newlib heap from 0x20000000 (4 MiB SSRAM2/3).
 *
 * QEMU loads the ELF's .data straight into RAM, and newlib's rdimon crt0 (_start, via
 * the reset vector) does not copy it from flash: a real board's start-up must copy
 * .data (load address in flash) and zero .bss before main.  Under semihosting rdimon
 * takes the stack pointer and the heap from the debugger's heap-info call, not from
 * __stack below or the vector table.
 */
ENTRY(wsp_reset_handler)

MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text*)
        KEEP(*(.init))
        KEEP(*(.fini))
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH

    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
    .ARM.exidx :
    {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > FLASH

    .preinit_array :
    {
        PROVIDE_HIDDEN(__preinit_array_start = .);
        KEEP(*(.preinit_array*))
        PROVIDE_HIDDEN(__preinit_array_end = .);
    } > FLASH
    .init_array :
    {
        PROVIDE_HIDDEN(__init_array_start = .);
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array*))
        PROVIDE_HIDDEN(__init_array_end = .);
    } > FLASH
    .fini_array :
    {
        PROVIDE_HIDDEN(__fini_array_start = .);
        KEEP(*(SORT(.fini_array.*)))
        KEEP(*(.fini_array*))
        PROVIDE_HIDDEN(__fini_array_end = .);
    } > FLASH

    .data :
    {
        . = ALIGN(4);
        __data_start__ = .;
        *(.data*)
        . = ALIGN(4);
        __data_end__ = .;
    } > RAM

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        __bss_start__ = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end__ = .;
    } > RAM

    . = ALIGN(8);
    PROVIDE(end = .);
    PROVIDE(__end__ = .);
    __stack = ORIGIN(RAM) + LENGTH(RAM);
}
