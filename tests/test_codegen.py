"""The generated C: compiler rules, equivalence with the float reference, fixed-point behaviour."""

import binascii
import ctypes
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from codegen.config import load_config
from codegen.fls import IT3FLS
from codegen.fileio import write_directory
from codegen.lower import build_plan
from codegen.ranges import closed_loop_ranges
from codegen.render import render
from codegen.simulate import build_scenario
from codegen import pipeline
from codegen.cli import main
from codegen.compiler import CFLAGS, CompileError
from codegen.errors import RunFailed
from codegen.pipeline import CodegenOptions
from codegen.verify import CLibrary, compile_shared

from conftest import EXAMPLES, MINIMAL_CONFIG, run_cli

EXAMPLE_NAMES = ["patrol_robot", "flexible_joint", "two_link_manipulator", "inverted_pendulums"]
WIDE_LIMIT = {"u_limit = 50.0": "u_limit = 10000.0"}


def _generate(tmp, text, numeric="fixed", fls_eval="sparse", prefix="tc"):
    path = tmp / "design.toml"
    path.write_text(text)
    cfg = load_config(path)
    scenario = build_scenario(cfg)
    plan = build_plan(scenario.controller, closed_loop_ranges(scenario), prefix, numeric, fls_eval=fls_eval)
    files = render(plan)
    write_directory(files, tmp / "gen")
    return cfg, plan, json.loads(files["layout.json"])


@pytest.fixture(scope="module")
def minimal_c(tmp_path_factory):
    """The minimal design's fixed-point C, compiled and loaded."""
    tmp = tmp_path_factory.mktemp("minimal")
    text = MINIMAL_CONFIG
    for old, new in WIDE_LIMIT.items():
        text = text.replace(old, new)
    cfg, plan, layout = _generate(tmp, text)
    lib = compile_shared(tmp / "gen", tmp, layout["prefix"])
    return cfg, plan, CLibrary(lib, layout), tmp / "gen"


