"""The patrol robot's ATmega328P board layer (firmware/apps/patrol_robot/boards/atmega328p/) on the host.

robot_board_atmega328p.c is compiled unchanged with the host gcc and the strict flags against the
stand-in avr-libc headers of tests/c/robot_avr_regmodel/, whose register model reacts to the
board's accesses (Timer1 compare and the STEP/DIR/EN pins, a TWI bus with an MPU6050-like slave,
the ADC, the USART transmitter, the watchdog); tests/c/robot_avr_regmodel/robot_board_test.c holds
the checks, one process per test.  Beside them: the board file compiles with avr-gcc under the
strict flags, its interrupts call no function, the stand-in headers mean what avr-libc's mean, and
each test fails on a board file broken where it looks (the mutations below).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from codegen.compiler import CFLAGS

from conftest import ROOT, compile_c, require_tool

BOARD_DIR = ROOT / "firmware" / "apps" / "patrol_robot" / "boards" / "atmega328p"
BOARD = BOARD_DIR / "robot_board_atmega328p.c"
MODEL = ROOT / "tests" / "c" / "robot_avr_regmodel"
INCLUDES = [f"-I{MODEL}", f"-I{ROOT / 'firmware' / 'core'}", f"-I{ROOT / 'firmware' / 'apps' / 'patrol_robot'}",
            f"-I{BOARD_DIR}"]
HOST = ["gcc", "-O2", "-fsanitize=undefined", "-fno-sanitize-recover=all"]
AVR = ["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os"]

TESTS = ["stepper_init", "stepper_enable", "stepper_forward_left", "stepper_reverse_right", "stepper_intervals",
         "stepper_retime_shorter", "stepper_retime_longer", "stepper_retime_reverse", "stepper_retime_due",
         "stepper_retime_from_standstill", "stepper_retime_sweep", "stepper_stop", "stepper_both_channels",
         "stepper_timer_temp",
         "i2c_init", "i2c_who_am_i", "i2c_write", "i2c_burst_blocking", "i2c_burst_async", "i2c_nack",
         "i2c_timeout_blocking", "i2c_timeout_async", "i2c_busy_refused", "i2c_bus_errors",
         "adc_round_robin", "adc_count_saturates", "adc_restart",
         "uart_order", "uart_full_drops", "reset_cause", "watchdog",
         "spi_init", "spi_transfer", "spi_stuck", "radio_ce", "radio_irq"]

# (what breaks, text of the board file, its replacement, the test that must then fail)
MUTATIONS = [
    ("enable polarity", "if (on) PORTB &= (uint8_t)~BIT(STEPPER_EN); else PORTB |= BIT(STEPPER_EN);",
     "if (!on) PORTB &= (uint8_t)~BIT(STEPPER_EN); else PORTB |= BIT(STEPPER_EN);", "stepper_enable"),
    ("EN output before high",
     "    PORTB |= BIT(STEPPER_EN);                       /* high before output: never a low glitch */\n"
     "    DDRB |= BIT(STEPPER_EN);", "    DDRB |= BIT(STEPPER_EN);\n    PORTB |= BIT(STEPPER_EN);", "stepper_init"),
    ("right motor not mirrored", "if (reverse) PORTD |= BIT(DIR_RIGHT); else PORTD &= (uint8_t)~BIT(DIR_RIGHT);",
     "if (reverse) PORTD &= (uint8_t)~BIT(DIR_RIGHT); else PORTD |= BIT(DIR_RIGHT);", "stepper_reverse_right"),
    ("position counts up only", "if (s->reverse) s->position--; else s->position++;", "s->position++;",
     "stepper_reverse_right"),
    ("long interval split", "waits = (interval_ticks >> 15) - 1u;", "waits = (interval_ticks >> 16);",
     "stepper_intervals"),
    ("minimum interval", "interval_ticks < ROBOT_STEP_MIN_TICKS) interval_ticks = ROBOT_STEP_MIN_TICKS;",
     "interval_ticks < 100u) interval_ticks = 100u;", "stepper_intervals"),
    ("no pulse width", "for (n = STEP_PULSE_TICKS; n != 0u", "for (n = 0u; n != 0u", "stepper_forward_left"),
    ("TEMP not restored", "        s->pending = 0u;\n    }\n    TCNT1H = temp;\n", "        s->pending = 0u;\n    }\n",
     "stepper_timer_temp"),
    ("running channel restarted", "} else if (TIMSK1 & compare_bit) {", "} else if (0) {",
     "stepper_retime_shorter"),
    ("re-timing removed", "    if (TIFR1 & due) return;", "    if ((TIFR1 & due) || 1) return;",
     "stepper_retime_shorter"),
    ("re-timing removed, slowing down", "    if (TIFR1 & due) return;", "    if ((TIFR1 & due) || 1) return;",
     "stepper_retime_longer"),
    ("re-timing removed, from a standstill", "    if (TIFR1 & due) return;", "    if ((TIFR1 & due) || 1) return;",
     "stepper_retime_from_standstill"),
    ("a match while re-timing not undone",
     "        if (ch == 0u) OCR1A = compare; else OCR1B = compare;\n        return;", "", "stepper_retime_sweep"),
    ("no minimum from now",
     "left = interval_ticks > since + ROBOT_STEP_MIN_TICKS ? interval_ticks - since : ROBOT_STEP_MIN_TICKS;",
     "left = interval_ticks > since + 32u ? interval_ticks - since : 32u;", "stepper_retime_shorter"),
    ("re-timed from the command", "since = current > remaining ? current - remaining : 0u;",
     "since = current > remaining ? 0u : 0u;", "stepper_retime_shorter"),
    ("half-wrap waits left out", "remaining = (uint32_t)(uint16_t)(compare - now) + s->waits_left * STEP_HALF_WRAP;",
     "remaining = (uint32_t)(uint16_t)(compare - now);", "stepper_retime_shorter"),
    ("DIR left to the pulse", "        if (reverse != s->reverse) {", "        if (0) {", "stepper_retime_reverse"),
    ("stop ignored", "        TIMSK1 &= (uint8_t)~compare_bit;\n        s->pending = 0u;", "        s->pending = 0u;",
     "stepper_stop"),
    ("all Timer1 flags cleared", "TIFR1 = BIT(OCF1A);", "TIFR1 |= BIT(OCF1A);", "stepper_stop"),
    ("100 kHz", "#define TWI_HZ 400000UL", "#define TWI_HZ 100000UL", "i2c_init"),
    ("NACK taken for OK", "    case TW_MT_DATA_NACK:\n        twi_finish(ROBOT_I2C_NACK);",
     "    case TW_MT_DATA_NACK:\n        twi_finish(ROBOT_I2C_OK);", "i2c_nack"),
    ("bus error taken for OK", "no state of a master */\n        twi_finish(ROBOT_I2C_BUS);",
     "no state of a master */\n        twi_finish(ROBOT_I2C_OK);", "i2c_bus_errors"),
    ("10 ms step bound", "#define TWI_STEP_CYCLES (F_CPU / 1000UL)", "#define TWI_STEP_CYCLES (F_CPU / 100UL)",
     "i2c_timeout_blocking"),
    ("TWI not released", "    (void)twi_stop_done();\n    TWCR = 0u;",
     "    (void)twi_stop_done();\n    TWCR = BIT(TWEN);", "i2c_timeout_blocking"),
    ("steps unbounded", "    if (--s_twi.steps_left == 0u) {", "    if (--s_twi.steps_left == 0u && 0) {",
     "i2c_bus_errors"),
    ("no async timeout", "if ((uint32_t)(hal_cycles() - s_twi.started) <= TWI_ASYNC_CYCLES) return ROBOT_I2C_BUSY;",
     "return ROBOT_I2C_BUSY;", "i2c_timeout_async"),
    ("write during a transfer", "    if (s_twi.result == ROBOT_I2C_BUSY) return ROBOT_I2C_BUS;\n", "",
     "i2c_busy_refused"),
    ("one ADC input only", "    input = s_adc_following[input];\n", "", "adc_round_robin"),
    ("AREF", "#define ADC_MUX_AVCC BIT(REFS0)", "#define ADC_MUX_AVCC 0u", "adc_round_robin"),
    ("prescaler 64", "| BIT(ADPS2) | BIT(ADPS1) | BIT(ADPS0))", "| BIT(ADPS2) | BIT(ADPS1))", "adc_round_robin"),
    ("count wraps", "if (s_adc_new[input] != 255u) s_adc_new[input]++;", "s_adc_new[input]++;",
     "adc_count_saturates"),
    ("ring overfilled", "if ((uint8_t)(head - s_tx_tail) >= UART_RING) return;",
     "if ((uint8_t)(head - s_tx_tail) > UART_RING) return;", "uart_full_drops"),
    ("UDRE left on", "    if (tail == s_tx_head) UCSR0B &= (uint8_t)~BIT(UDRIE0);    /* empty: no more interrupts */\n",
     "", "uart_order"),
    ("brown-out taken for external", "if (s_reset_flags & BIT(BORF)) cause |= ROBOT_RESET_BROWNOUT;",
     "if (s_reset_flags & BIT(BORF)) cause |= ROBOT_RESET_EXTERNAL;", "reset_cause"),
    ("watchdog stopped before WDRF cleared",
     "    MCUSR = 0u;                                     /* WDRF first: while it is set WDE stays on */\n"
     "    wdt_disable();", "    wdt_disable();\n    MCUSR = 0u;", "reset_cause"),
    ("15 ms watchdog", "wdt_enable(WDTO_30MS);", "wdt_enable(WDTO_15MS);", "watchdog"),
    ("SPI at clk/16", "SPCR = (uint8_t)(BIT(SPE) | BIT(MSTR));", "SPCR = (uint8_t)(BIT(SPE) | BIT(MSTR) | BIT(SPR0));",
     "spi_init"),
    ("SPI mode 1", "SPCR = (uint8_t)(BIT(SPE) | BIT(MSTR));", "SPCR = (uint8_t)(BIT(SPE) | BIT(MSTR) | BIT(CPHA));",
     "spi_init"),
    ("SS an input", "DDRB |= (uint8_t)(BIT(RADIO_CSN) | BIT(RADIO_CE)", "DDRB |= (uint8_t)((0u) | BIT(RADIO_CE)",
     "spi_transfer"),
    ("CSN low before output", "    PORTB |= BIT(RADIO_CSN);                        /* high before output",
     "    PORTB &= (uint8_t)~BIT(RADIO_CSN);              /* high before output", "spi_init"),
    ("CSN held across bytes only", "        if (rx != NULL) rx[i] = byte;\n",
     "        if (rx != NULL) rx[i] = byte;\n        PORTB |= BIT(RADIO_CSN);\n        PORTB &= (uint8_t)~BIT(RADIO_CSN);\n",
     "spi_transfer"),
    ("answer read too early", "polls != 0u && !(SPSR & BIT(SPIF))", "polls != 0u && 0", "spi_transfer"),
    ("CSN not released on a timeout", "            result = ROBOT_SPI_TIMEOUT;\n            break;",
     "            return ROBOT_SPI_TIMEOUT;", "spi_stuck"),
    ("no timeout", "        if (polls == 0u) {", "        if (0) {", "spi_stuck"),
    ("CE inverted", "if (on) PORTB |= BIT(RADIO_CE); else PORTB &= (uint8_t)~BIT(RADIO_CE);",
     "if (!on) PORTB |= BIT(RADIO_CE); else PORTB &= (uint8_t)~BIT(RADIO_CE);", "radio_ce"),
    ("IRQ without pull-up", "    PORTD |= BIT(RADIO_IRQ);                        /* pull-up", "    /* pull-up", "radio_irq"),
    ("IRQ active high", "(PIND & BIT(RADIO_IRQ)) == 0u", "(PIND & BIT(RADIO_IRQ)) != 0u",
     "radio_irq"),
]


def _run(exe: Path, *names: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *names], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def model_objects(tmp_path_factory):
    """The register model and the test driver, compiled once (strict flags, UBSan)."""
    require_tool("gcc")
    out = tmp_path_factory.mktemp("robot_avr_regmodel")
    objects = []
    for source in (MODEL / "regmodel.c", MODEL / "robot_board_test.c"):
        obj = out / f"{source.stem}.o"
        compile_c([*HOST, *CFLAGS, *INCLUDES, "-c", str(source), "-o", str(obj)])
        objects.append(obj)
    return out, objects


def _build(model_objects, board_source: Path, name: str) -> Path:
    out, objects = model_objects
    obj, exe = out / f"{name}-board.o", out / name
    compile_c([*HOST, *CFLAGS, *INCLUDES, "-c", str(board_source), "-o", str(obj)])
    compile_c([*HOST, str(obj), *map(str, objects), "-o", str(exe)])
    return exe


@pytest.fixture(scope="module")
def board_test(model_objects):
    return _build(model_objects, BOARD, "robot_board_test")


def test_the_list_is_the_programs(board_test):
    """Every test of robot_board_test.c runs here (and no name here is missing there)."""
    done = _run(board_test, "--list")
    assert done.returncode == 0 and done.stdout.split() == TESTS


# Known defects of the board file, each test failing on it until the board is fixed (strict: then the mark must go).
KNOWN_DEFECTS: dict[str, str] = {}   # test name -> the board's known defect it shows (xfail, strict: a fix fails it)


@pytest.mark.parametrize("name", [pytest.param(t, marks=pytest.mark.xfail(reason=KNOWN_DEFECTS[t], strict=True))
                                  if t in KNOWN_DEFECTS else t for t in TESTS])
def test_board_on_the_register_model(board_test, name):
    done = _run(board_test, name)
    assert not done.stderr, done.stderr[-3000:]                 # UBSan reports there
    assert done.returncode == 0 and done.stdout == f"ok {name}\n", done.stdout[-3000:]


@pytest.mark.parametrize("what, old, new, test", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_a_broken_board_fails(model_objects, tmp_path, what, old, new, test):
    """The test that looks at `what` fails once the board file is broken there."""
    text = BOARD.read_text()
    assert text.count(old) == 1, f"test bug: the mutation's text is not once in {BOARD.name}"
    mutant = tmp_path / BOARD.name
    mutant.write_text(text.replace(old, new))
    exe = _build(model_objects, mutant, "mutant")
    done = _run(exe, test)
    assert done.returncode != 0 and f"FAIL {test}:" in done.stdout, done.stdout[-2000:]


def test_avr_build_strict(tmp_path):
    """avr-gcc -Os with the strict flags, no warning; the interrupts call nothing (no registers saved for a call);
    the reset flags are saved from .init3 into .noinit (avr-libc clears .bss after .init3)."""
    cc, objdump = require_tool("avr-gcc"), require_tool("avr-objdump")
    obj = tmp_path / "robot_board.o"
    compile_c([cc, *AVR[1:], *CFLAGS, *INCLUDES[1:], "-c", str(BOARD), "-o", str(obj)])
    listing = subprocess.run([objdump, "-d", str(obj)], capture_output=True, text=True, check=True).stdout
    bodies = dict(re.findall(r"<(__vector_\d+)>:\n(.*?)(?:\n\n|\Z)", listing, re.S))
    # TIMER1_COMPA 11, TIMER1_COMPB 12, USART_UDRE 19, ADC 21, TWI 24
    assert sorted(bodies) == ["__vector_11", "__vector_12", "__vector_19", "__vector_21", "__vector_24"]
    for vector, body in bodies.items():
        assert "call" not in body, f"{vector} calls a function"
        assert body.rstrip().endswith("reti"), vector
    symbols = subprocess.run([objdump, "-t", str(obj)], capture_output=True, text=True, check=True).stdout
    init3 = subprocess.run([objdump, "-dr", "-j", ".init3", str(obj)], capture_output=True, text=True,
                           check=True).stdout
    target = re.search(r"R_AVR_CALL\s+\.text\+0x([0-9a-f]+)", init3)
    saver = re.search(r"^([0-9a-f]+) .*\.text\s+\S+\s+robot_board_save_reset_flags$", symbols, re.M)
    assert target and saver and int(target[1], 16) == int(saver[1], 16), init3
    assert re.search(r"\.noinit\s+\S+\s+s_reset_flags", symbols)


def _defines(text: str) -> dict[str, str]:
    return dict(re.findall(r"^#define[ \t]+(\w+)[ \t]+(.+?)[ \t]*$", text, re.M))


def _meaning(value: str) -> int | tuple[str, int] | None:
    """A define's value as a number, or ("8"/"16", data-space address) for a register; None otherwise."""
    if re.fullmatch(r"0x[0-9A-Fa-f]+|\d+", value):
        return int(value, 0)
    if m := re.fullmatch(r"_SFR_(MEM|IO)(8|16)\((0x[0-9A-Fa-f]+)\)", value):
        return m[2], int(m[3], 16) + (0x20 if m[1] == "IO" else 0)
    return None


