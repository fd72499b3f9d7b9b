"""The patrol robot's STM32F103 board layer (firmware/apps/patrol_robot/boards/stm32f1/) on the host.

robot_board_stm32f1.c is compiled unchanged with -DROBOT_REG_MODEL, which routes its register accesses
(ROBOT_REG) and its interrupt masking into the register model of tests/c/robot_stm32_regmodel/
(GPIO, TIM2, I2C1 with an MPU6050-like slave, ADC1, IWDG, RCC, NVIC); board_test.c holds the cases,
one process each (the board's static state starts clean).  Then: the file compiles for the
Cortex-M3 under the strict flags, its handlers land in the start-up's vector table, and a few
deliberate defects in a copy of the file make the case that covers them fail (the cases can fail).
"""

from __future__ import annotations

import struct
import subprocess
from pathlib import Path

import pytest

from codegen.compiler import CFLAGS

from conftest import compile_c

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "firmware" / "apps" / "patrol_robot"
BOARD_DIR = APP / "boards" / "stm32f1"
BOARD_SRC = BOARD_DIR / "robot_board_stm32f1.c"
STM32_DIR = ROOT / "firmware" / "boards" / "stm32f1"
MODEL_DIR = ROOT / "tests" / "c" / "robot_stm32_regmodel"
INCLUDES = [f"-I{ROOT / 'firmware' / 'core'}", f"-I{APP}", f"-I{BOARD_DIR}"]
HOST = ["gcc", "-O1", "-g", *CFLAGS, "-fsanitize=undefined,address", "-fno-sanitize-recover=all",
        "-DROBOT_REG_MODEL", *INCLUDES, f"-I{MODEL_DIR}"]
ARM = ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os", "-std=c99", "-Wall", "-Wextra", "-Wpedantic",
       "-Wconversion", "-Wshadow", "-Werror"]
CASE_TIMEOUT_S = 60

CASES = [
    "step_init", "step_en_polarity", "step_forward", "step_reverse", "step_long_intervals", "step_min_clamp",
    "step_retime_shorter", "step_retime_longer", "step_retime_reverse", "step_retime_due",
    "step_retime_from_standstill", "step_retime_sweep", "step_stop", "step_hsi_clock", "step_under_load",
    "i2c_setup", "i2c_setup_hsi", "i2c_who_am_i", "i2c_read_1", "i2c_read_2", "i2c_read_14", "i2c_read_lengths",
    "i2c_write", "i2c_nack", "i2c_data_nack", "i2c_stuck_sb", "i2c_stuck_sda", "i2c_stuck_forever",
    "i2c_boot_recovery", "i2c_async",
    "adc_round_robin", "adc_saturation", "adc_single_channel", "adc_restart", "adc_calibration_stuck",
    "reset_power", "reset_pin", "reset_watchdog", "reset_wwdg", "reset_software", "reset_low_power",
    "watchdog_timeout", "watchdog_kick", "uart", "model_errors",
    "spi_init", "spi_hsi_clock", "spi_transfer", "spi_stuck", "radio_ce", "radio_irq",
]