@pytest.mark.slow
@pytest.mark.parametrize("numeric", ["fixed", "float"])
@pytest.mark.parametrize("name", EXAMPLE_NAMES)
def test_verify_example(name, numeric, tmp_path):
    """it3gen verify on every example, both numeric modes (shortened runs)."""
    proc = run_cli("verify", str(EXAMPLES / f"{name}.toml"), "--numeric", numeric, "--duration", "2",
                   "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "verify.json").read_text())
    assert summary["passed"] and summary["numeric"] == numeric
    if numeric == "fixed":
        assert summary["u_max_err_rel"] <= 1e-3
        assert summary["overflow_count"] == 0
    else:
        assert summary["u_max_err_rel"] <= 1e-5
    assert summary["closed_loop_rms_rel_diff"] <= 0.02
    for png in ("verify_open_loop.png", "verify_closed_loop.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_dense_variant_matches(tmp_path):
    proc = run_cli("verify", str(EXAMPLES / "flexible_joint.toml"), "--fls-eval", "dense", "--duration", "1",
                   "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "verify.json").read_text())
    assert summary["fls_eval"] == "dense" and summary["u_max_err_rel"] <= 1e-3


COMPILERS = {
    "gcc": ["gcc", *CFLAGS, "-O2"],
    "arm": ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-mfloat-abi=soft", *CFLAGS, "-Os"],
    "avr": ["avr-gcc", "-mmcu=atmega328p", *CFLAGS, "-Os"],
}


@pytest.fixture(scope="module")
def generated_examples(tmp_path_factory):
    """Fixed and float C of Examples 2 and 3 (ranges from one short profiling run per example, cached)."""
    out = {}
    for name in ("flexible_joint", "two_link_manipulator"):
        cfg = load_config(EXAMPLES / f"{name}.toml")
        for numeric in ("fixed", "float"):
            tmp = tmp_path_factory.mktemp(f"{name}_{numeric}")
            scenario = build_scenario(cfg, duration=2.0)
            plan = build_plan(scenario.controller, closed_loop_ranges(scenario), "rb", numeric)   # one profile run: cached
            write_directory(render(plan), tmp / "gen")
            out[(name, numeric)] = tmp / "gen"
    return out


@pytest.mark.parametrize("compiler", list(COMPILERS))
def test_generated_c_compiles_warning_free(generated_examples, compiler, tmp_path):
    if shutil.which(COMPILERS[compiler][0]) is None:
        pytest.fail(f"{COMPILERS[compiler][0]} missing: run make setup")
    for (name, numeric), gen in generated_examples.items():
        obj = tmp_path / f"{name}_{numeric}.o"
        proc = subprocess.run([*COMPILERS[compiler], "-c", str(gen / "rb_controller.c"), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


def _symbols(obj):
    out = subprocess.run(["arm-none-eabi-nm", str(obj)], capture_output=True, text=True, check=True).stdout
    undefined = {line.split()[-1] for line in out.splitlines() if line.split()[0] == "U"}
    defined = {line.split()[-1] for line in out.splitlines() if len(line.split()) == 3 and line.split()[1] in "TDBR"}
    return undefined, defined


def test_fixed_mode_has_no_floating_point_and_no_library(generated_examples, tmp_path):
    for (name, numeric), gen in generated_examples.items():
        obj = tmp_path / f"{name}_{numeric}.o"
        subprocess.run([*COMPILERS["arm"], "-c", str(gen / "rb_controller.c"), "-o", str(obj)], check=True)
        undefined, defined = _symbols(obj)
        float_helpers = {s for s in undefined if s.startswith(("__aeabi_f", "__aeabi_d", "__aeabi_i2f", "__aeabi_i2d"))}
        if numeric == "fixed":
            assert not float_helpers, f"{name}: {float_helpers}"
            # only 64-bit integer helpers, and the memset/memcpy every freestanding C
            # environment provides for gcc: no malloc, no libm, nothing else of libc
            assert all(s.startswith("__aeabi_l") or s in ("memset", "memcpy") for s in undefined), undefined
        else:
            assert float_helpers          # soft-float build of float mode really uses float
        assert all(s.startswith("rb_") for s in defined), defined   # every global symbol prefixed
        text = (gen / "rb_controller.c").read_text() + (gen / "rb_controller.h").read_text()
        assert "malloc" not in text and "#include <math.h>" not in text
        assert set(re.findall(r"#\s*include\s*<([^>]+)>", text)) == {"stdint.h"}     # stdint.h only, every target
        if numeric == "fixed":
            assert "float" not in text and "double" not in text


def _fls_inputs(clib, x, scale=0.5):
    """Inputs that put the FLS (inputs x̂1/0.5, x̂2/0.5) at x on the first step (ê = 0)."""
    refs = [np.array([x[0] * scale, x[1] * scale, 0.0])]
    return np.array([x[0] * scale]), refs


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.floats(-1.2, 1.2), min_size=2, max_size=2),
       st.lists(st.floats(-1, 1), min_size=18, max_size=18))
def test_c_fls_matches_reference_within_lsb_bound(minimal_c, x, theta_unit):
    """â of the C against codegen.fls at random inputs and consequents.

    On the first step ê = 0, Ĵ = δ̂ = 0 and u⁻ = 0, so u_s = 0 and
    u = -â / (b + eps): â_C = -u (b + eps). Bound (docs/fixed-point.md, "Precision
    of the FLS"): zeta is formed in 16-bit words, sum_k |zeta_C - zeta| <=
    fls.zeta_error (numeric.fls_zeta_error, a first-order worst case over every
    rounding), so |â_C - â| <= max|theta| zeta_error + 2^n LSB of â (the 2^(n+1)
    products theta zeta, each rounded to 1/2 LSB), plus one LSB of u times (b + eps).
    """
    cfg, plan, clib, _ = minimal_c
    # consequents within what the numerator of (23) is sized for (its profiled range)
    theta = [v * 0.5 * plan.channels[0].signals["numerator"].range for v in theta_unit]
    state = clib.new_state()
    acc = plan.channels[0].fls[0].theta
    clib.set_acc_values(state, clib.layout["channels"][0]["accs"]["theta_a"], theta)
    y, refs = _fls_inputs(clib, x)
    u = clib.step(state, *clib.quantize(y, refs))[0]
    ch = cfg.channels[0]
    a_c = -u * (ch.b + ch.epsilon)
    fls = IT3FLS.from_spec(ch.fls_a.spec())
    a_ref = fls.output(np.clip(np.array(x), -1, 1), np.array(theta))
    lsb_a = 2.0 ** -acc.frac
    lsb_u = 2.0 ** -plan.channels[0].u_frac * (ch.b + ch.epsilon)
    f = plan.channels[0].fls[0]
    assert clib.overflow_count(state) == 0
    assert abs(a_c - a_ref) <= max(abs(v) for v in theta) * f.zeta_error + 2 ** f.n_inputs * lsb_a + lsb_u, (a_c, a_ref)


def test_saturation_at_range_limits(minimal_c):
    """A measurement far beyond its range saturates (counted) instead of wrapping."""
    cfg, plan, clib, _ = minimal_c
    state = clib.new_state()
    inp = clib.Inputs()
    inp.y[0] = 2 ** 31 - 1             # largest representable y
    inp.ref[0] = -(2 ** 31)            # smallest representable r: y - r overflows int32
    out = clib.Outputs()
    for _ in range(2):                 # the observer reacts in the first step, u in the second
        clib.fn("step")(ctypes.byref(state), ctypes.byref(inp), ctypes.byref(out))
    assert clib.overflow_count(state) > 0
    u = clib.from_c(out.u[0], plan.channels[0].u_frac)
    # a huge positive error pushes the control negative, as a saturating (not wrapping) sum must
    ch = cfg.channels[0]
    assert ch.u_range[0] <= u < 0
    # and the same as one LSB less extreme: no wrap-around at the limit
    inp.ref[0] = -(2 ** 31) + 1
    state2 = clib.new_state()
    for _ in range(2):
        clib.fn("step")(ctypes.byref(state2), ctypes.byref(inp), ctypes.byref(out))
    assert clib.from_c(out.u[0], plan.channels[0].u_frac) == u
    # in range: no overflow
    state = clib.new_state()
    clib.step(state, np.array([0.01]), [np.array([0.0, 0.0, 0.0])])
    assert clib.overflow_count(state) == 0


def _run_steps(clib, state, n=300):
    for k in range(n):
        t = k * 1e-3
        clib.step(state, np.array([0.1 * np.sin(t)]), [np.array([0.2 * np.sin(t), 0.2 * np.cos(t), -0.2 * np.sin(t)])])


def test_export_import_round_trip_and_corruption(minimal_c):
    cfg, plan, clib, _ = minimal_c
    trained = clib.new_state()
    _run_steps(clib, trained)
    image = clib.export(trained)
    assert len(image) == clib.layout["export_bytes"]
    assert image[:4] == b"IT3L"
    assert int.from_bytes(image[-2:], "little") == binascii.crc_hqx(image[:-2], 0xFFFF)
    fresh = clib.new_state()
    assert clib.export(fresh) != image                 # training changed the parameters
    assert clib.import_(fresh, image) == 0
    assert clib.export(fresh) == image
    # corrupted image: refused, state untouched
    other = clib.new_state()
    before = clib.export(other)
    bad = bytearray(image)
    bad[20] ^= 0x40
    assert clib.import_(other, bytes(bad)) == -3
    assert clib.import_(other, image[:-1]) == -1
    wrong_header = bytearray(image)
    wrong_header[6] ^= 1                               # design hash
    wrong_header[-2:] = binascii.crc_hqx(bytes(wrong_header[:-2]), 0xFFFF).to_bytes(2, "little")
    assert clib.import_(other, bytes(wrong_header)) == -2
    out_of_box = bytearray(image)
    out_of_box[12:16] = (2 ** 31 - 1).to_bytes(4, "little")   # theta beyond its projection box, valid CRC
    out_of_box[-2:] = binascii.crc_hqx(bytes(out_of_box[:-2]), 0xFFFF).to_bytes(2, "little")
    assert clib.import_(other, bytes(out_of_box)) == -4
    assert clib.export(other) == before


def test_design_that_cannot_fit_32_bits_is_refused(write_config, tmp_path):
    path = write_config(replace={"u_limit = 50.0": "u_limit = 1.0e12"})
    proc = run_cli("generate", str(path), "--out", str(tmp_path / "gen"), "--quiet")
    assert proc.returncode == 2
    assert "does not fit" in proc.stderr and "signal u" in proc.stderr and "1e+12" in proc.stderr
    assert proc.stderr.count("\n") == 1


@pytest.mark.slow
def test_generate_writes_atomically(write_config, tmp_path):
    out = tmp_path / "gen"
    good = write_config()
    proc = run_cli("generate", str(good), "--out", str(out), "--quiet", "--prefix", "ab")
    assert proc.returncode == 0, proc.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert "ab_controller.c" in before and "ab_controller.h" in before
    bad = write_config(replace={"u_limit = 50.0": "u_limit = 1.0e12"}, name="bad.toml")
    assert run_cli("generate", str(bad), "--out", str(out), "--quiet", "--prefix", "ab").returncode == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.slow
def test_report_lists_every_signal(write_config, tmp_path):
    proc = run_cli("generate", str(write_config()), "--out", str(tmp_path / "g"), "--report", "--quiet")
    assert proc.returncode == 0, proc.stderr
    for word in ("| signal |", "c0_ehat0", "c0_u ", "Q", "worst-case error"):
        assert word in proc.stdout
    assert run_cli("generate", str(write_config()), "--out", str(tmp_path / "g"), "--prefix", "9x").returncode == 2


# ---------------------------------------------------------------- nothing unused, nothing that gcc refuses

PATROL = (EXAMPLES / "patrol_robot.toml").read_text().replace("duration = 30.0", "duration = 2.0")
PENDULUMS = (EXAMPLES / "inverted_pendulums.toml").read_text().replace("duration = 10.0", "duration = 1.0")
PARTIAL_DESIGNS = {
    # a(x) reads x̂2 only: x̂1 is formed for no FLS
    "patrol_state1": (PATROL, {"inputs = [{ state = 0, scale = 0.6 }, { state = 1, scale = 1.2 }]":
                               "inputs = [{ state = 1, scale = 20 }]"},
                      {0: ({"xhat1"}, {"xhat0"})}),
    # x11's FLS reads x21's x̂1 only, x21's reads its x̂2 and u[x11]: x11 forms no x̂, x21 both
    "cross_channel": (PENDULUMS, {
        'inputs = [{ channel = "x11", state = 0, scale = 0.5 }, { channel = "x11", state = 1, scale = 2.0 }]':
        'inputs = [{ channel = "x21", state = 0, scale = 0.5 }]',
        'inputs = [{ channel = "x21", state = 0, scale = 0.5 }, { channel = "x21", state = 1, scale = 2.0 }]':
        'inputs = [{ channel = "x21", state = 1, scale = 2.0 }, { control = "x11", scale = 100.0 }]'},
                      {0: (set(), {"xhat0", "xhat1"}), 1: ({"xhat0", "xhat1"}, set())}),
    # adaptation frozen, no cross term, b known: no |s| (for no law (38)), and the runtime's |.|,
    # reciprocal, 48-bit theta update (fixed) and accumulator update (float) go uncalled
    "frozen": (MINIMAL_CONFIG, {"gamma_theta_a = 10.0": "gamma_theta_a = 0.0\ngamma_Ja = 0.0\n"
                                "gamma_delta = 0.0\n\n[channel.compensator]\ncross_term = false\n"},
               {0: ({"s", "etilde1"}, {"s_abs"})}),
}


@pytest.mark.parametrize("name", list(PARTIAL_DESIGNS))
def test_what_a_design_does_not_use_is_no_warning(name, write_config, tmp_path):
    """An x̂_j that no FLS (of any channel) reads, or |s| without a law (38), is not formed (it would be
    "set but not used"); a runtime function the design does not call is no warning: the C compiles with
    the strict flags in every mode."""
    text, replace, expected = PARTIAL_DESIGNS[name]
    path = write_config(text, replace=replace)
    assert main(["generate", str(path), "--out", str(tmp_path / "gen"), "--quiet"]) == 0
    scenario = build_scenario(load_config(path))
    ranges = closed_loop_ranges(scenario)
    for numeric in ("fixed", "float"):
        for fls_eval in ("sparse", "dense"):
            plan = build_plan(scenario.controller, ranges, "tc", numeric, fls_eval=fls_eval)
            for c, (formed, absent) in expected.items():
                names = set(plan.channels[c].signals)
                assert formed <= names and not absent & names, (c, sorted(names))
            out = tmp_path / f"{numeric}_{fls_eval}"
            write_directory(render(plan), out)
            proc = subprocess.run(["gcc", *CFLAGS, "-O2", "-c", "tc_controller.c", "-o", "tc.o"], cwd=out,
                                  capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr


def _broken(files: dict) -> dict:
    """The rendered files with two faults in the .c that gcc reports on separate lines."""
    name = next(n for n in files if n.endswith(".c"))
    faults = ("static int it3t_unused(void) { return 0; }\n"           # -Wunused-function: not in -fsyntax-only
              "int it3t_narrow(long v);\nint it3t_narrow(long v) { return v; }\n")   # -Wconversion
    return {**files, name: files[name] + faults}


def test_generate_writes_nothing_that_gcc_refuses(write_config, tmp_path, monkeypatch, capsys):
    """generate compiles the C with the strict flags first: RunFailed with gcc's whole message, --out untouched."""
    config = pipeline.load(write_config())
    out = tmp_path / "gen"
    out.mkdir()
    (out / "keep.txt").write_text("the previous design")
    real_render = pipeline.render
    monkeypatch.setattr(pipeline, "render", lambda plan: _broken(real_render(plan)))
    with pytest.raises(RunFailed) as err:
        pipeline.generate(config, out, CodegenOptions(prefix="tc"))
    message = str(err.value)
    assert message.startswith("gcc refused the generated tc_controller.c:\n")
    assert "[-Werror=unused-function]" in message and "[-Werror=conversion]" in message
    assert "tc_controller.c:" in message and "it3gen-cc-" not in message     # the file's name, not the temporary
    assert {p.name: p.read_text() for p in out.iterdir()} == {"keep.txt": "the previous design"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["design.toml", "gen"]
    assert main(["generate", str(config.source), "--out", str(out), "--quiet", "--force"]) == 1
    stderr = capsys.readouterr().err
    assert stderr.startswith("it3gen: error: gcc refused the generated ctl_controller.c:\n  ctl_controller.c:")
    assert "it3t_unused" in stderr and "[-Werror=conversion]" in stderr and "Traceback" not in stderr
    assert {p.name for p in out.iterdir()} == {"keep.txt"}          # not even the marker --force adds


def test_generate_without_gcc_fails(write_config, tmp_path, monkeypatch):
    monkeypatch.setattr("codegen.compiler.shutil.which", lambda name: None)
    with pytest.raises(RunFailed, match="gcc is not installed"):
        pipeline.generate(pipeline.load(write_config()), tmp_path / "gen")
    assert not (tmp_path / "gen").exists()


def test_compile_shared_reports_gccs_whole_message(minimal_c, tmp_path):
    """verify's build shows every line of gcc's refusal, not only the first."""
    gen = tmp_path / "gen"
    files = {p.name: p.read_text() for p in minimal_c[3].iterdir()}
    write_directory(_broken(files), gen)
    with pytest.raises(CompileError) as err:
        compile_shared(gen, tmp_path, "tc")
    lines = str(err.value).splitlines()
    assert lines[0] == "gcc refused the generated code:"
    assert any("it3t_unused" in line for line in lines) and any("[-Werror=conversion]" in line for line in lines)
    assert all(line.startswith("  ") for line in lines[1:]) and len(lines) > 4
