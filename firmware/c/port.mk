# The C port of the controller core (firmware/c/), included by the top-level Makefile.
#
#   make toolchain   host gcc, Debian's arm-none-eabi gcc + newlib, qemu-system-arm
#   make port        everything under build/port/: the calibration header, the host
#                    library (ctypes), the vector runner plain and sanitized, the
#                    Cortex-M4 core library and semihosted vector image
#   make port-test   every tests/vectors file bit-exact: host, sanitizers, QEMU M4
#
# Other parts of the port add their own fragment firmware/c/<part>/*.mk (included at
# the end); each appends its outputs to PORT_ALL and its checks to PORT_TESTS.

PORT_DIR := build/port
PORT_C := firmware/c
PORT_CORE_SRCS := $(addprefix $(PORT_C)/,wsp_core.c wsp_wheel_speed.c wsp_estimator.c \
	wsp_slide_logic.c wsp_safety.c wsp_adaptive.c wsp_tick_start.c wsp_tick_end.c)
PORT_CORE_HDRS := $(addprefix $(PORT_C)/,wsp_core.h wsp_fixed.h wsp_faults.h \
	wsp_wheel_speed.h wsp_estimator.h wsp_slide_logic.h wsp_safety.h wsp_adaptive.h \
	wsp_tick_start.h wsp_tick_end.h)