# (case that must fail, text of robot_board_stm32f1.c, its defective replacement)
DEFECTS = [
    ("step_init", "    GPIOB_BSRR = EN_PIN;                            /* EN high (drivers off) before the pin drives */",
     ""),
    ("step_en_polarity", "    if (on) GPIOB_BRR = EN_PIN;\n    else GPIOB_BSRR = EN_PIN;",
     "    if (on) GPIOB_BSRR = EN_PIN;\n    else GPIOB_BRR = EN_PIN;"),
    ("step_forward", "uint8_t high = ch == STEPPER_RIGHT ? reverse : (uint8_t)!reverse;",
     "uint8_t high = (uint8_t)!reverse;"),
    ("step_forward", "    if (timer_hz != hal_cpu_hz()) timer_hz *= 2u;", ""),
    ("step_long_intervals", "uint32_t step = delay > 0xFFFFu ? ARM_CHUNK : delay;", "uint32_t step = delay;"),
    # a running channel restarted from the command
    ("step_retime_shorter", "    } else if (s->running) {", "    } else if (0) {"),
    ("step_retime_reverse", "    } else if (s->running) {", "    } else if (0) {"),
    # the re-timing removed: the next pulse as armed, the command from it (the old contract)
    ("step_retime_shorter", "    if (TIM2_SR & TIM_SR_CCIF(ch)) return 0;",
     "    if ((TIM2_SR & TIM_SR_CCIF(ch)) || 1) return 0;"),
    ("step_retime_longer", "    if (TIM2_SR & TIM_SR_CCIF(ch)) return 0;",
     "    if ((TIM2_SR & TIM_SR_CCIF(ch)) || 1) return 0;"),
    ("step_retime_from_standstill", "    if (TIM2_SR & TIM_SR_CCIF(ch)) return 0;",
     "    if ((TIM2_SR & TIM_SR_CCIF(ch)) || 1) return 0;"),
    # a due compare re-timed (its pulse dropped)
    ("step_retime_due", "    if (TIM2_SR & TIM_SR_CCIF(ch)) return 0;\n", ""),
    # a compare falling due during the re-timing leaves its flag: its interrupt on the re-timed compare
    ("step_retime_sweep",
     "    TIM2_SR = ~TIM_SR_CCIF(ch);                     /* the old compare, had it come meanwhile */\n", ""),
    # no minimum from now
    ("step_retime_shorter", "interval - since > ROBOT_STEP_MIN_TICKS ? interval - since : ROBOT_STEP_MIN_TICKS;",
     "interval - since > 2u ? interval - since : 2u;"),
    # re-timed from the command instead of the last pulse
    ("step_retime_shorter", "since = s->interval > ahead ? s->interval - ahead : 0u;", "since = 0u * ahead;"),
    # the steps of a long wait left out of the time to the armed pulse
    ("step_retime_shorter", "ahead = ((TIM2_CCR(ch) - cnt) & 0xFFFFu) + s->remaining;",
     "ahead = ((TIM2_CCR(ch) - cnt) & 0xFFFFu);"),
    # the interval being timed not tracked by the ISR (a second command timed from a stale one)
    ("step_retime_shorter", "        s->interval = s->next_interval;\n", ""),
    # DIR left to the ISR (after the next pulse)
    ("step_retime_reverse", "if (stepper_retime(ch, interval_ticks) && rev != s->reverse) {",
     "if (stepper_retime(ch, interval_ticks) && 0) {"),
    # DIR changed at the command also when the compare is due (just before its pulse)
    ("step_retime_due", "if (stepper_retime(ch, interval_ticks) && rev != s->reverse) {",
     "if ((stepper_retime(ch, interval_ticks) || 1) && rev != s->reverse) {"),
    ("step_stop", "        TIM2_DIER &= ~TIM_DIER_CCIE(ch);\n        s->running = 0u;\n",
     "        TIM2_DIER &= ~TIM_DIER_CCIE(ch);\n"),
    ("i2c_who_am_i", "        I2C1_CR1 &= ~I2C_CR1_ACK;                    /* NACK the only byte */\n", ""),
    ("i2c_read_2", "if (len == 2u) I2C1_CR1 |= I2C_CR1_ACK | I2C_CR1_POS;", "if (len == 2u) I2C1_CR1 |= I2C_CR1_ACK;"),
    ("i2c_read_14", "    I2C1_CR1 &= ~I2C_CR1_ACK;                        /* NACK byte N */\n", ""),
    ("i2c_nack", "        if (I2C1_SR2 & I2C_SR2_MSL) I2C1_CR1 |= I2C_CR1_STOP;\n", ""),
    ("i2c_stuck_sb", "    I2C1_CR1 = I2C_CR1_SWRST;\n", ""),
    ("i2c_stuck_sda", "for (i = 0u; i < 9u && (GPIOB_IDR & I2C_SDA) == 0u; i++)",
     "for (i = 0u; i < 1u && (GPIOB_IDR & I2C_SDA) == 0u; i++)"),
    ("adc_round_robin", "    ch = adc_next(ch);\n    s_adc_ch = ch;", "    s_adc_ch = ch;"),
    ("adc_saturation", "if (s_adc_count[ch] != 0xFFu) s_adc_count[ch]++;", "s_adc_count[ch]++;"),
    ("adc_restart", "    if (s_adc_mask != 0u)                           /* the conversion under way (~28 us) */\n"
                    "        (void)wait_bits(ADC1_SR_ADDR, ADC_SR_EOC, ADC_SR_EOC, cycles_per_ms());\n", ""),
    ("reset_watchdog", "    RCC_CSR |= RCC_CSR_RMVF;\n", ""),
    ("reset_power", "    RCC_CSR |= RCC_CSR_RMVF;",                  # PINRSTF taken alone, though it comes with all
     "    if (csr & RCC_CSR_PINRSTF) s_reset_cause |= ROBOT_RESET_EXTERNAL;\n    RCC_CSR |= RCC_CSR_RMVF;"),
    ("watchdog_timeout", "    IWDG_PR = 0u;", "    IWDG_PR = 1u;"),
    ("spi_init", "(apb2_hz() >> (br + 1u)) > SPI_MAX_HZ", "(apb2_hz() >> (br + 1u)) > 2u * SPI_MAX_HZ"),
    ("spi_init", "    GPIOA_BSRR = RADIO_CSN;                         /* CSN high before the pin drives */\n", ""),
    ("spi_init", "SPI1_CR1 = SPI_CR1_MSTR | SPI_CR1_BR(br) | SPI_CR1_SSM | SPI_CR1_SSI | SPI_CR1_SPE;",
     "SPI1_CR1 = SPI_CR1_MSTR | SPI_CR1_BR(br) | SPI_CR1_SSM | SPI_CR1_SSI | SPI_CR1_SPE | SPI_CR1_CPHA;"),
    ("spi_hsi_clock", "while (br < 7u && (apb2_hz() >> (br + 1u)) > SPI_MAX_HZ) br++;", "br = apb2_hz() != 0u ? 2u : 2u;"),
    ("spi_transfer", "        if (rx != 0) rx[i] = byte;\n",
     "        if (rx != 0) rx[i] = byte;\n        GPIOA_BSRR = RADIO_CSN;\n        GPIOA_BSRR = RADIO_CSN << 16;\n"),
    ("spi_transfer", "        if (!wait_bits(SPI1_SR_ADDR, SPI_SR_RXNE, SPI_SR_RXNE, bound)) {",
     "        if (0) {"),
    ("spi_stuck", "            result = ROBOT_SPI_TIMEOUT;\n            break;\n        }\n        SPI1_DR",
     "            return ROBOT_SPI_TIMEOUT;\n        }\n        SPI1_DR"),
    ("spi_stuck", "    return cycles_per_ms() / 50u;", "    return cycles_per_ms() / 5u;"),
    ("radio_ce", "    if (on) GPIOB_BSRR = RADIO_CE;\n    else GPIOB_BRR = RADIO_CE;",
     "    if (on) GPIOB_BRR = RADIO_CE;\n    else GPIOB_BSRR = RADIO_CE;"),
    ("radio_irq", "    GPIOB_BSRR = RADIO_IRQ;                         /* the IRQ input's pull-up (ODR 1) */\n", ""),
    ("radio_irq", "(GPIOB_IDR & RADIO_IRQ) == 0u", "(GPIOB_IDR & RADIO_IRQ) != 0u"),
]


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)


