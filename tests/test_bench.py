"""Step cost on the emulated MCUs (it3gen bench), Example 2."""

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from codegen import pipeline
from codegen.firmware import random_measurements
from conftest import EXAMPLES, run_cli

# Budgets for Example 2's fixed-point sparse step, exact and repeatable counts (instruction counting, a
# cycle-accurate simulator), not timings. The ATmega328P: issue 12's target, 30,000 cycles (measured worst
# 29,294). The Cortex-M3: the measured worst 4,212 instructions with about 5 % headroom, so that a change that
# costs more shows here (the 4,000 is not met). The ATmega328P protocol image's RAM, static plus the
# step's stack reserve, within issue 4's 1,292 + 575 bytes: the FLS work area is static on the AVR since
# issue 12 (288 bytes moved from the stack), so the static figure alone no longer says what the budget meant.
STEP_BUDGET = {"stm32f1": 4400, "atmega328p": 30000}
AVR_RAM_WITH_STACK = 1292 + 575


@pytest.mark.slow
@pytest.mark.emulator
@pytest.mark.parametrize("target", ["stm32f1", "atmega328p"])
def test_bench_example2(target, tmp_path):
    proc = run_cli("bench", str(EXAMPLES / "flexible_joint.toml"), "--target", target, "--out", str(tmp_path),
                   "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bench = json.loads((tmp_path / "bench.json").read_text())
    for key in ("cycles_per_step_median", "cycles_per_step_max", "unit", "ram_bytes", "flash_bytes"):
        assert key in bench
    assert ("cycles" in bench["unit"]) if target == "atmega328p" else ("instructions" in bench["unit"])
    v = bench["variants"]
    assert set(v) == {"fixed_sparse", "float_sparse", "fixed_dense"}
    assert v["fixed_sparse"]["fits"]
    # the form the protocol image runs: the fast one (the bench tables split in two images on the ATmega328P)
    assert bench["form"] == v["fixed_sparse"]["form"] == v["fixed_sparse"]["protocol_form"] == "fast"
    assert "| fixed_sparse | fast | 200 + 200" in proc.stdout
    assert 0 < bench["cycles_per_step_median"] <= bench["cycles_per_step_max"]
    assert bench["step_worst"] <= STEP_BUDGET[target]             # the worst step, recorded or drawn inputs
    # the load is the worst step (recorded or drawn inputs) plus the interrupts of one period
    assert bench["random_max"] > 0 and bench["variants"]["fixed_sparse"]["random_steps"] == 200
    assert bench["step_worst"] == max(bench["cycles_per_step_max"], bench["random_max"])
    assert bench["interrupts"]["cycles_per_period"] > 0
    assert bench["period_load"] == pytest.approx((bench["step_worst"] + bench["interrupts"]["cycles_per_period"])
                                                 / bench["period_budget"])
    if target == "stm32f1":                    # traced, every variant: exact instructions and the cycle model
        assert bench["cycles_model_max"] >= bench["instructions_max"] > 0
        assert "model" in bench["cycles_model_note"] and "cycles (model)" in proc.stdout
        for e in v.values():
            assert not e["fits"] or e["cycles_model_median"] >= e["instructions_median"] > 0
    # the sparse FLS evaluates 16 of 81 rules: it must be cheaper than the dense one
    if v["fixed_dense"]["fits"]:
        assert bench["cycles_per_step_median"] < v["fixed_dense"]["cycles_per_step_median"]
    if target == "atmega328p":
        assert bench["ram_bytes"] + bench["stack_bytes"] <= AVR_RAM_WITH_STACK   # the protocol image's RAM
    assert "| fixed_sparse |" in proc.stdout


def test_bench_usage_error_is_not_a_variant_that_does_not_fit(tmp_path):
    """A bad option stops bench with exit 2 and one line; it is not reported as 'does not fit'."""
    proc = run_cli("bench", str(EXAMPLES / "flexible_joint.toml"), "--target", "atmega328p", "--prefix", "it3",
                   "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "reserved" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bench.json").exists()


def test_period_load_is_the_worst_step_plus_the_interrupts():
    """A canned bench entry: the median never enters the load; the max over both tables and the ISRs do."""
    main = {"cycles_per_step_median": 1000, "cycles_per_step_max": 1500, "random_median": 1100, "random_max": 1700,
            "cycles_model_max": 2600, "random_cycles_model_max": 2500, "instructions_max": 1480}
    interrupts = {"cycles_per_period": 300}
    s = pipeline.load_summary(main, interrupts, 10_000)
    assert s["step_worst"] == 1700
    assert s["period_load"] == pytest.approx((1700 + 300) / 10_000)
    assert s["cycles_model_worst"] == 2600
    assert s["period_load_model"] == pytest.approx((2600 + 300) / 10_000)
    assert pipeline.load_summary({"cycles_per_step_max": 900}, None, 1000)["period_load"] == pytest.approx(0.9)
    assert "period_load_model" not in pipeline.load_summary(main | {"cycles_model_max": None}, interrupts, 1)


@pytest.mark.parametrize("target, fast, small, form, tables, note", [
    ("atmega328p", 500, 500, "fast", [(200, 200)], False),
    ("atmega328p", 300, 500, "fast", [(200, 0), (0, 200)], False),          # Example 2's fixed sparse step
    ("atmega328p", 137, 500, "fast", [(100, 0), (0, 100)], False),          # Example 4's
    ("atmega328p", 10, 500, "small code", [(200, 200)], True),
    ("atmega328p", 10, 10, None, None, None),
    ("stm32f1", 10, 500, None, None, None),                                 # no small-code fallback
])
def test_bench_images_shrink_the_tables_until_the_form_fits(target, fast, small, form, tables, note, tmp_path,
                                                            monkeypatch):
    """A canned build that fits up to ``fast`` (``small``) table rows in the fast (small-code) form."""
    from codegen.errors import DoesNotFit

    def build(config, out, target, options, bench, recorded, drawn, bench_steps, small_code):
        if bench_steps + len(drawn) > (small if small_code else fast):
            raise DoesNotFit("--target", "the image does not fit")
        return {"small_code": small_code, "bench_steps": {"recorded": bench_steps, "random": len(drawn)}}

    def run():
        return pipeline.bench_images(None, tmp_path, target, None, [None] * 500, [None] * 200, False)

    monkeypatch.setattr(pipeline, "build", build)
    if form is None:
        with pytest.raises(DoesNotFit):
            run()
        return
    images, why = run()
    assert {pipeline.FORMS[im["small_code"]] for im in images} == {form}
    assert [(im["bench_steps"]["recorded"], im["bench_steps"]["random"]) for im in images] == tables
    assert (why is not None) == note and (not note or "small-code form" in why)


def test_bench_table_says_the_form_and_the_steps(capsys):
    """Per variant the form measured and the steps; a note when the fast form did not fit."""
    from codegen.cli import _print_bench_table
    counts = {"cycles_per_step_median": 57371, "cycles_per_step_max": 57900, "random_max": 58000,
              "instructions_median": 6500, "instructions_max": 6600, "random_instructions_max": 6610,
              "cycles_model_median": 11000, "cycles_model_max": 11200, "random_cycles_model_max": 11300,
              "flash_bytes": 30000, "ram_bytes": 1100, "fits": True}
    variants = {"fixed_sparse": {**counts, "form": "small code", "images": 1, "steps": 200, "random_steps": 200,
                                 "protocol_form": "fast", "form_note": "the fast form does not fit even with "
                                                                       "25-step tables: measured the small-code form"},
                "float_sparse": {"fits": False, "reason": "atmega328p: RAM"},
                "fixed_dense": {**counts, "form": "fast", "images": 2, "steps": 100, "random_steps": 100}}
    _print_bench_table(variants, m3=False)
    out = capsys.readouterr().out
    assert "| fixed_sparse | small code | 200 + 200 | 57371 | 57900 | 58000 | 30000 | 1100 |" in out
    assert "| fixed_dense | fast | 100 + 100 (two images) | 57371 |" in out
    assert "| float_sparse | does not fit: atmega328p: RAM |" in out
    assert "note: fixed_sparse: the fast form does not fit even with 25-step tables" in out
    _print_bench_table(variants, m3=True)
    out = capsys.readouterr().out
    assert "instructions median | max | random max | cycles (model) median | max | random max" in out
    assert "| fixed_dense | fast | 100 + 100 (two images) | 6500 | 6600 | 6610 | 11000 | 11200 | 11300 |" in out
    traced = ("instructions", "random_instructions", "cycles_model", "random_cycles_model")
    untraced = {k: v for k, v in variants["fixed_dense"].items() if not k.startswith(traced)}
    _print_bench_table({"fixed_dense": {**untraced, "trace_note": "not traced: over the limit"}}, m3=True)
    out = capsys.readouterr().out
    assert "| fixed_dense | fast | 100 + 100 (two images) | ≈57371 | ≈57900 | ≈58000 |  |  |  | 30000 |" in out
    assert "note: fixed_dense: not traced: over the limit" in out


def test_meas_frame_on_the_wire():
    assert pipeline.meas_wire_bytes(16) == 4 + 16 + 2 + 2      # COBS overhead byte and the delimiter


def _plan(*channels):
    return SimpleNamespace(channels=[SimpleNamespace(n=n, signals={"y": SimpleNamespace(range=y),
                                                                   **{f"r{j}": SimpleNamespace(range=r)
                                                                      for j, r in enumerate(refs)}})
                                     for n, y, refs in channels])


def test_random_inputs_stay_within_the_plan_ranges_and_are_reproducible():
    plan = _plan((2, 4.0, [4.0, 1.5, 14.3]), (1, 1.0, [2.0, 0.25]))
    drawn = random_measurements(plan, 500, seed=3)
    assert len(drawn) == 500
    assert drawn == random_measurements(plan, 500, seed=3)
    assert drawn != random_measurements(plan, 500, seed=4)
    for y, refs in drawn:
        for ch, yc, rc in zip(plan.channels, y, refs):
            assert abs(yc) <= ch.signals["y"].range
            assert len(rc) == ch.n + 1
            assert all(abs(v) <= ch.signals[f"r{j}"].range for j, v in enumerate(rc))
    # uniform over the range: both signs, and near the bounds
    ys = [y[0] for y, _ in drawn]
    assert min(ys) < -3.5 and max(ys) > 3.5


@pytest.mark.slow
@pytest.mark.emulator
def test_m3_exact_count_matches_systick_within_its_quantum(tmp_path):
    """The traced count is exact per step; the SysTick figure is the same within its ~42-instruction quantum
    (both ends and the subtracted overhead are each read to a tick); the model prices it at >= 1 cycle each."""
    from hil.bench import run_bench_image
    from hil.cost import trace_m3_steps
    config = pipeline.load(EXAMPLES / "flexible_joint.toml")
    image = pipeline.build(config, tmp_path, "stm32f1", bench=True)
    elf = Path(image["elf"])
    exact, model = trace_m3_steps(elf, f"{image['prefix']}_step")
    systick = run_bench_image(elf, "stm32f1")
    assert len(exact) == len(systick) == len(model)
    assert all(isinstance(n, int) and n > 0 for n in exact)
    quantum = 1000 / 24                        # virtual ns (= instructions) per SysTick tick at QEMU's 24 MHz
    assert all(abs(s - n) <= 2 * quantum for s, n in zip(systick, exact))
    assert abs(sum(systick) / len(systick) - sum(exact) / len(exact)) <= quantum
    assert all(c >= n for c, n in zip(model, exact))


def test_cycle_models_price_taken_branches_and_fetches():
    from hil.cost import Insn, avr_costs, m3_costs
    # Cortex-M3: three 16-bit ALU ops then a taken branch back: 4 cycles + refill 2 + flash 2 on the branch
    m3 = {0x100: Insn(2, "adds", "r0, #1"), 0x102: Insn(2, "subs", "r1, #1"), 0x104: Insn(2, "ldr", "r2, [r3, #0]"),
          0x106: Insn(2, "bne.n", "100 <f>")}
    assert m3_costs([0x100, 0x102, 0x104, 0x106, 0x100], m3) == [1, 1, 2, 1 + 2 + 2, 1]
    # a run of 32-bit instructions is fetch-bound: 8 bytes per 3 cycles (2 wait states) after the first line
    wide = {4 * k: Insn(4, "add.w", "r0, r0, #1") for k in range(8)}
    assert sum(m3_costs(sorted(wide), wide)) == 1 + 3 * 3
    assert m3_costs([0x200], {0x200: Insn(2, "ldr", "r0, [pc, #8]")}) == [4]      # literal pool in flash
    # AVR: a taken conditional branch +1, a skip +1 per word skipped
    avr = {0: Insn(2, "cp", "r24, r25"), 2: Insn(2, "brne", ".+2"), 4: Insn(2, "sbrs", "r24, 0"),
           6: Insn(4, "call", "0x0"), 10: Insn(2, "push", "r28")}
    assert avr_costs([0, 2, 6], avr) == [1, 2, 4]
    assert avr_costs([4, 10], avr) == [1 + 2, 2]


def _assert_stages_add_up(st: dict, elf: Path, target: str, prefix: str, n: int) -> None:
    """Every traced instruction is in one stage: on the AVR the datasheet cycles of the trace agree with
    simavr's count, on the M3 the instructions with the exact trace count."""
    from hil.bench import run_bench_image
    from hil.cost import trace_m3_steps
    assert st["steps"] == n
    assert sum(r["share"] for r in st["stages"]) == pytest.approx(1.0)
    instructions = sum(r["instructions"] for r in st["stages"])
    cycles = sum(r["cycles"] for r in st["stages"])
    if target == "atmega328p":
        simavr = run_bench_image(elf, target)[:n]
        assert cycles == pytest.approx(sum(simavr) / n, rel=0.02)
    else:
        exact = trace_m3_steps(elf, prefix + "_step")[0][:n]
        assert instructions == pytest.approx(sum(exact) / n, abs=len(st["stages"]))      # rounding per stage
        assert cycles > instructions


@pytest.mark.slow
@pytest.mark.emulator
@pytest.mark.parametrize("target", ["stm32f1", "atmega328p"])
def test_stages_add_up_to_the_step(target, tmp_path):
    """bench --stages on Example 2: by the generated C's stage markers, or without them by its functions (the
    FLS functions kept out of line, each FLS apart)."""
    from hil.cost import STAGES, UNMARKED, trace_stages
    config = pipeline.load(EXAMPLES / "flexible_joint.toml")
    image = pipeline.build(config, tmp_path, target, bench=True)
    elf, n = Path(image["elf"]), 5
    st = trace_stages(elf, target, image["prefix"], n, Path(image["gen"]) / f"{image['prefix']}_controller.c")
    names = {r["stage"] for r in st["stages"]}
    if st["attributed_by"].startswith("functions"):
        assert names == {UNMARKED, "memberships", "cuts, firing, D(s) and reciprocals", "type reduction",
                         "θ·ζ and (36)"}
    else:
        assert names <= set(STAGES.values()) | {UNMARKED} and len(names) >= 5
    assert {r["fls"] for r in st["by_fls"]} >= {"a[x] of channel 0"}
    assert sum(r["cycles"] for r in st["by_fls"]) < sum(r["cycles"] for r in st["stages"])
    _assert_stages_add_up(st, elf, target, image["prefix"], n)


# The stub controller's step (firmware/stub) with stage markers: a loop through an out-of-line helper in
# "firing", a 64-bit division (libgcc on the AVR) in "control_law".
MARKED_STEP = """void stub_step(stub_state_t *s, const stub_inputs_t *in, stub_outputs_t *out)
{
    int64_t e64, p, t;
    int32_t e;
    uint8_t j, k;
    /* stage: errors */
    e64 = (int64_t)in->y[0] - (int64_t)in->ref[0];
    e = sat32(e64, INT32_MAX, &s->overflows);
    /* stage: firing */
    for (k = 0; k < 40u; k++) {
        e = mix(e, k, s);
    }
    /* stage: control_law */
    p = -((int64_t)STUB_K_Q16 * (int64_t)e);
    out->u[0] = sat32(p / 65536, STUB_U_MAX_Q16, &s->overflows);
    /* stage: observer */
    j = (uint8_t)(s->steps & (STUB_N_THETA - 1u));
    t = (int64_t)s->theta[j] + (int64_t)(e / 16) + 1;
    s->theta[j] = sat32(t, STUB_THETA_MAX_Q16, &s->overflows);
    s->steps++;
}

"""
MIX = """__attribute__((noinline)) static int32_t mix(int32_t e, uint8_t k, stub_state_t *s)
{
    return sat32((int64_t)e * 3 / 4 + k, INT32_MAX, &s->overflows);
}

"""


@pytest.mark.slow
@pytest.mark.emulator
@pytest.mark.parametrize("target", ["stm32f1", "atmega328p"])
def test_stages_follow_the_stage_markers(target, tmp_path):
    """A controller whose C marks its stages: every instruction goes to the stage of its line; the out-of-line
    helper (no marker) and libgcc to the stage that called them; and it all adds up to the step."""
    import shutil
    from codegen.firmware import TARGETS, make
    from codegen.resources import firmware_dir
    from hil.cost import UNMARKED, trace_stages
    gen = tmp_path / "gen"
    shutil.copytree(firmware_dir() / "stub", gen)
    (gen / "it3_rom.h").write_text("/* no tables in flash */\n")
    source = gen / "stub_controller.c"
    text = source.read_text()
    start, end = text.index("void stub_step("), text.index("uint32_t stub_overflow_count(")
    source.write_text(text[:start] + MIX + MARKED_STEP + text[end:])
    elf, n = make(gen, tmp_path / "build", TARGETS[target], bench=True), 5
    st = trace_stages(elf, target, "stub", n, source)
    assert st["attributed_by"].startswith("source lines") and st["by_fls"] == []
    rows = {r["stage"]: r for r in st["stages"]}
    assert set(rows) <= {UNMARKED, "errors and estimates", "firing", "control law", "observer"}
    assert {"errors and estimates", "firing", "control law", "observer"} <= set(rows)
    assert rows["firing"]["share"] > 0.5                  # the 40 calls of mix, unmarked, go to their caller
    assert [r["stage"] for r in st["stages"] if r["stage"] != UNMARKED][0] == "errors and estimates"
    _assert_stages_add_up(st, elf, target, "stub", n)


def test_marked_lines_end_at_the_next_marker_or_the_function(tmp_path):
    from hil.cost import fls_label, marked_lines
    c = tmp_path / "ctl_controller.c"
    c.write_text("int f(void)\n{\n    int a = 1;\n    /* stage: cuts */\n    a++;\n    /* stage: firing */\n"
                 "    a--;\n    return a;\n}\nint g(void)\n{\n    return 0;\n}\n")
    assert marked_lines(c) == {4: "cuts", 5: "cuts", 6: "firing", 7: "firing", 8: "firing"}
    assert fls_label("ctl_fls_c1_b_levels.isra.0", "ctl") == "b[x] of channel 1"
    assert fls_label("ctl_step", "ctl") is None
