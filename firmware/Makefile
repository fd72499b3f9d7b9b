# it3gen firmware build.
#
#   make -C firmware TARGET=stm32f1|atmega328p|host [GEN=<dir>] [OUT=<dir>] [BENCH=1] [BAUD=...]
#
#   GEN    directory with it3_controller_api.h, the generated controller .c/.h
#          (every *.c in it is compiled) and, for BENCH=1, bench_inputs.h.
#          Default: firmware/stub.
#   OUT    build directory (default firmware/build/<TARGET>[-bench]); produces
#          OUT/fw.elf (+ fw.hex, fw.bin for flashing) and prints its size.
#   BENCH  1: an image that times IT3_STEP on bench_inputs.h instead of serving
#          the protocol ("C <cycles>" per step, then "DONE", then halt).
#   BAUD   UART baud rate (default 1000000; ignored by the host target).
#   APP    an application instead of the protocol server: apps/<APP>/ (its app.mk lists its sources;
#          apps/patrol_robot: the robot of docs/robot.md, with robot_config.h and robot_tables.c in GEN;
#          apps/radio_bridge: the NRF24L01 bridge (docs/protocol.md section 10), radio_config.h in GEN and
#          no controller)
#   EXTRA_SRCS    more C files to link, e.g. a robot's hal_read_inputs/hal_write_outputs
#   EXTRA_CFLAGS  more compiler flags (e.g. -fstack-usage)
#   Relative GEN/OUT/EXTRA_SRCS paths are taken from firmware/ (make -C changes
#   directory first): pass absolute paths from elsewhere.
#   Board variables are documented in boards/<TARGET>/board.mk (GEN_OPT: the optimisation of the
#   generated controller's objects, after -Os).
#
# Board ports live in boards/<TARGET>/: board.mk sets the toolchain and flags,
# the sources implement core/it3_hal.h (docs/firmware.md, "Adding a board").

TARGET ?= host
APP    ?=
BENCH  ?= 0
BAUD   ?= 1000000

FW_DIR    := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
GEN       ?= $(FW_DIR)/stub
GEN_DIR   := $(abspath $(GEN))
BOARD_DIR := $(FW_DIR)/boards/$(TARGET)
OUT       ?= $(FW_DIR)/build/$(TARGET)$(if $(filter 1,$(BENCH)),-bench)
OUT_DIR   := $(abspath $(OUT))

