# The radio bridge (firmware/apps/radio_bridge/bridge.h, docs/protocol.md section 10): an NRF24L01 PRX
# on the serial link.  It reuses the patrol robot's NRF24L01 driver and board layer (SPI, UART
# transmit ring, watchdog; the rest of that layer is dropped by --gc-sections, its interrupts stay
# but are never enabled).  GEN holds radio_config.h (it3gen build --app radio-bridge writes it) and
# no controller.
ROBOT_DIR := $(FW_DIR)/apps/patrol_robot
ifeq ($(wildcard $(ROBOT_DIR)/boards/$(TARGET)/robot_board.h),)
$(error APP=$(APP): no board layer for TARGET=$(TARGET) (boards: $(notdir $(wildcard $(ROBOT_DIR)/boards/*))))
endif
ifeq ($(wildcard $(GEN_DIR)/radio_config.h),)
$(error APP=$(APP): no radio_config.h in GEN=$(GEN) (it3gen build --app radio-bridge generates it))
endif
APP_NO_CONTROLLER := 1
APP_SRCS := $(addprefix $(APP_DIR)/,bridge_app.c bridge.c) $(ROBOT_DIR)/nrf24l01.c \
            $(wildcard $(ROBOT_DIR)/boards/$(TARGET)/robot_board*.c)
# the HAL's serial receive ring: three RADIO_SEND frames (40 bytes each) while the loop is busy
# (a radio payload relayed, a radio set up again)
APP_CFLAGS := -I$(ROBOT_DIR) -I$(ROBOT_DIR)/boards/$(TARGET) -DIT3_RX_RING=128u
