# STM32F1 (Cortex-M3, no FPU): STM32F103 robot board and QEMU -M stm32vldiscovery (STM32F100).
#   STM32_FLASH / STM32_RAM   memory of the part (default 128K / 8K: fits the F100RB and every
#                             F103 with >= 128 KiB; an F103C8 is STM32_FLASH=64K, F103 RAM is 20K)
#   STM32_SYSCLK / STM32_HSE  target core clock and crystal (72 MHz from 8 MHz)
#   STM32_STACK_MIN           link fails if static data leaves less stack than this
CC      := arm-none-eabi-gcc
OBJCOPY := arm-none-eabi-objcopy
SIZE    := arm-none-eabi-size
STM32_FLASH     ?= 128K
STM32_RAM       ?= 8K
STM32_STACK_MIN ?= 1K
STM32_SYSCLK    ?= 72000000
STM32_HSE       ?= 8000000

BOARD_SRCS   := $(BOARD_DIR)/startup_stm32f1.c $(BOARD_DIR)/hal_stm32f1.c
ARCH_CFLAGS  := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft \
                -DIT3_STM32_SYSCLK_HZ=$(STM32_SYSCLK)u -DIT3_STM32_HSE_HZ=$(STM32_HSE)u
ARCH_LDFLAGS := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft -nostartfiles --specs=nano.specs \
                -T $(BOARD_DIR)/stm32f1.ld \
                -Wl,--defsym=__it3_flash_size=$(STM32_FLASH) -Wl,--defsym=__it3_ram_size=$(STM32_RAM) \
                -Wl,--defsym=__it3_stack_min=$(STM32_STACK_MIN)
IMAGES       := fw.hex fw.bin
# the generated step compiled for speed (its loops unrolled: the flash is ample), the rest for size
GEN_OPT      := -O2 -funroll-loops
BOARD_DEPS   := $(BOARD_DIR)/stm32f1.ld
