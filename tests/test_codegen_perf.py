"""The fast fixed-point arithmetic of the generated C: target variants, precision, the AVR image in QEMU.

docs/fixed-point.md ("Products", "The IT3FLS in C", "Precision of the FLS")
describes what these tests hold the C to.
"""

import json
import subprocess

import numpy as np
import pytest

from codegen.config import load_config
from codegen.fls import IT3FLS
from codegen.fileio import write_directory
from codegen.lower import build_plan
from codegen.ranges import closed_loop_ranges
from codegen.render import render
from codegen.simulate import build_scenario
from codegen.compiler import CFLAGS
from codegen.verify import HARNESS, CLibrary

from conftest import EXAMPLES, MINIMAL_CONFIG

EPS = 2.0 ** -17        # half an LSB of the FLS's Q0.16 words


def _generate(tmp, cfg, scenario, prefix):
    plan = build_plan(scenario.controller, closed_loop_ranges(scenario), prefix, "fixed")
    files = render(plan)
    write_directory(files, tmp / "gen")
    return plan, json.loads(files["layout.json"])


def _shared(gen, build, prefix, *flags):
    """The generated C and verify's harness as a shared library (gcc, verify's warning flags)."""
    build.mkdir(parents=True, exist_ok=True)
    (build / "harness.c").write_text(HARNESS.format(p=prefix))
    lib = build / f"lib{prefix}.so"
    subprocess.run(["gcc", *CFLAGS, "-O2", "-fPIC", "-shared", *flags, f"-I{gen}", str(gen / f"{prefix}_controller.c"),
                    str(build / "harness.c"), "-o", str(lib)], check=True, capture_output=True, text=True)
    return lib


