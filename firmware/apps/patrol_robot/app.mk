# The patrol robot application (docs/robot.md): its portable sources and its board layer.
# GEN must hold the controller (it3_controller_api.h, <prefix>_controller.[ch]) and the robot's
# generated robot_config.h and robot_tables.c (it3gen build --app patrol-robot writes them).
ifeq ($(wildcard $(APP_DIR)/boards/$(TARGET)/robot_board.h),)
$(error APP=$(APP): no board layer for TARGET=$(TARGET) (boards: $(notdir $(wildcard $(APP_DIR)/boards/*))))
endif
ifeq ($(wildcard $(GEN_DIR)/robot_config.h),)
$(error APP=$(APP): no robot_config.h in GEN=$(GEN) (it3gen build --app patrol-robot generates it))
endif
APP_SRCS := $(addprefix $(APP_DIR)/,robot_app.c safety.c telemetry.c stepper_profile.c mpu6050.c sharp.c \
              measure.c reference.c) \
            $(wildcard $(APP_DIR)/boards/$(TARGET)/*.c)
# with [radio] (GEN has radio_config.h): telemetry and commands over the NRF24L01 (docs/radio.md)
ifneq ($(wildcard $(GEN_DIR)/radio_config.h),)
APP_SRCS += $(addprefix $(APP_DIR)/,radio_link.c param_image.c nrf24l01.c)
APP_CORE_SRCS := $(FW_DIR)/core/it3_radio.c
APP_CFLAGS += -DIT3RP_ROBOT_SIDE        # the payload codec's robot half (it3_radio.c): flash
endif
# On the ATmega328P the fast controller (products inlined: half the cycles of the small one) and the
# reference table fit the flash only with link-time optimisation (about 2 KB less code); the fat
# objects keep -fstack-usage's frames for the stack check.
ifeq ($(TARGET),atmega328p)
APP_CFLAGS  += -flto -ffat-lto-objects
APP_LDFLAGS += -flto -Os
# The radio's code takes about 5 KB more: the prologues and epilogues as calls save 800 bytes of it
# (a few cycles a function call)
ifneq ($(wildcard $(GEN_DIR)/radio_config.h),)
APP_CFLAGS  += -mcall-prologues
APP_LDFLAGS += -mcall-prologues
endif
endif
