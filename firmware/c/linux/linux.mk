# The C firmware as a Linux process on SocketCAN (firmware/c/linux/), a fragment of
# firmware/c/port.mk (which defines PORT_DIR, the core's sources, HOST_CC/HOST_CFLAGS).
#
#   build/port/wire/          cantools' C codec of wsp.dbc (wsp_dbc.c/.h, the board's
#                             frames only) and the wire facts (wsp_wire.h), from the DBC
#   build/port/fw-linux/D/    one executable per calibration: D/wsp-firmware, built from
#                             the headers `python -m firmware.board_c D` writes into D
#                             (D/.headers marks them written). D = default for the
#                             shipped calibration; hil/firmwares.py names the others by
#                             firmware.board_c.build_key and asks make for them.
#   build/port/board/         the board glue and E2E code as a shared library, for the
#                             ctypes tests (tests/test_port_board*.py)

PORT_WIRE_DIR := $(PORT_DIR)/wire
PORT_CODEC_C := $(PORT_WIRE_DIR)/wsp_dbc.c
PORT_CODEC_H := $(PORT_WIRE_DIR)/wsp_dbc.h
PORT_WIRE_H := $(PORT_WIRE_DIR)/wsp_wire.h
PORT_BOARD_SRCS := $(PORT_C)/wsp_board.c can_dbc/c/wsp_e2e.c
PORT_BOARD_HDRS := $(PORT_C)/wsp_board.h $(PORT_C)/wsp_hal.h can_dbc/c/wsp_e2e.h \
	can_dbc/c/wsp_scaling.h
PORT_CAN_PY := can_dbc/wsp.dbc $(wildcard can_dbc/*.py)
PORT_BOARD_PY := $(PORT_PY_CORE) $(PORT_CAN_PY) $(PORT_C)/wsp_core.h
PORT_BOARD_INC := -I$(PORT_C) -Ican_dbc/c -I$(PORT_WIRE_DIR)
FWL_DIR := $(PORT_DIR)/fw-linux
FWL_DEFAULT := $(FWL_DIR)/default/wsp-firmware
FWL_SRCS := $(PORT_C)/linux/wsp_linux.c $(PORT_BOARD_SRCS) $(PORT_CORE_SRCS) $(PORT_CODEC_C)
FWL_DEPS := $(FWL_SRCS) $(PORT_BOARD_HDRS) $(PORT_CORE_HDRS) $(PORT_CODEC_H) $(PORT_WIRE_H)
PORT_BOARD_LIB := $(PORT_DIR)/board/libwsp_board.so

PORT_ALL += $(PORT_CODEC_C) $(PORT_WIRE_H) $(FWL_DEFAULT) $(PORT_BOARD_LIB)

# cantools writes both files in one run.
$(PORT_CODEC_H): $(PORT_CODEC_C)
$(PORT_CODEC_C): can_dbc/wsp.dbc | $(STAMP)
	@mkdir -p $(@D)
	$(VENV)/bin/cantools generate_c_source --no-floating-point-numbers \
		--database-name wsp_dbc --node WSP_BOARD -o $(@D) $<
$(PORT_WIRE_H): $(PORT_CAN_PY) | $(STAMP)
	$(VPY) -m can_dbc.c_header $@

$(FWL_DIR)/default/.headers: $(PORT_BOARD_PY) firmware/board_c.py | $(STAMP)
	$(VPY) -m firmware.board_c $(@D)
	touch $@

$(FWL_DIR)/%/wsp-firmware: $(FWL_DIR)/%/.headers $(FWL_DEPS)
	$(HOST_CC) $(HOST_CFLAGS) -I$(@D) $(PORT_BOARD_INC) $(FWL_SRCS) -o $@

# The glue with a stub HAL that records what it is asked to do (the ctypes tests).
$(PORT_BOARD_LIB): $(FWL_DIR)/default/.headers $(FWL_DEPS) $(PORT_C)/linux/wsp_hal_record.c
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -fPIC -shared -I$(FWL_DIR)/default $(PORT_BOARD_INC) \
		$(PORT_BOARD_SRCS) $(PORT_CORE_SRCS) $(PORT_CODEC_C) \
		$(PORT_C)/linux/wsp_hal_record.c -o $@

.PHONY: port-firmware-linux
port-firmware-linux: $(FWL_DEFAULT)
