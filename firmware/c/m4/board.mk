# The WSP board image on QEMU's mps2-an386 (firmware/c/m4/board*), a fragment of
# firmware/c/port.mk, built on the host C firmware's pieces (firmware/c/linux/linux.mk):
# the same core sources, board glue, E2E code, cantools codec and generated headers.
# Only the start-up, the HAL and the main loop are the board's own (BRD_OWN_SRCS).
#
#   build/port/m4-board/D/MODE-CONTROLLER.elf   D: the calibration's build directory of
#       linux.mk (default: the shipped calibration), MODE lockstep|realtime (the tick
#       source), CONTROLLER paper|adaptive|off. hil/pil/ asks make for the one a run needs.

BRD_SRC_DIR := $(PORT_C)/m4
BRD_DIR := $(PORT_DIR)/m4-board
BRD_OWN_SRCS := $(addprefix $(BRD_SRC_DIR)/,board_startup.c board_uart.c board_clock.c \
	board_slcan.c board_link.c board_hal.c board_main.c)
BRD_OWN_HDRS := $(wildcard $(BRD_SRC_DIR)/board_*.h) $(BRD_SRC_DIR)/board.ld
BRD_SHARED_SRCS := $(PORT_CORE_SRCS) $(PORT_BOARD_SRCS) $(PORT_CODEC_C)
BRD_DEPS := $(BRD_OWN_SRCS) $(BRD_OWN_HDRS) $(BRD_SHARED_SRCS) $(PORT_CORE_HDRS) \
	$(PORT_BOARD_HDRS) $(PORT_CODEC_H) $(PORT_WIRE_H)
# No semihosting, no C library start-up (board_startup.c is the reset handler); newlib
# nano for memset/memcpy and libgcc for the 64-bit divisions.
BRD_LDFLAGS := $(M4_ARCH) -nostartfiles --specs=nano.specs -T $(BRD_SRC_DIR)/board.ld \
	-Wl,--gc-sections
BRD_DEFAULT := $(BRD_DIR)/default/lockstep-adaptive.elf $(BRD_DIR)/default/realtime-adaptive.elf

PORT_ALL += $(BRD_DEFAULT)

# $(1): MODE, $(2): BOARD_LOCKSTEP, $(3): CONTROLLER, $(4): BOARD_CONTROLLER
define BRD_IMAGE_RULE
$$(BRD_DIR)/%/$(1)-$(3).elf: $$(FWL_DIR)/%/.headers $$(BRD_DEPS) | toolchain
	@mkdir -p $$(@D)
	$$(M4_CC) $$(M4_CFLAGS) -DBOARD_LOCKSTEP=$(2) -DBOARD_CONTROLLER=$(4) \
		-I$$(FWL_DIR)/$$* -I$$(BRD_SRC_DIR) $$(PORT_BOARD_INC) $$(BRD_OWN_SRCS) \
		$$(BRD_SHARED_SRCS) $$(BRD_LDFLAGS) -Wl,-Map,$$(@:.elf=.map) -o $$@
endef
$(eval $(call BRD_IMAGE_RULE,lockstep,1,paper,WSP_BOARD_CONTROLLER_ON))
$(eval $(call BRD_IMAGE_RULE,lockstep,1,adaptive,WSP_BOARD_CONTROLLER_ON))
$(eval $(call BRD_IMAGE_RULE,lockstep,1,off,WSP_BOARD_CONTROLLER_OFF))
$(eval $(call BRD_IMAGE_RULE,realtime,0,paper,WSP_BOARD_CONTROLLER_ON))
$(eval $(call BRD_IMAGE_RULE,realtime,0,adaptive,WSP_BOARD_CONTROLLER_ON))
$(eval $(call BRD_IMAGE_RULE,realtime,0,off,WSP_BOARD_CONTROLLER_OFF))

.PHONY: port-board-m4
port-board-m4: $(BRD_DEFAULT)