def _link_test(build: Path, board_src: Path, out: Path) -> Path:
    """board_test with the given board file (the model and the driver compiled once, in build)."""
    board_obj = out / "robot_board_stm32f1.o"
    compile_c([*HOST, "-c", board_src, "-o", board_obj])
    exe = out / "board_test"
    compile_c([*HOST, build / "regmodel.o", build / "board_test.o", board_obj, "-o", exe])
    return exe


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot_stm32")
    for src in ("regmodel", "board_test"):
        compile_c([*HOST, "-c", MODEL_DIR / f"{src}.c", "-o", out / f"{src}.o"])
    return out


@pytest.fixture(scope="module")
def board_test(build):
    return _link_test(build, BOARD_SRC, build)


def run_case(exe: Path, case: str) -> subprocess.CompletedProcess:
    return _run([exe, case], timeout=CASE_TIMEOUT_S)


def test_case_list(board_test):
    """The driver's cases are the ones run here: none is left out."""
    done = _run([board_test, "--list"])
    assert done.returncode == 0 and done.stdout.split() == CASES


@pytest.mark.parametrize("case", CASES)
def test_board_case(board_test, case):
    done = run_case(board_test, case)
    assert not done.stderr, done.stderr                      # UBSan, ASan
    assert done.returncode == 0 and done.stdout.splitlines() == [f"ok {case}"], done.stdout