def test_stand_in_headers_match_avr_libc(tmp_path):
    """Each register, bit, status code and timeout of the stand-in headers has avr-libc's value (ATmega328P)."""
    cc = require_tool("avr-gcc")
    probe = tmp_path / "probe.c"
    probe.write_text("#include <avr/io.h>\n#include <avr/wdt.h>\n#include <util/twi.h>\n")
    real = _defines(subprocess.run([cc, "-mmcu=atmega328p", "-dM", "-E", str(probe)], capture_output=True,
                                   text=True, check=True).stdout)
    checked = 0
    for header in ("avr/io.h", "avr/wdt.h", "util/twi.h"):
        for name, value in _defines((MODEL / header).read_text()).items():
            meaning = _meaning(value)
            if meaning is None:                     # the model's own macros, TW_STATUS
                continue
            assert name in real, f"{header}: {name} is not avr-libc's"
            theirs = real[name]
            while theirs in real:                   # an alias: PB0 is PORTB0
                theirs = real[theirs]
            if bits := re.fullmatch(r"\(((?:\s*_BV\(\w+\)\s*\|?)+)\)", theirs):    # TW_STATUS_MASK
                theirs = str(sum(1 << int(real[bit]) for bit in re.findall(r"_BV\((\w+)\)", bits[1])))
            assert _meaning(theirs) == meaning, f"{header}: {name} = {value}, avr-libc {theirs}"
            checked += 1
    assert checked > 100