@pytest.fixture(scope="module")
def example2(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("example2")
    cfg = load_config(EXAMPLES / "flexible_joint.toml")
    scenario = build_scenario(cfg, duration=0.5)
    plan, layout = _generate(tmp, cfg, scenario, "pf")
    return tmp, cfg, scenario, plan, layout


def test_avr_products_are_bit_identical(example2):
    """The AVR forms of the products (#if defined(__AVR__)) give the portable forms' results.

    Built for the host twice, with and without __AVR__ defined, the step gives
    the same outputs and the same state, bit for bit, over a closed-loop run.
    """
    tmp, cfg, scenario, plan, layout = example2
    libs = [CLibrary(_shared(tmp / "gen", tmp / name, "pf", *flags), layout)
            for name, flags in (("portable", ()), ("avr", ("-D__AVR__",)))]
    states = [lib.new_state() for lib in libs]
    from codegen.simulate import run
    recorded = []
    run(scenario, on_step=lambda k, y, refs, *rest: recorded.append((y.copy(), [r.copy() for r in refs])))
    for y, refs in recorded:
        outs = [lib.step(st, y, refs) for lib, st in zip(libs, states)]
        assert outs[0].tolist() == outs[1].tolist()
    assert bytes(states[0]) == bytes(states[1])
    assert libs[0].overflow_count(states[0]) == 0


@pytest.fixture(scope="module")
def minimal(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("minimal")
    (tmp / "design.toml").write_text(MINIMAL_CONFIG.replace("u_limit = 50.0", "u_limit = 10000.0"))
    cfg = load_config(tmp / "design.toml")
    scenario = build_scenario(cfg)
    plan, layout = _generate(tmp, cfg, scenario, "pm")
    return cfg, scenario, plan, CLibrary(_shared(tmp / "gen", tmp / "build", "pm"), layout)


def test_fls_precision_regression(minimal):
    """Measured precision of the 16-bit FLS, far inside the derived worst case.

    Same setting as test_c_fls_matches_reference_within_lsb_bound (first step,
    â_C = -u (b + eps)), 400 fixed random inputs and consequents: the measured
    maximum is 6.1 eps max|theta| (eps = 2^-17), the derived first-order bound
    (numeric.fls_zeta_error) 230 eps. A regression of the arithmetic (a lost
    scaling, a misplaced rounding) shows here long before it reaches that bound.
    """
    cfg, scenario, plan, clib = minimal
    ch = cfg.channels[0]
    fls = IT3FLS.from_spec(ch.fls_a.spec())
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(400):
        x = rng.uniform(-1.2, 1.2, 2)
        theta = rng.uniform(-1, 1, fls.n_params) * 0.5 * plan.channels[0].signals["numerator"].range
        state = clib.new_state()
        clib.set_acc_values(state, clib.layout["channels"][0]["accs"]["theta_a"], theta)
        refs = [np.array([x[0] * 0.5, x[1] * 0.5, 0.0])]
        u = clib.step(state, *clib.quantize(np.array([x[0] * 0.5]), refs))[0]
        err = abs(-u * (ch.b + ch.epsilon) - fls.output(np.clip(x, -1, 1), theta))
        worst = max(worst, err / np.max(np.abs(theta)))
    assert worst <= 12 * EPS, worst / EPS


def test_updates_below_one_lsb_accumulate(minimal):
    """(36) does not stall: increments far below theta's LSB add up as in the float reference.

    A constant tiny output error keeps s, hence ts gamma s zeta, below 1/20 of
    the high word's LSB at every step (rounded into the high word alone, every
    one would be lost); after 400 steps the consequents of the C have moved as
    the reference's, by a good fraction of an LSB (the low word carries them).
    """
    cfg, scenario, plan, clib = minimal
    acc = plan.channels[0].fls[0].theta
    lsb = 2.0 ** -acc.frac
    ref = scenario.controller
    ref_state = ref.initial_state()
    state = clib.new_state()
    refs = [np.array([0.1, 0.0, 0.0])]
    y = np.array([0.1 + 2e-6])
    y_q, refs_q = clib.quantize(y, refs)
    largest_step = 0.0
    for _ in range(400):
        before = ref_state[0].theta_a.copy()
        _, ref_state, _ = ref.step(ref_state, y_q, refs_q)
        largest_step = max(largest_step, float(np.max(np.abs(ref_state[0].theta_a - before))))
        clib.step(state, y_q, refs_q)
    moved_ref = ref_state[0].theta_a - ref.initial_state()[0].theta_a
    moved_c = clib.acc_values(state, clib.layout["channels"][0]["accs"]["theta_a"]) - ref.initial_state()[0].theta_a
    assert largest_step < 0.05 * lsb                       # every increment far below one LSB of the high word
    assert np.max(np.abs(moved_ref)) > 0.3 * lsb           # ... adding up
    np.testing.assert_allclose(moved_c, moved_ref, rtol=0, atol=0.02 * np.max(np.abs(moved_ref)))


def _avr_bench_image(tmp_path_factory, name: str):
    """An example's fixed-point sparse ATmega328P BENCH image (50 recorded closed-loop steps)."""
    from codegen.firmware import TARGETS, bench_inputs, glue_files, make
    from codegen.simulate import record_measurements
    tmp = tmp_path_factory.mktemp("bench-atmega328p")
    cfg = load_config(EXAMPLES / f"{name}.toml")
    scenario = build_scenario(cfg)
    plan = build_plan(scenario.controller, closed_loop_ranges(scenario), "ctl", "fixed")
    files = render(plan)
    layout = json.loads(files["layout.json"])
    recorded = record_measurements(build_scenario(cfg, duration=2.0))[1]
    write_directory({**files, **glue_files(layout, bench_inputs(recorded, layout, 50))}, tmp / "gen")
    return make(tmp / "gen", tmp / "build", TARGETS["atmega328p"], bench=True)


@pytest.fixture(scope="module")
def example2_bench_image(tmp_path_factory):
    return _avr_bench_image(tmp_path_factory, "flexible_joint")


def _reachable_calls(elf, root: str) -> set[str]:
    """The functions a function of an AVR image calls, directly or not (from its disassembly)."""
    import re
    text = subprocess.run(["avr-objdump", "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    calls: dict[str, set[str]] = {}
    current = None
    for line in text.splitlines():
        if m := re.match(r"[0-9a-f]+ <([^>]+)>:", line):
            current = calls.setdefault(m.group(1), set())
        elif current is not None and (m := re.search(r"\b(?:r?call|r?jmp)\s.*<([^>+]+)(?:\+0x[0-9a-f]+)?>", line)):
            current.add(m.group(1))
    seen, todo = set(), [root]
    while todo:
        f = todo.pop()
        for g in calls.get(f, ()):
            if g not in seen:
                seen.add(g)
                todo.append(g)
    return seen - {root}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["patrol_robot", "flexible_joint"])
def test_avr_step_has_no_64_bit_arithmetic(name, tmp_path_factory):
    """No int64 on the AVR: nothing the step reaches calls one of libgcc's 64-bit routines (__muldi3,
    __mulsidi3, __ashldi3, __ashrdi3, __lshrdi3, __adddi3, __subdi3, __negdi2, __cmpdi2, ...), hundreds
    of cycles each; the 64-bit intermediates are pairs of int32 words there (ctl_wide_t)."""
    import re
    elf = _avr_bench_image(tmp_path_factory, name)
    reached = _reachable_calls(elf, "ctl_step")
    assert any(f.startswith("ctl_fls_") for f in reached)          # the call graph is read
    assert not {f for f in reached if re.fullmatch(r"__\w*di\d\w*", f)}


@pytest.mark.slow
@pytest.mark.emulator
def test_example2_avr_image_runs_in_qemu(example2_bench_image):
    """The generated step runs to the end in qemu-system-avr, not only in simavr.

    qemu-system-avr 7.2 loops forever on the tail of libgcc's signed 16x16
    products (__mulhisi3, __usmulhisi3: a skip over `ret`); the C forms its
    signed products from unsigned ones on AVR, so neither is linked, and the
    50 steps of the BENCH image finish.
    """
    from hil.emulators import run_qemu_serial_stdout
    elf = example2_bench_image
    symbols = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    assert "__usmulhisi3" not in symbols and "__mulhisi3" not in symbols
    text = run_qemu_serial_stdout(elf, "atmega328p", timeout_s=120)
    assert "DONE" in text


def test_one_bit_rounding_shift_cannot_overflow(tmp_path):
    """x shifted right by one bit with round-half-up, as the generated C writes it, for every int32 x.

    The form ((x >> 0) + 1) >> 1 overflows at INT32_MAX; the C's shr_round(x, 1)
    is (x >> 1) + (x & 1). Checked under -fsanitize=undefined at the edges and at
    random values against floor((x + 1) / 2) in 64 bits.
    """
    import re
    cfg = load_config(EXAMPLES / "two_link_manipulator.toml")
    plan, _ = _generate(tmp_path, cfg, build_scenario(cfg, duration=0.05), "pr")
    text = (tmp_path / "gen" / "pr_controller.c").read_text()
    assert ">> 0) + 1)" not in text
    assert re.search(r"pr_shr_round\([^;]*, 1u\)", text), "no one-bit rounding shift in the generated C"
    (tmp_path / "shift.c").write_text(f"""
#include <stdint.h>
#include <stdio.h>
#include "pr_controller.c"
static int32_t round1(int32_t x) {{ return pr_shr_round(x, 1u); }}
int main(void)
{{
    int32_t edges[] = {{ INT32_MAX, INT32_MAX - 1, INT32_MIN, INT32_MIN + 1, -3, -2, -1, 0, 1, 2, 3 }};
    uint32_t k, r = 12345u;
    for (k = 0; k < sizeof edges / sizeof edges[0] + 100000u; k++) {{
        int32_t x = k < sizeof edges / sizeof edges[0] ? edges[k] : (int32_t)(r = r * 1664525u + 1013904223u);
        int64_t want = ((int64_t)x + 1) >> 1;
        if ((int64_t)round1(x) != want) {{ printf("%ld\\n", (long)x); return 1; }}
    }}
    return 0;
}}
""")
    exe = tmp_path / "shift"
    subprocess.run(["gcc", "-std=c99", "-O1", "-fsanitize=undefined", "-fno-sanitize-recover", f"-I{tmp_path / 'gen'}",
                    str(tmp_path / "shift.c"), "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)]).returncode == 0


def test_step_stage_markers(tmp_path):
    """ctl_step labels its groups of statements with `/* stage: KEY */` for the profiler (codegen.ir.STAGES),
    in the order of the step: Example 1 has every stage, the FLS evaluations (with their inputs) in one group."""
    import re
    from codegen.ir import STAGES
    cfg = load_config(EXAMPLES / "patrol_robot.toml")
    _generate(tmp_path, cfg, build_scenario(cfg, duration=0.05), "ctl")
    text = (tmp_path / "gen" / "ctl_controller.c").read_text()
    step = text[text.index("void ctl_step("):text.index("void ctl_safe_output(")]
    keys = re.findall(r"^    /\* stage: (\w+) \*/$", step, re.M)
    assert keys == ["errors", "compensator", "theta_zeta_36", "memberships", "control_law", "compensator",
                    "control_law", "theta_zeta_36", "bounds_38", "observer"]
    assert set(keys) == set(STAGES)
    memberships = step[step.index("/* stage: memberships */"):step.index("/* stage: control_law */")]
    assert memberships.count("ctl_fls_c0_") == 2
