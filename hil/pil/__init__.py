"""Processor-in-the-loop: the C firmware image on an emulated Cortex-M4 board
(QEMU's mps2-an386, firmware/c/m4/), reached over its UART with python-can's `slcan`
interface and bridged onto the HIL bus, in place of the firmware process.

- ``image``: which image a run needs, built by make (firmware/c/m4/board.mk);
- ``qemu``: QEMU with the image, its UART on a pseudo-terminal;
- ``service``: the board's service frames (counters, tick profile, clock calibration);
- ``bridge``: frames between the board's slcan link and the CAN bus;
- ``__main__``: ``python -m hil.pil``, the firmware process's command line.
"""