@pytest.mark.parametrize("case, text, defect", DEFECTS, ids=[f"{d[0]}-{i}" for i, d in enumerate(DEFECTS)])
def test_defect_fails_its_case(build, tmp_path, case, text, defect):
    """A copy of the board file with one defect: it still compiles, and its case reports a FAIL."""
    source = BOARD_SRC.read_text()
    assert source.count(text) == 1, f"defect anchor not found once: {text!r}"
    broken = tmp_path / "robot_board_stm32f1.c"
    broken.write_text(source.replace(text, defect))
    done = run_case(_link_test(build, broken, tmp_path), case)
    assert not done.stderr, done.stderr
    assert done.returncode == 1 and f"FAIL {case}:" in done.stdout, done.stdout


def test_board_compiles_for_cortex_m3(tmp_path):
    """The board file itself under the project's strict flags for the STM32F1 (no warning)."""
    compile_c([*ARM, *INCLUDES, "-c", BOARD_SRC, "-o", tmp_path / "robot_board_stm32f1.o"])


def _symbols(nm_out: str) -> dict[str, tuple[str, int]]:
    table = {}
    for line in nm_out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            table[parts[2]] = (parts[1], int(parts[0], 16))
    return table


def test_vector_table(tmp_path):
    """TIM2 (IRQ 28) and ADC1_2 (IRQ 18) are weak in the start-up and the board's handlers in an image."""
    startup = tmp_path / "startup.o"
    compile_c([*ARM, "-c", STM32_DIR / "startup_stm32f1.c", "-o", startup])
    weak = _symbols(_run(["arm-none-eabi-nm", startup]).stdout)
    for name in ("TIM2_IRQHandler", "ADC1_2_IRQHandler", "USART1_IRQHandler"):
        assert weak[name][0] == "W", f"{name} not a weak alias in startup_stm32f1.c"

    main = tmp_path / "main.c"
    main.write_text('#include "it3_hal.h"\n#include "robot_hal.h"\n'
                    "int main(void)\n{\n    hal_init();\n    robot_stepper_init();\n    robot_adc_start(3u);\n"
                    "    for (;;) robot_watchdog_kick();\n}\n")
    elf = tmp_path / "image.elf"
    compile_c([*ARM, *INCLUDES, "-nostartfiles", "--specs=nano.specs", f"-T{STM32_DIR / 'stm32f1.ld'}",
              "-Wl,--defsym=__it3_flash_size=64K", "-Wl,--defsym=__it3_ram_size=20K",
              "-Wl,--defsym=__it3_stack_min=1K", STM32_DIR / "startup_stm32f1.c", STM32_DIR / "hal_stm32f1.c",
              BOARD_SRC, main, "-o", elf])
    symbols = _symbols(_run(["arm-none-eabi-nm", elf]).stdout)
    table = tmp_path / "vectors.bin"
    compile_c(["arm-none-eabi-objcopy", "-O", "binary", "--only-section=.isr_vector", elf, table])
    vectors = struct.unpack(f"<{len(table.read_bytes()) // 4}I", table.read_bytes())
    for irq, name in ((18, "ADC1_2_IRQHandler"), (28, "TIM2_IRQHandler"), (37, "USART1_IRQHandler")):
        kind, address = symbols[name]
        assert kind == "T", f"{name}: {kind}, want the board's (or hal's) strong definition"
        assert vectors[16 + irq] == address | 1, f"IRQ {irq}: 0x{vectors[16 + irq]:08x}, want {name}"
    fault = symbols["Fault_Handler"][1] | 1
    assert all(v == fault for i, v in enumerate(vectors[16:]) if i not in (18, 28, 37))