ifeq ($(wildcard $(BOARD_DIR)/board.mk),)
$(error TARGET=$(TARGET): no board $(BOARD_DIR) (boards: $(notdir $(wildcard $(FW_DIR)/boards/*))))
endif
ifeq ($(BENCH),1)
ifeq ($(wildcard $(GEN_DIR)/bench_inputs.h),)
$(error BENCH=1: no bench_inputs.h in GEN=$(GEN))
endif
endif

ifneq ($(APP),)
APP_DIR := $(FW_DIR)/apps/$(APP)
ifeq ($(wildcard $(APP_DIR)/app.mk),)
$(error APP=$(APP): no application $(APP_DIR) (apps: $(notdir $(wildcard $(FW_DIR)/apps/*))))
endif
endif

IMAGES :=
BOARD_DEPS :=
POST_LINK :=
GEN_OPT :=
include $(BOARD_DIR)/board.mk
APP_SRCS :=
APP_CORE_SRCS :=
APP_CFLAGS :=
APP_LDFLAGS :=
APP_NO_CONTROLLER :=
ifneq ($(APP),)
include $(APP_DIR)/app.mk                  # sets APP_SRCS (portable and boards/$(TARGET)/ sources)
endif
ifneq ($(APP_NO_CONTROLLER),1)             # an app.mk sets it to 1 for an application without a controller
ifeq ($(wildcard $(GEN_DIR)/it3_controller_api.h),)
$(error GEN=$(GEN): no it3_controller_api.h in $(GEN_DIR) (relative paths are taken from firmware/))
endif
endif

WARN   := -std=c99 -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Werror
CFLAGS := $(WARN) -Os -g -ffunction-sections -fdata-sections $(ARCH_CFLAGS) \
          -DIT3_BAUD=$(BAUD)u $(if $(filter 1,$(BENCH)),-DIT3_BENCH=1) \
          -I$(FW_DIR)/core -I$(BOARD_DIR) $(if $(APP),-I$(APP_DIR) -I$(APP_DIR)/boards/$(TARGET)) \
          -I$(GEN_DIR) $(APP_CFLAGS) $(EXTRA_CFLAGS)
LDFLAGS := -Wl,--gc-sections -Wl,-Map=$(OUT_DIR)/fw.map $(ARCH_LDFLAGS) $(APP_LDFLAGS) $(EXTRA_LDFLAGS)

# an application has its own main: the core contributes the protocol's framing only
CORE_SRCS := $(if $(APP),,$(FW_DIR)/core/it3_firmware.c) $(FW_DIR)/core/it3_protocol.c $(APP_CORE_SRCS)
GEN_SRCS  := $(wildcard $(GEN_DIR)/*.c)
EXTRA_SRCS_ABS := $(abspath $(EXTRA_SRCS))

OBJS := $(patsubst $(FW_DIR)/core/%.c,$(OUT_DIR)/obj/core/%.o,$(CORE_SRCS)) \
        $(patsubst $(BOARD_DIR)/%.c,$(OUT_DIR)/obj/board/%.o,$(BOARD_SRCS)) \
        $(patsubst $(GEN_DIR)/%.c,$(OUT_DIR)/obj/gen/%.o,$(GEN_SRCS)) \
        $(patsubst $(FW_DIR)/apps/%.c,$(OUT_DIR)/obj/apps/%.o,$(APP_SRCS)) \
        $(foreach f,$(EXTRA_SRCS_ABS),$(OUT_DIR)/obj/extra/$(notdir $(f:.c=.o)))

# Rebuild everything when the flags change (BENCH, BAUD, board variables, GEN).
FLAGS_STAMP := $(OUT_DIR)/flags.txt
FLAGS_TEXT  := $(CC) $(CFLAGS) $(GEN_OPT) | $(LDFLAGS) | $(GEN_DIR) | $(EXTRA_SRCS_ABS) | $(APP)

.PHONY: all clean size
all: $(OUT_DIR)/fw.elf $(addprefix $(OUT_DIR)/,$(IMAGES)) size

$(OUT_DIR)/.dir:
	@mkdir -p $(OUT_DIR)/obj/core $(OUT_DIR)/obj/board $(OUT_DIR)/obj/gen $(OUT_DIR)/obj/extra
	@touch $@

$(FLAGS_STAMP): FORCE | $(OUT_DIR)/.dir
	@if [ "$$(cat $@ 2>/dev/null)" != '$(FLAGS_TEXT)' ]; then printf '%s\n' '$(FLAGS_TEXT)' > $@; fi
FORCE:

$(OUT_DIR)/obj/core/%.o: $(FW_DIR)/core/%.c $(FLAGS_STAMP)
	$(CC) $(CFLAGS) -MMD -MP -c $< -o $@
$(OUT_DIR)/obj/board/%.o: $(BOARD_DIR)/%.c $(FLAGS_STAMP)
	$(CC) $(CFLAGS) -MMD -MP -c $< -o $@
$(OUT_DIR)/obj/apps/%.o: $(FW_DIR)/apps/%.c $(FLAGS_STAMP)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -MMD -MP -c $< -o $@
$(OUT_DIR)/obj/gen/%.o: $(GEN_DIR)/%.c $(FLAGS_STAMP)
	$(CC) $(CFLAGS) $(GEN_OPT) -MMD -MP -c $< -o $@
define EXTRA_RULE
$(OUT_DIR)/obj/extra/$(notdir $(1:.c=.o)): $(1) $(FLAGS_STAMP)
	$$(CC) $$(CFLAGS) -MMD -MP -c $$< -o $$@
endef
$(foreach f,$(EXTRA_SRCS_ABS),$(eval $(call EXTRA_RULE,$(f))))

$(OUT_DIR)/fw.elf: $(OBJS) $(BOARD_DEPS) $(FLAGS_STAMP)
	$(CC) $(OBJS) $(LDFLAGS) -o $@
	$(POST_LINK)

$(OUT_DIR)/fw.hex: $(OUT_DIR)/fw.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@
$(OUT_DIR)/fw.bin: $(OUT_DIR)/fw.elf
	$(OBJCOPY) -O binary $< $@

size: $(OUT_DIR)/fw.elf
	@echo "$(TARGET)$(if $(APP), $(APP))$(if $(filter 1,$(BENCH)), BENCH): $(OUT_DIR)/fw.elf"
	@$(SIZE) $<

clean:
	rm -rf $(OUT_DIR)

-include $(OBJS:.o=.d)
