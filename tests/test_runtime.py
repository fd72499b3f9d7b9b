"""The C runtime on its own: templates/runtime/it3r_fixed.h and it3r_float.h, compiled with the
strict flags and unit-tested by tests/c/runtime_fixed_test.c and runtime_float_test.c.

The test programs take the runtime's contract from codegen/c_runtime.py as -D defines, check
every function against exact or bounded references (one FAIL line per failed check) and print a
hash of each function's results, which must agree between the builds: the portable and the AVR
forms of the products (-D__AVR__ on the host), the host and the ATmega328P (simavr).
docs/fixed-point.md, "The runtime".
"""

from __future__ import annotations

import re
import struct
import subprocess
from dataclasses import dataclass

import pytest

from codegen import c_runtime
from codegen.compiler import CFLAGS
from hil import emulators

from conftest import ROOT

RUNTIME = c_runtime.header_path("fixed").parent
FIXED_TEST = ROOT / "tests" / "c" / "runtime_fixed_test.c"
FLOAT_TEST = ROOT / "tests" / "c" / "runtime_float_test.c"

# gcc 12 warns falsely under -Wconversion on `c ? (uint16_t)(v << k) : (uint16_t)w` once
# -fsanitize=shift instruments the shift (it3r_scale16); the builds without the sanitizer keep it.
UBSAN = ["-fsanitize=undefined", "-fno-sanitize-recover=all"]
FIXED_UBSAN = [*UBSAN, "-Wno-conversion"]
SIMAVR_THIN = 10                 # the simavr run's sweeps are 2^-10 of the host's (a few seconds)
CROSS = {"arm": ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os"],
         "avr": ["avr-gcc", "-mmcu=atmega328p", "-Os"]}

# Not tested: scale16 with sh < -255, where its k = -sh, a uint8_t, wraps (e.g. scale16(1, -256) = 1):
# the planner's shifts stay within a few dozen places.
_FAIL = re.compile(r"FAIL (\w+): (.*) [ax]=(\S+) [by]=(\S+) got=(\S+) want=(\S+)")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass(frozen=True)
class Failure:
    name: str
    check: str
    a: int | float
    b: int | float
    got: int | float
    want: int | float


@dataclass
class Result:
    sums: dict[str, str]
    worst: dict[str, str]
    failures: list[Failure]


def _number(text: str) -> int | float:
    return int(text) if re.fullmatch(r"-?\d+", text) else float(text)


def parse(text: str, complete: bool = True) -> Result:
    """The test program's output; complete: every failure it counted is among the FAIL lines."""
    sums, worst, failures, counted = {}, {}, [], None
    for line in (_ANSI.sub("", ln).strip().removesuffix(".") for ln in text.splitlines()):   # simavr: "line."
        if m := _FAIL.fullmatch(line):
            failures.append(Failure(m[1], m[2], *(_number(v) for v in m.group(3, 4, 5, 6))))
        elif line.startswith("sum "):
            _, name, value = line.split()
            sums[name] = value
        elif line.startswith("worst "):
            what, value = line.removeprefix("worst ").rsplit(": ", 1)
            worst[what] = value
        elif m := re.fullmatch(r"checks (\d+) failures (\d+)", line):
            counted = int(m[2])
    assert counted is not None and (counted == len(failures) or not complete), \
        f"{counted} failures counted, {len(failures)} printed:\n{text[-2000:]}"
    return Result(sums, worst, failures)


def contract(**override) -> list[str]:
    """The runtime's contract (codegen/c_runtime.py) as -D defines, floats as exact hex literals."""
    values = {"TANH_X_FRAC": c_runtime.TANH_X_FRAC, "UNIT_FRAC": c_runtime.UNIT_FRAC, "EXT_BITS": c_runtime.EXT_BITS,
              "TANH_MAX": c_runtime.TANH_MAX, "TANH_ERROR_BOUND": c_runtime.TANH_ERROR_BOUND,
              "RECIP_REL_ERROR": c_runtime.RECIP_REL_ERROR, **override}
    return [f"-D{k}={v.hex() if isinstance(v, float) else v}" for k, v in values.items()]