PORT_TEST_C := $(PORT_C)/test
PORT_RUNNER_SRCS := $(PORT_TEST_C)/wsp_vectors.c $(PORT_DIR)/wsp_vector_cals.c
PORT_RUNNER_HDRS := $(PORT_TEST_C)/wsp_vector_cals.h $(PORT_TEST_C)/wsp_measure.h
PORT_VECTORS := $(sort $(wildcard tests/vectors/*.txt))
PORT_PY_CORE := $(wildcard firmware/*.py) firmware/calibration/default.toml
PORT_INC := -I$(PORT_C) -I$(PORT_TEST_C) -I$(PORT_DIR)

PORT_WARN := -std=c99 -Wall -Wextra -Wconversion -Werror -pedantic
HOST_CC ?= gcc
HOST_CFLAGS := $(PORT_WARN) -O2
SAN_CFLAGS := $(PORT_WARN) -O1 -g -fno-omit-frame-pointer \
	-fsanitize=undefined,address -fno-sanitize-recover=all
M4_CC := arm-none-eabi-gcc
M4_ARCH := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft
M4_CFLAGS := $(PORT_WARN) -Os $(M4_ARCH) -ffunction-sections -fdata-sections
M4_LDFLAGS := $(M4_ARCH) --specs=rdimon.specs -T $(PORT_C)/m4/mps2_an386.ld -Wl,--gc-sections
# -icount: QEMU's clock (and SysTick) advances 2**shift ns per instruction: the M4
# runner's instruction counts (m4/wsp_measure_m4.c) are computed with the same shift.
PORT_ICOUNT_SHIFT := 7
QEMU_M4 := qemu-system-arm -M mps2-an386 -nographic -monitor none -serial none \
	-semihosting-config enable=on,target=native -icount shift=$(PORT_ICOUNT_SHIFT)

PORT_CAL_H := $(PORT_DIR)/wsp_calibration.h
PORT_HOST_LIB := $(PORT_DIR)/host/libwsp_core.so
PORT_HOST_BENCH_LIB := $(PORT_DIR)/host/libwsp_bench.so
PORT_HOST_RUNNER := $(PORT_DIR)/host/wsp_vectors
PORT_SAN_RUNNER := $(PORT_DIR)/asan/wsp_vectors
PORT_M4_CORE_OBJS := $(patsubst $(PORT_C)/%.c,$(PORT_DIR)/m4/core/%.o,$(PORT_CORE_SRCS))
PORT_M4_CORE_LIB := $(PORT_DIR)/m4/libwsp_core.a
PORT_M4_RUNNER := $(PORT_DIR)/m4/wsp_vectors.elf
PORT_LIST := $(PORT_DIR)/vectors.list

PORT_ALL := $(PORT_CAL_H) $(PORT_HOST_LIB) $(PORT_HOST_BENCH_LIB) $(PORT_HOST_RUNNER) $(PORT_SAN_RUNNER) \
	$(PORT_M4_CORE_LIB) $(PORT_M4_RUNNER) $(PORT_LIST)
PORT_TESTS := port-test-host port-test-asan port-test-m4

.PHONY: toolchain port port-test port-test-host port-test-asan port-test-m4 port-core-srcs

toolchain:
	@sh $(PORT_C)/toolchain.sh

# The board's calibration header (default calibration) and the vector runner's table.
$(PORT_CAL_H): $(PORT_PY_CORE) $(PORT_C)/wsp_core.h | $(STAMP)
	$(VPY) -m firmware.calibration --emit-c $@
$(PORT_DIR)/wsp_vector_cals.c: $(PORT_VECTORS) tools/port_vector_cals.py $(PORT_PY_CORE) \
		$(PORT_C)/wsp_core.h | $(STAMP)
	$(VPY) tools/port_vector_cals.py $@ $(PORT_VECTORS)
$(PORT_LIST): $(PORT_VECTORS)
	@mkdir -p $(@D)
	printf '%s\n' $(PORT_VECTORS) > $@

$(PORT_HOST_LIB): $(PORT_CORE_SRCS) $(PORT_CORE_HDRS) | toolchain
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -fPIC -shared $(PORT_INC) $(PORT_CORE_SRCS) -o $@
$(PORT_HOST_BENCH_LIB): $(PORT_CORE_SRCS) $(PORT_CORE_HDRS) $(PORT_TEST_C)/wsp_bench.c | toolchain
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -fPIC -shared $(PORT_INC) $(PORT_CORE_SRCS) \
		$(PORT_TEST_C)/wsp_bench.c -o $@
$(PORT_HOST_RUNNER): $(PORT_CORE_SRCS) $(PORT_CORE_HDRS) $(PORT_RUNNER_SRCS) \
		$(PORT_RUNNER_HDRS) $(PORT_TEST_C)/wsp_measure_none.c | toolchain
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) $(PORT_INC) $(PORT_CORE_SRCS) $(PORT_RUNNER_SRCS) \
		$(PORT_TEST_C)/wsp_measure_none.c -o $@
$(PORT_SAN_RUNNER): $(PORT_CORE_SRCS) $(PORT_CORE_HDRS) $(PORT_RUNNER_SRCS) \
		$(PORT_RUNNER_HDRS) $(PORT_TEST_C)/wsp_measure_none.c | toolchain
	@mkdir -p $(@D)
	$(HOST_CC) $(SAN_CFLAGS) $(PORT_INC) $(PORT_CORE_SRCS) $(PORT_RUNNER_SRCS) \
		$(PORT_TEST_C)/wsp_measure_none.c -o $@

# Cortex-M4: the core alone (sizes, -fstack-usage and call graph), then the image.
$(PORT_DIR)/m4/core/%.o: $(PORT_C)/%.c $(PORT_CORE_HDRS) | toolchain
	@mkdir -p $(@D)
	$(M4_CC) $(M4_CFLAGS) -fstack-usage -fcallgraph-info=su $(PORT_INC) -c $< -o $@
$(PORT_M4_CORE_LIB): $(PORT_M4_CORE_OBJS)
	rm -f $@
	arm-none-eabi-ar rcs $@ $^
$(PORT_M4_RUNNER): $(PORT_M4_CORE_LIB) $(PORT_RUNNER_SRCS) $(PORT_RUNNER_HDRS) \
		$(PORT_C)/m4/startup_semihost.c $(PORT_C)/m4/wsp_measure_m4.c \
		$(PORT_C)/m4/mps2_an386.ld | toolchain
	@mkdir -p $(@D)
	$(M4_CC) $(M4_CFLAGS) -DWSP_ICOUNT_SHIFT=$(PORT_ICOUNT_SHIFT) $(PORT_INC) \
		$(PORT_RUNNER_SRCS) $(PORT_C)/m4/startup_semihost.c \
		$(PORT_C)/m4/wsp_measure_m4.c $(PORT_M4_CORE_LIB) $(M4_LDFLAGS) -o $@

# PORT_VECTORS_ARG: the runner's arguments (vector files, or @LIST of them).
PORT_VECTORS_ARG ?= @$(PORT_LIST)
port-test-host: $(PORT_HOST_RUNNER) $(PORT_LIST)
	$(PORT_HOST_RUNNER) $(PORT_VECTORS_ARG)
port-test-asan: $(PORT_SAN_RUNNER) $(PORT_LIST)
	$(PORT_SAN_RUNNER) $(PORT_VECTORS_ARG)
# QEMU's exit status is the runner's: 0 only if every file is bit-exact.
port-test-m4: $(PORT_M4_RUNNER) $(PORT_LIST)
	$(QEMU_M4) -kernel $(PORT_M4_RUNNER) -append "$(PORT_VECTORS_ARG)"

# The core's sources, for tests that compile them with other files.
port-core-srcs:
	@echo $(PORT_CORE_SRCS)

-include $(wildcard $(PORT_C)/*/*.mk)

port: toolchain $(PORT_ALL)
port-test: port $(PORT_TESTS)
