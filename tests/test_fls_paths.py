"""The sparse fixed-point FLS of the generated C, called directly, against the float reference.

Each FLS function of the generated C (static) is reached through a harness
that includes the controller's .c: zeta of the firing rules and theta . zeta
at random inputs and consequents must stay within the plan's stated bound
(FLSPlan.zeta_error, bounds.fls_zeta_error; docs/fixed-point.md, "Precision
of the FLS"). The configs cover the one-input closed form (one level at
s = sum_q w_q s_q, lower.sparse_levels) with uniform and non-uniform sets and
slices, and the general path of 2 and 3 inputs with non-uniform widths and of 8
(D(s) from the 64-bit product);
with the memberships of a read by b (the same signal, scale and sets) and not.
"""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from codegen.config import load_config
from codegen.fileio import write_directory
from codegen.fls import IT3FLS
from codegen.lower import build_plan, sparse_levels
from codegen.ranges import closed_loop_ranges
from codegen.render import render
from codegen.simulate import build_scenario
from conftest import MINIMAL_CONFIG

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Werror", "-O2"]

FLS_B_UNIFORM = """
[channel.fls_b]
inputs = [{ state = 1, scale = 0.5 }]
sets = 3
theta0 = 0.4
theta_range = [0.1, 5.0]
"""

FLS_B_NONUNIFORM = """
[channel.fls_b]
inputs = [{ state = 0, scale = 0.5 }]
centers = [-1.0, -0.3, 0.2, 1.0]
lower_width = [[0.3, 0.25, 0.35, 0.4]]
upper_width = [[0.75, 0.6, 0.4, 0.65]]
sigma = [[0.1, 0.5], [0.3, 0.7], [0.9, 1.0]]
theta0 = 0.4
theta_range = [0.1, 5.0]
"""

FLS_A_THREE = """
[channel.fls_a]
kind = "type3"
inputs = [{ state = 0, scale = 0.5 }, { state = 1, scale = 0.5 }, { state = 1, scale = 0.7 }]
centers = [[-1.0, 0.1, 1.0], [-1.0, -0.2, 0.4, 1.0], [-1.0, 1.0]]
lower_width = [[0.5, 0.4, 0.45], [0.3, 0.35, 0.3, 0.4], [1.0, 1.1]]
upper_width = [[0.9, 1.0, 0.95], [0.7, 0.7, 0.65, 0.45], [2.1, 2.2]]
sigma = [[0.2, 0.4], [0.6, 0.8]]
"""

FLS_A_TWO = """
[channel.fls_a]
kind = "type3"
inputs = [{ state = 0, scale = 0.5 }, { state = 1, scale = 0.5 }]
centers = [[-1.0, -0.1, 1.0], [-1.0, 0.0, 0.5, 1.0]]
lower_width = [[0.4, 0.5, 0.45], [0.3, 0.2, 0.25, 0.3]]
upper_width = [[0.95, 1.0, 0.85], [0.9, 0.5, 0.55, 0.5]]
sigma = [[0.15, 0.35], [0.5, 0.9]]
"""

# eight inputs of two sets: D(s) from the 64-bit product at Q9.23 (lower.d_shift), not mul_sums
FLS_A_EIGHT = """
[channel.fls_a]
kind = "type3"
inputs = [""" + ", ".join(f"{{ state = {i % 2}, scale = {0.5 + 0.1 * i:.1f} }}" for i in range(8)) + """]
sets = 2
sigma = [[0.2, 0.4], [0.6, 0.8]]
"""

CASES = {
    "b_uniform": (None, FLS_B_UNIFORM),
    "a_eight_inputs": (FLS_A_EIGHT, None),
    "b_nonuniform": (FLS_A_TWO, FLS_B_NONUNIFORM),
    "a_three_inputs": (FLS_A_THREE, None),
}


def _config(fls_a: str | None, fls_b: str | None) -> str:
    head, tail = MINIMAL_CONFIG.split("[channel.fls_a]")
    a_block, adaptation = tail.split("[channel.adaptation]")
    text = head.replace("b = 0.5\n", "b_min = 0.1\nepsilon = 0.001\n") if fls_b else head
    text += (fls_a if fls_a else "[channel.fls_a]" + a_block)
    text += (fls_b or "") + "\n[channel.adaptation]" + adaptation
    if fls_b:
        text += "gamma_theta_b = 5.0\n"
    return text


HARNESS = """
#include "{p}_controller.c"
{fns}
"""

FN = """
int32_t h_{name}(const int32_t *x, const int32_t *theta, uint16_t *zeta, uint32_t *overflow)
{{
    {p}_state_t s;
    {p}_{name}_work_t w;
    uint16_t keep[2][{A}], keep_idx[{A}], k;
    int32_t y;
    {p}_init(&s);
    for (k = 0; k < {n2}u; k++) {{
        s.param_hi[{P}_{T} + k] = theta[k];
        zeta[k] = 0;
    }}
{pre}    y = {p}_fls_{name}(&s, {source}{args}, &w);
    for (k = 0; k < {A}u; k++) {{
        zeta[{idx}[k]] = {z}[0][k];
        zeta[{M}u + {idx}[k]] = {z}[1][k];
    }}
    (void)keep;
    (void)keep_idx;
    *overflow = (uint32_t)s.overflow_count;
    return y;
}}
"""


