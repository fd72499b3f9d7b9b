"""The NRF24L01 driver (firmware/apps/patrol_robot/nrf24l01.[ch]) on the host.

tests/c/nrf24l01_test.c holds a byte-level model of the part behind a fake robot_spi_transfer
(registers, FIFOs, STATUS bits, the IRQ pin, CE, an 'air' that acknowledges or drops attempts, a
missing part, a plain nRF24L01, a stuck part, a stuck SPI) and the checks, one process per test,
built with the strict flags and UBSan.  Beside them: the driver compiles for the ATmega328P and the
Cortex-M3 with the strict flags, and each test fails on a driver broken where it looks (the
mutations below).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from codegen.compiler import CFLAGS

from conftest import ROOT, compile_c, require_tool

APP = ROOT / "firmware" / "apps" / "patrol_robot"
DRIVER = APP / "nrf24l01.c"
HARNESS = ROOT / "tests" / "c" / "nrf24l01_test.c"
HOST = ["gcc", "-O1", "-fsanitize=undefined", "-fno-sanitize-recover=all"]
TARGETS = {"avr": (["avr-gcc", "-mmcu=atmega328p", "-Os"], APP / "boards" / "atmega328p"),
           "arm": (["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os"], APP / "boards" / "stm32f1")}

TESTS = ["init_registers", "init_prx", "missing_part", "plain_nrf24l01", "bad_config", "send_sent",
         "send_retransmits", "send_lost", "stuck_part", "spi_error", "ack_payload", "prx_receive", "bad_width",
         "irq_polling", "flush_ack", "retry_init"]

# (what breaks, text of the driver, its replacement, the test that must then fail)
MUTATIONS = [
    ("no read-back", "        if (back[i] != value[i]) rc = NRF24L01_ERR_MISSING;\n", "", "plain_nrf24l01"),
    ("power-on wait 300 ms", "return init_part(config, POWER_ON_US);", "return init_part(config, 3u * POWER_ON_US);",
     "missing_part"),
    ("retry with the power-on wait", "return init_part(config, 0u);", "return init_part(config, POWER_ON_US);",
     "retry_init"),
    ("FLUSH_TX not sent", "    return command(CMD_FLUSH_TX, NULL, NULL, 0u, NULL);\n}", "    return NRF24L01_OK;\n}",
     "flush_ack"),
    ("PRX TX_DS not cleared", "s_radio.role == NRF24L01_PRX ? (uint8_t)(STATUS_RX_DR | STATUS_TX_DS) : STATUS_RX_DR",
     "STATUS_RX_DR", "prx_receive"),
    ("1-byte CRC", "#define CONFIG_CRCO     0x04u", "#define CONFIG_CRCO     0x00u", "init_registers"),
    ("250 kbps as 2 Mbps", "{RF_DR_LOW, 0u, RF_DR_HIGH}", "{RF_DR_HIGH, 0u, RF_DR_HIGH}", "init_registers"),
    ("no power-up wait", "    wait_us(POWER_UP_US);\n", "", "init_registers"),
    ("RX address not the TX one", "{REG_TX_ADDR, REG_RX_ADDR_P0}", "{REG_TX_ADDR, REG_RX_ADDR_P0 + 1u}",
     "init_registers"),
    ("no FLUSH_RX", "{CMD_FLUSH_TX, CMD_FLUSH_RX}", "{CMD_FLUSH_TX, CMD_FLUSH_TX}", "init_registers"),
    ("no auto-ack", "        {REG_EN_AA, PIPE0},", "        {REG_EN_AA, 0x00u},", "init_registers"),
    ("ACTIVATE always", "    if (rc == NRF24L01_ERR_MISSING) {\n        uint8_t key", "    if (1) {\n        uint8_t key",
     "init_registers"),
    ("ARD not checked", "c->rate == NRF24L01_250KBPS ? 5u : 1u", "c->rate == NRF24L01_250KBPS ? 1u : 1u", "bad_config"),
    ("CE pulse 2 us", "#define CE_PULSE_US     15u", "#define CE_PULSE_US     2u", "send_sent"),
    ("TX_DS not cleared", "            if (rc == NRF24L01_OK) rc = write_reg(REG_STATUS, STATUS_TX_DS);\n", "",
     "send_sent"),
    ("retransmits not counted", "s_radio.counters.retransmits += (uint32_t)(observe & 0x0Fu);",
     "s_radio.counters.retransmits += 0u * observe;", "send_retransmits"),
    ("lost packet not flushed",
     "            if (rc == NRF24L01_OK) rc = command(CMD_FLUSH_TX, NULL, NULL, 0u, NULL);   /* the packet given up */\n",
     "", "send_lost"),
    ("no TX timeout", "if ((uint32_t)(hal_cycles() - s_radio.sent_at) > s_radio.tx_bound) {",
     "if (0) {", "stuck_part"),
    ("width not checked", "    if (width != NRF24L01_PAYLOAD) {", "    if (width > NRF24L01_PAYLOAD) {", "bad_width"),
    ("IRQ shortcut misses the FIFO's rest", "if (s_radio.use_irq && !s_radio.rx_more && !robot_radio_irq()) return 0;",
     "if (s_radio.use_irq && !robot_radio_irq()) return 0;", "prx_receive"),
    ("PRX not listening", "    if (config->role == NRF24L01_PRX) robot_radio_ce(1u);", "", "init_prx"),
    ("IRQ pin ignored", "    if (s_radio.use_irq && !robot_radio_irq()) {\n        rc = NRF24L01_BUSY;",
     "    if (0) {\n        rc = NRF24L01_BUSY;", "irq_polling"),
]


@pytest.fixture(scope="module")
def board_dir(tmp_path_factory) -> Path:
    """An empty robot_board.h: the driver uses no board constant (robot_hal.h includes it)."""
    d = tmp_path_factory.mktemp("nrf-board")
    (d / "robot_board.h").write_text("/* the portable driver uses no board constant */\n")
    return d


def _build(board_dir: Path, driver: Path, exe: Path) -> Path:
    compile_c([*HOST, *CFLAGS, f"-I{APP}", f"-I{board_dir}", f"-I{ROOT / 'firmware' / 'core'}", str(HARNESS), str(driver),
         "-o", str(exe)])
    return exe


@pytest.fixture(scope="module")
def nrf_test(board_dir, tmp_path_factory):
    require_tool("gcc")
    return _build(board_dir, DRIVER, tmp_path_factory.mktemp("nrf") / "nrf24l01_test")


def _run(exe: Path, *names: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *names], capture_output=True, text=True, timeout=120)


def test_the_list_is_the_programs(nrf_test):
    done = _run(nrf_test, "--list")
    assert done.returncode == 0 and done.stdout.split() == TESTS


@pytest.mark.parametrize("name", TESTS)
def test_driver_on_the_model(nrf_test, name):
    done = _run(nrf_test, name)
    assert not done.stderr, done.stderr[-3000:]
    assert done.returncode == 0 and done.stdout == f"ok {name}\n", done.stdout[-3000:]


@pytest.mark.parametrize("what, old, new, test", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_a_broken_driver_fails(board_dir, tmp_path, what, old, new, test):
    text = DRIVER.read_text()
    assert text.count(old) == 1, f"test bug: the mutation's text is not once in {DRIVER.name}"
    mutant = tmp_path / DRIVER.name
    mutant.write_text(text.replace(old, new))
    exe = _build(board_dir, mutant, tmp_path / "mutant")
    done = _run(exe, test)
    assert done.returncode != 0 and f"FAIL {test}:" in done.stdout, done.stdout[-2000:]


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_cross_build_strict(tmp_path, target):
    """The driver compiles for each board's MCU with the strict flags, no warning."""
    cmd, board = TARGETS[target]
    require_tool(cmd[0])
    compile_c([*cmd, *CFLAGS, f"-I{APP}", f"-I{board}", f"-I{ROOT / 'firmware' / 'core'}", "-c", str(DRIVER),
         "-o", str(tmp_path / "nrf24l01.o")])