def compile_c(source, out, cc=("gcc", "-O2"), flags=(), defines=None, link=True):
    cmd = [*cc, *CFLAGS, *flags, *(contract() if defines is None else defines), f"-I{RUNTIME}", str(source)]
    if link:
        cmd += ["-o", str(out), *(["-lm"] if cc[0] == "gcc" else [])]
    else:
        cmd += ["-c", "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0 and not done.stderr, f"{' '.join(cmd)}\n{done.stderr}"
    return out


def run_host(exe, complete: bool = True) -> tuple[int, Result]:
    done = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    assert not done.stderr, done.stderr                     # UBSan reports there
    return done.returncode, parse(done.stdout, complete)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return tmp_path_factory.mktemp("runtime")


@pytest.fixture(scope="module")
def fixed_portable(build):
    return run_host(compile_c(FIXED_TEST, build / "fixed_portable", flags=FIXED_UBSAN))


@pytest.fixture(scope="module")
def fixed_avr_forms(build):
    return run_host(compile_c(FIXED_TEST, build / "fixed_avr_forms", flags=[*FIXED_UBSAN, "-D__AVR__"]))


@pytest.fixture(scope="module")
def fixed_thin(build):
    """The portable build with the strict flags only (no sanitizer), sweeps as in simavr."""
    return run_host(compile_c(FIXED_TEST, build / "fixed_thin", flags=[f"-DTHIN={SIMAVR_THIN}"]))


def test_fixed_runtime(fixed_portable):
    """Every function of it3r_fixed.h against its reference, under UBSan; tanh within the contract."""
    status, result = fixed_portable
    assert not result.failures, "\n".join(map(str, result.failures[:50]))
    assert status == 0
    assert 0.0 < float(result.worst["tanh |error|"]) <= c_runtime.TANH_ERROR_BOUND
    assert result.worst["mulhi3 floor - result"] == "2"           # the documented "up to 2 less" is reached


def test_reciprocal_relative_error(fixed_portable):
    """recip_norm(m) = 2^63 / m within RECIP_REL_ERROR over a sweep of m in [2^31, 2^32).

    The C checks every m (|y m - 2^63| <= RECIP_REL_ERROR 2^63) and prints the worst |y m - 2^63|.
    """
    worst = int(fixed_portable[1].worst["recip_norm |y m - 2^63|"]) / 2.0 ** 63
    assert 0.0 < worst <= c_runtime.RECIP_REL_ERROR


def test_avr_products_give_the_portable_results(fixed_portable, fixed_avr_forms):
    """The #if defined(__AVR__) forms of the products on the host: bit-identical results."""
    portable, avr = fixed_portable[1], fixed_avr_forms[1]
    assert avr.sums == portable.sums
    assert avr.failures == portable.failures
    assert fixed_avr_forms[0] == fixed_portable[0]


@pytest.mark.emulator
@pytest.mark.parametrize("small", [False, True], ids=["fast", "small_code"])
def test_fixed_runtime_in_simavr(build, fixed_thin, small):
    """On the ATmega328P itself (simavr: 16-bit int, avr-gcc's products, tables in flash): the host's results,
    also in the small image (IT3R_SMALL_CODE: the helpers not inlined, their shifts not constants)."""
    sums, failures = {}, []
    for part in (1, 2, 3):                  # a part of the functions per image: the flash holds no more
        elf = compile_c(FIXED_TEST, build / f"fixed_avr_{int(small)}_{part}.elf", cc=CROSS["avr"],
                        flags=[f"-DTHIN={SIMAVR_THIN}", f"-DPART={part}", *(["-DIT3R_SMALL_CODE"] if small else [])])
        result = parse(emulators.run_simavr(elf, timeout_s=120))
        sums.update(result.sums)
        failures += result.failures
    host = fixed_thin[1]
    assert sums == host.sums
    assert failures == host.failures


def test_contract_defines_are_checked(build):
    """A runtime stated with the wrong tanh format or a tighter reciprocal bound fails the test program."""
    wrong = contract(TANH_X_FRAC=c_runtime.TANH_X_FRAC + 1, RECIP_REL_ERROR=2.0 ** -23)
    exe = compile_c(FIXED_TEST, build / "fixed_wrong", flags=[f"-DTHIN={SIMAVR_THIN}"], defines=wrong)
    _, result = run_host(exe, complete=False)
    failed = {f.name for f in result.failures}
    assert {"tanh", "recip_norm"} <= failed


def test_float_runtime(build):
    """Every function of it3r_float.h against its reference, under UBSan (with -Wconversion)."""
    status, result = run_host(compile_c(FLOAT_TEST, build / "float", flags=UBSAN))
    assert not result.failures and status == 0
    assert 0.0 < float(result.worst["tanh |error|"]) <= c_runtime.TANH_ERROR_BOUND


@pytest.mark.parametrize("source, target", [(FIXED_TEST, "host-avr-forms"), (FIXED_TEST, "arm"), (FIXED_TEST, "avr"),
                                            (FLOAT_TEST, "arm"), (FLOAT_TEST, "avr")],
                         ids=["fixed-host-avr-forms", "fixed-arm", "fixed-avr", "float-arm", "float-avr"])
def test_strict_build(build, source, target):
    """No warning under the strict flags: gcc with -D__AVR__ (no sanitizer), arm-none-eabi-gcc, avr-gcc."""
    cc, flags = (("gcc", "-O2"), ["-D__AVR__"]) if target == "host-avr-forms" else (CROSS[target], [])
    compile_c(source, build / f"{source.stem}-{target}.o", cc=cc, flags=flags, link=False)


def _c_array(header: str, name: str) -> list[str]:
    text = c_runtime.header_path(header).read_text()
    body = re.search(rf"\b{name}\[\d+\] = \{{(.*?)\}};", text, re.S)[1]
    return [v.strip() for v in body.split(",") if v.strip()]


def test_tanh_tables_match_contract():
    """c_runtime.tanh_table() is the headers' table: Q1.30 rounded (fixed), float32 (float); the slopes too."""
    nodes = c_runtime.tanh_table()
    one = 2 ** c_runtime.UNIT_FRAC
    assert len(nodes) == c_runtime.TANH_MAX * c_runtime.TANH_SEGMENTS_PER_UNIT + 1
    assert [int(v) for v in _c_array("fixed", "it3r_tanh_table")] == [round(t * one) for t in nodes]
    assert [int(v) for v in _c_array("fixed", "it3r_tanh_slope")] == [
        round((1.0 - t * t) / c_runtime.TANH_SEGMENTS_PER_UNIT * one) for t in nodes]

    def f32(x):
        return struct.unpack("f", struct.pack("f", x))[0]
    assert [f32(float(v.removesuffix("f"))) for v in _c_array("float", "it3r_tanh_table")] == [f32(t) for t in nodes]