@pytest.fixture(scope="module", params=list(CASES))
def fls_lib(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    (tmp / "design.toml").write_text(_config(*CASES[request.param]))
    cfg = load_config(tmp / "design.toml")
    scenario = build_scenario(cfg, duration=0.2)
    plan = build_plan(scenario.controller, closed_loop_ranges(scenario), "fp", "fixed")
    write_directory(render(plan), tmp / "gen")
    fns = []
    for f in plan.channels[0].fls:
        args = ", keep, keep_idx" if f.store_zeta else (", 0" if f.fused_update else "")
        z, idx = ("keep", "keep_idx") if f.store_zeta else ("w.zeta", "w.idx")
        pre, source = "", "x"
        if f.mf_from is not None:      # b reads a's memberships: a's inputs j = mf_from[i] at b's x[i]
            owner = next(o for o in plan.channels[0].fls if o.name == f.mf_owner)
            xs = ["0"] * owner.n_inputs
            for i, j in enumerate(f.mf_from):
                xs[j] = f"x[{i}]"
            pre = (f"    {{\n        const int32_t xa[{owner.n_inputs}] = {{ {', '.join(xs)} }};\n"
                   f"        fp_fls_{owner.name}_mf(xa, &wa);\n    }}\n")
            source = "&wa"
            pre = f"    fp_{owner.name}_work_t wa;\n" + pre
        fns.append(FN.format(p="fp", P="FP", name=f.name, A=f.max_active, n2=2 * f.n_rules, M=f.n_rules,
                             T=f.theta.name.upper(), args=args, z=z, idx=idx, pre=pre, source=source))
    (tmp / "harness.c").write_text(HARNESS.format(p="fp", fns="".join(fns)))
    lib = tmp / "libfp.so"
    subprocess.run(["gcc", *CFLAGS, "-fPIC", "-shared", f"-I{tmp / 'gen'}", str(tmp / "harness.c"), "-o", str(lib)],
                   check=True, capture_output=True, text=True)
    channel = cfg.channels[0]
    refs = {f.name: IT3FLS.from_spec((channel.fls_a if f.name.endswith("_a") else channel.fls_b).spec())
            for f in plan.channels[0].fls}
    return plan, ctypes.CDLL(str(lib)), refs


def test_sparse_fls_within_stated_bound(fls_lib):
    plan, lib, refs = fls_lib
    rng = np.random.default_rng(11)
    for f in plan.channels[0].fls:
        ref = refs[f.name]
        fn = getattr(lib, f"h_{f.name}")
        fn.restype = ctypes.c_int32
        lsb = 2.0 ** -f.theta.frac
        worst_z = 0.0
        for _ in range(1500):
            x = np.clip(rng.uniform(-1.15, 1.15, f.n_inputs), -1.0, 1.0)
            xq = np.round(x * 2.0 ** 30).astype(np.int64)
            theta = rng.uniform(f.theta.low, f.theta.high, 2 * f.n_rules)
            thq = np.round(theta / lsb).astype(np.int64)
            zeta = (ctypes.c_uint16 * (2 * f.n_rules))()
            ovf = ctypes.c_uint32()
            y = fn((ctypes.c_int32 * f.n_inputs)(*xq.tolist()), (ctypes.c_int32 * (2 * f.n_rules))(*thq.tolist()),
                   zeta, ctypes.byref(ovf))
            assert ovf.value == 0
            xr = xq / 2.0 ** 30
            z_ref = ref.basis(xr)
            z_c = np.array(zeta[:]) / 65536.0
            err_z = float(np.sum(np.abs(z_c - z_ref)))
            worst_z = max(worst_z, err_z)
            assert err_z <= f.zeta_error, (f.name, xr, err_z, f.zeta_error)
            y_ref = ref.output(xr, thq * lsb)
            bound = np.max(np.abs(thq * lsb)) * f.zeta_error + 2 ** f.n_inputs * lsb
            assert abs(y * lsb - y_ref) <= bound, (f.name, xr, y * lsb, y_ref, bound)
        assert worst_z > 0.0                  # the C is really checked, not a copy of the reference


def test_memberships_shared_only_for_the_same_signal_scale_and_sets(fls_lib):
    """b reads a's memberships when its input is a's (Example 1's b); a different set of sets: its own."""
    plan, _, _ = fls_lib
    fls = {f.name[-1]: f for f in plan.channels[0].fls}
    if "b" not in fls:
        return
    a, b = fls["a"], fls["b"]
    same = (b.inputs[0].signal is a.inputs[1].signal and b.inputs[0].k == a.inputs[1].k
            and b.n_sets[0] == a.n_sets[1] and b.centers == a.centers[a.set_offset[1]:])
    assert (b.mf_from == (1,)) == same and a.lends_mf == same and b.mf_owner == (a.name if same else None)


def test_one_input_levels_collapse(fls_lib):
    """One input: one level (weight 1) at s = sum_q w_q s_q; more inputs: every level of (21)-(22)."""
    plan, _, refs = fls_lib
    for f in plan.channels[0].fls:
        ref = refs[f.name]
        levels, weights = sparse_levels(ref)
        if f.n_inputs == 1:
            assert f.n_levels == 1 and f.weight == (1.0,)
            assert f.beta[0] == pytest.approx(float(np.dot(ref.weights, ref.levels)) / 2.0)
        else:
            assert f.n_levels == len(ref.levels)
            np.testing.assert_allclose(f.beta, np.asarray(ref.levels) / 2.0)
