"""Host-side equivalence of the generated C and the float reference (``it3gen verify``).

The generated C is compiled with gcc into a shared library with a small
timing harness and loaded with ctypes. Two back-to-back tests:

(a) open loop: measurements and references, those of a log
    (``--profile-from``) or else of the float reference's closed loop, are
    fed to both the C and the reference, and ``u`` and every internal state
    (estimates, consequents, bounds) are compared at every step;
(b) closed loop, when the config has a plant: the C drives the Python
    plant; its tracking-error RMS is compared with the float closed loop's.
    Both measure their plant with the same noise n(k) (a function of the
    seed and the period only) and are scored on the true y.
    Without a plant it is skipped, and verify.json says so.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from . import interface
from .compiler import CompileError, gcc
from .contract import ExternalChannelState, ExternalDiagnostics
from .controller import Controller
from .design import design
from .fileio import write_json
from .progress import Progress
from .qformat import q_wide

TOLERANCES = {
    "fixed": {"u_max_err_rel": 1e-3, "closed_loop_rms_rel_diff": 0.02, "overflow_count": 0},
    "float": {"u_max_err_rel": 1e-5, "closed_loop_rms_rel_diff": 0.02, "overflow_count": 0},
}
_CTYPES = {"int32_t": ctypes.c_int32, "float": ctypes.c_float, "uint16_t": ctypes.c_uint16,
           "uint32_t": ctypes.c_uint32, "uint8_t": ctypes.c_uint8}

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "{p}_controller.h"
/* Host timing harness of it3gen verify: seconds for n steps on fixed inputs. */
double it3v_time_steps({p}_state_t *s, const {p}_inputs_t *in, {p}_outputs_t *out, long n);
double it3v_time_steps({p}_state_t *s, const {p}_inputs_t *in, {p}_outputs_t *out, long n)
{{
    struct timespec a, b;
    long k;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < n; k++) {{
        {p}_step(s, in, out);
    }}
    clock_gettime(CLOCK_MONOTONIC, &b);
    return (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
}}
"""


def compile_shared(gen_dir: Path, build_dir: Path, prefix: str) -> Path:
    """gcc the generated C and the timing harness into a shared library."""
    harness = build_dir / "it3v_harness.c"
    harness.write_text(HARNESS.format(p=prefix))
    lib = build_dir / f"lib{prefix}_controller.so"
    gcc(["-O2", "-fPIC", "-shared", f"-I{gen_dir}", str(gen_dir / f"{prefix}_controller.c"), str(harness),
         "-o", str(lib)], "the generated code")
    return lib


class CLibrary:
    """The generated controller loaded through ctypes, with float conversions."""

    def __init__(self, lib_path: Path, layout: dict):
        self.layout = layout
        self.prefix = p = layout["prefix"]
        self.fixed = layout["numeric"] == "fixed"
        self.lib = ctypes.CDLL(str(lib_path))
        num = ctypes.c_int32 if self.fixed else ctypes.c_float
        n_ch = len(layout["channels"])

        class State(ctypes.Structure):
            _fields_ = [(f["name"], _CTYPES[f["ctype"]] * f["count"]) for f in layout["state_fields"]]

        class Inputs(ctypes.Structure):
            _fields_ = [("y", num * n_ch), ("ref", num * layout["n_ref"])]

        class Outputs(ctypes.Structure):
            _fields_ = [("u", num * n_ch)]

        self.State, self.Inputs, self.Outputs = State, Inputs, Outputs
        for name, res, args in (("init", None, [ctypes.POINTER(State)]),
                                ("step", None, [ctypes.POINTER(State), ctypes.POINTER(Inputs), ctypes.POINTER(Outputs)]),
                                ("state_bytes", ctypes.c_uint32, []),
                                ("overflow_count", ctypes.c_uint32, [ctypes.POINTER(State)]),
                                ("export", ctypes.c_uint16, [ctypes.POINTER(State), ctypes.c_char_p, ctypes.c_uint16]),
                                ("import", ctypes.c_int, [ctypes.POINTER(State), ctypes.c_char_p, ctypes.c_uint16])):
            fn = getattr(self.lib, f"{p}_{name}")
            fn.restype, fn.argtypes = res, args
        self.lib.it3v_time_steps.restype = ctypes.c_double
        self.lib.it3v_time_steps.argtypes = [ctypes.POINTER(State), ctypes.POINTER(Inputs),
                                             ctypes.POINTER(Outputs), ctypes.c_long]
        size = getattr(self.lib, f"{p}_state_bytes")()
        if size != ctypes.sizeof(State):
            raise CompileError(f"state layout mismatch: C has {size} bytes, layout.json {ctypes.sizeof(State)}")
        self.state_bytes = size

    def fn(self, name: str):
        return getattr(self.lib, f"{self.prefix}_{name}")

    def new_state(self):
        state = self.State()
        self.fn("init")(ctypes.byref(state))
        return state

    # conversions between real values and the C's numbers
    def to_c(self, value: float, frac: int) -> int | float:
        return interface.to_c(value, frac, self.fixed)

    def from_c(self, value, frac: int) -> float:
        return interface.from_c(value, frac, self.fixed)

    def inputs(self, y: np.ndarray, refs: list[np.ndarray]):
        values = interface.input_values(self.layout, y, refs)
        n = len(self.layout["channels"])
        inp = self.Inputs()
        for k, value in enumerate(values):
            if k < n:
                inp.y[k] = value
            else:
                inp.ref[k - n] = value
        return inp

    def quantize(self, y: np.ndarray, refs: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        """The measurements as the C receives them (its input formats), back in real units."""
        if not self.fixed:
            return y.astype(np.float32).astype(float), [r.astype(np.float32).astype(float) for r in refs]
        yq = np.array([self.from_c(self.to_c(y[c], ch["y_frac"]), ch["y_frac"])
                       for c, ch in enumerate(self.layout["channels"])])
        refs_q = [np.array([self.from_c(self.to_c(v, f), f) for v, f in zip(refs[c], ch["ref_frac"])])
                  for c, ch in enumerate(self.layout["channels"])]
        return yq, refs_q

    def step(self, state, y, refs) -> np.ndarray:
        out = self.Outputs()
        self.fn("step")(ctypes.byref(state), ctypes.byref(self.inputs(y, refs)), ctypes.byref(out))
        return np.array([self.from_c(out.u[c], ch["u_frac"]) for c, ch in enumerate(self.layout["channels"])])

    def acc_values(self, state, acc: dict) -> np.ndarray:
        """The values of an accumulator (an entry of layout.json's channel accs)."""
        first, end = acc["offset"], acc["offset"] + acc["count"]
        hi = np.array(state.param_hi[first:end], dtype=float)
        lo = np.array(state.param_lo[first:end], dtype=float)
        if not self.fixed:
            return hi + lo
        return hi * 2.0 ** -acc["frac"] + lo * 2.0 ** -(acc["frac"] + self.layout["ext_bits"])

    def set_acc_values(self, state, acc: dict, values) -> None:
        """Write an accumulator's values (rounded to its full format in fixed point)."""
        for k, v in enumerate(values):
            i = acc["offset"] + k
            if self.fixed:
                ext_bits = self.layout["ext_bits"]
                state.param_hi[i], state.param_lo[i] = divmod(q_wide(v, acc["frac"] + ext_bits), 2 ** ext_bits)
            else:
                state.param_hi[i], state.param_lo[i] = v, 0.0

    def ehat(self, state, c: int) -> np.ndarray:
        ch = self.layout["channels"][c]
        raw = getattr(state, f"c{c}_ehat")
        return np.array([self.from_c(raw[j], ch["ehat_frac"][j]) for j in range(ch["n"])])

    def overflow_count(self, state) -> int:
        return int(self.fn("overflow_count")(ctypes.byref(state)))

    def export(self, state) -> bytes:
        buf = ctypes.create_string_buffer(self.layout["export_bytes"])
        n = self.fn("export")(ctypes.byref(state), buf, len(buf))
        return buf.raw[:n]

    def import_(self, state, image: bytes) -> int:
        return int(self.fn("import")(ctypes.byref(state), image, len(image)))


def reference_state_groups(state) -> dict[str, np.ndarray]:
    """The float reference's estimates and adaptive quantities, ``c<c>_<field of ChannelState>``:
    the names of the C's state fields (ehat, theta_a, theta_b, Ja, Jb, delta)."""
    groups = {}
    for c, st in enumerate(state):
        for field in dataclasses.fields(st):
            value = getattr(st, field.name)
            if field.name != "u" and value is not None:
                groups[f"c{c}_{field.name}"] = np.atleast_1d(value)
    return groups


def c_state_groups(clib: CLibrary, state) -> dict[str, np.ndarray]:
    groups = {}
    for c, ch in enumerate(clib.layout["channels"]):
        groups[f"c{c}_ehat"] = clib.ehat(state, c)
        for acc in ch["accs"].values():
            groups[acc["name"]] = clib.acc_values(state, acc)
    return groups


class CController:
    """The generated C with the interface of :class:`codegen.controller.Controller`."""

    def __init__(self, clib: CLibrary, n_channels: int):
        self.clib = clib
        self.n = n_channels
        self.freeze_adaptation = False
        self.reports_estimates = True
        self.state = clib.new_state()

    def initial_state(self):
        self.state = self.clib.new_state()
        return [ExternalChannelState(np.zeros(ch["n"]), 0.0) for ch in self.clib.layout["channels"]]

    def step(self, state, y, refs, s_override=None):
        u = self.clib.step(self.state, y, refs)
        new = [ExternalChannelState(self.clib.ehat(self.state, c), float(u[c])) for c in range(self.n)]
        return u, new, [ExternalDiagnostics() for _ in range(self.n)]


def open_loop(ctrl, measured: list, clib: CLibrary, progress: bool) -> dict:
    """(a): the measurements ``measured`` (per step ``(y, refs)``), as the C's interface carries them
    (int32 formats or float32), through the reference controller ``ctrl`` and the C, step by step."""
    ref_state = ctrl.initial_state()
    state = clib.new_state()
    n = len(measured)
    u_ref = np.zeros((n, len(ref_state)))
    u_c = np.zeros_like(u_ref)
    state_err, state_scale, env = {}, {}, {}
    bar = Progress(n, "verify open loop", enabled=progress)
    for k, (y, refs) in enumerate(measured):
        y_q, refs_q = clib.quantize(y, refs)
        u_ref[k], ref_state, _ = ctrl.step(ref_state, y_q, refs_q)
        u_c[k] = clib.step(state, y_q, refs_q)
        c_groups = c_state_groups(clib, state)
        for name, ref_val in reference_state_groups(ref_state).items():
            err = float(np.max(np.abs(c_groups[name] - ref_val)))
            state_err[name] = max(state_err.get(name, 0.0), err)
            state_scale[name] = max(state_scale.get(name, 0.0), float(np.max(np.abs(ref_val))))
            env.setdefault(name, np.zeros(n))[k] = err
        if k % 200 == 0:
            bar.update(k)
    bar.update(n)
    bar.close()
    u_scale = np.max(np.abs(u_ref), axis=0)
    u_scale[u_scale == 0] = 1.0
    u_err = np.abs(u_c - u_ref)
    return {
        "steps": n,
        "u_max_err_rel": float(np.max(u_err / u_scale)),
        "u_max_err_abs": [float(v) for v in np.max(u_err, axis=0)],
        "u_ref_max": [float(v) for v in u_scale],
        "state_max_err": state_err,
        "state_max_err_rel": {k: state_err[k] / state_scale[k] if state_scale[k] > 0 else state_err[k]
                              for k in state_err},
        "overflow_count": clib.overflow_count(state),
        "_u_err": u_err, "_env": env, "_t": np.arange(n) * ctrl.ts,
    }


def closed_loop(scenario, clib: CLibrary, ref_result, progress: bool) -> dict:
    """(b): the C drives the Python plant; compare tracking-error RMS with the float loop."""
    from .simulate import metrics, rms_rel_diff, run, tracking_rms
    cctrl = CController(clib, len(scenario.config.channels))
    c_scenario = dataclasses.replace(scenario, controller=cctrl)
    c_result = run(c_scenario, progress=progress, label="verify closed loop")
    ref_m, c_m = metrics(ref_result), metrics(c_result)
    return {
        "T": c_result.steps * scenario.config.ts,
        "closed_loop_rms_rel_diff": rms_rel_diff(ref_result, c_result),
        "rms_e_reference": [float(v) for v in tracking_rms(ref_result)],
        "rms_e_c": [float(v) for v in tracking_rms(c_result)],
        "rms_e_tail_reference": ref_m["rms_e_tail"], "rms_e_tail_c": c_m["rms_e_tail"],
        "overflow_count": cctrl.clib.overflow_count(cctrl.state),
        "diverged": None if c_result.diverged is None else str(c_result.diverged),
        "_c_result": c_result, "_reference": ref_result,
    }


def time_per_step(ctrl, clib: CLibrary, record_y, record_refs) -> dict:
    """Host seconds per step of the C (tight loop) and of the Python reference controller ``ctrl``."""
    state = clib.new_state()
    inp = clib.inputs(record_y, record_refs)
    out = clib.Outputs()
    n = 20000
    c_seconds = clib.lib.it3v_time_steps(ctypes.byref(state), ctypes.byref(inp), ctypes.byref(out), n) / n
    st = ctrl.initial_state()
    reps = 2000
    start = time.perf_counter()
    for _ in range(reps):
        _, st, _ = ctrl.step(st, record_y, record_refs)
    py_seconds = (time.perf_counter() - start) / reps
    return {"c_us_per_step": c_seconds * 1e6, "python_us_per_step": py_seconds * 1e6,
            "python_over_c": py_seconds / c_seconds if c_seconds > 0 else math.inf}


def verify(config, gen_dir: Path, out_dir: Path, layout: dict, scenario=None, log=None,
           progress: bool = True) -> dict:
    """(a) on ``log`` (:class:`codegen.logs.Log`) if given, else on the closed loop of ``scenario``; (b) when
    ``scenario`` (with the plant) is given, else skipped. Writes verify.json and the plots; returns the summary."""
    from .simulate import record_measurements, run
    out_dir.mkdir(parents=True, exist_ok=True)
    reference = Controller(config, design(config))
    if log is not None:
        ref_result, measured, source = None, log.measurements(), f"log {log.path}"
    else:
        (ref_result, measured), source = record_measurements(scenario, progress=progress), "the float closed loop"
    with tempfile.TemporaryDirectory(prefix="it3gen-verify-") as build:
        lib_path = compile_shared(gen_dir, Path(build), layout["prefix"])
        clib = CLibrary(lib_path, layout)
        ol = open_loop(reference, measured, clib, progress)
        cl = None
        if scenario is not None:
            if ref_result is None:                       # the open loop ran on the log
                ref_result = run(scenario, progress=progress)
            cl = closed_loop(scenario, clib, ref_result, progress)
        timing = time_per_step(reference, clib, *measured[len(measured) // 2])
    numeric = layout["numeric"]
    tol = TOLERANCES[numeric]
    summary = {
        "numeric": numeric, "fls_eval": layout["fls_eval"], "T": ol["steps"] * config.ts,
        "ts": config.ts, "steps": ol["steps"], "open_loop_on": source,
        "u_max_err_rel": ol["u_max_err_rel"],
        "closed_loop_rms_rel_diff": None if cl is None else cl["closed_loop_rms_rel_diff"],
        "overflow_count": max(ol["overflow_count"], 0 if cl is None else cl["overflow_count"]),
        "open_loop": {k: v for k, v in ol.items() if not k.startswith("_")},
        "closed_loop": ({"skipped": "the config has no [plant]"} if cl is None
                        else {k: v for k, v in cl.items() if not k.startswith("_")}),
        "state_bytes": clib.state_bytes, "timing": timing,
        "tolerances": tol,
    }
    summary["passed"] = bool(summary["u_max_err_rel"] <= tol["u_max_err_rel"]
                             and (cl is None or cl["closed_loop_rms_rel_diff"] <= tol["closed_loop_rms_rel_diff"])
                             and summary["overflow_count"] <= tol["overflow_count"])
    write_json(out_dir / "verify.json", summary)
    names = [ch.name for ch in config.channels]
    _plot_open_loop(ol, names, out_dir, numeric)
    if cl is not None:
        _plot_closed_loop(cl["_reference"], cl["_c_result"], names, out_dir, numeric)
    return summary


def _plot_open_loop(ol, names: list[str], out_dir: Path, numeric: str) -> None:
    import matplotlib.pyplot as plt

    from .plots import save_png
    t = ol["_t"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    floor = 1e-12
    for c, name in enumerate(names):
        axes[0].semilogy(t, np.maximum(ol["_u_err"][:, c] / max(ol["u_ref_max"][c], 1e-30), floor), lw=0.8,
                         label=f"u[{name}]")
    axes[0].axhline(TOLERANCES[numeric]["u_max_err_rel"], color="r", ls="--", lw=1, label="tolerance")
    axes[0].set_ylabel("|u_C − u_ref| / max|u_ref|")
    axes[0].legend(fontsize=8)
    for name, env in ol["_env"].items():
        axes[1].semilogy(t, np.maximum(env, floor), lw=0.8, label=name)
    axes[1].set_ylabel("max |C − reference| per state group")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=7, ncol=3)
    axes[0].set_title(f"Open loop, {numeric} C against the float reference")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save_png(fig, out_dir / "verify_open_loop.png")


def _plot_closed_loop(ref_res, c_res, names: list[str], out_dir: Path, numeric: str) -> None:
    import matplotlib.pyplot as plt

    from .plots import save_png
    n = c_res.steps
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.8 * len(names)), sharex=True, squeeze=False)
    for c, name in enumerate(names):
        ax = axes[c, 0]
        ax.plot(ref_res.t, ref_res.y_true[:, c] - ref_res.r[:, c], "k", lw=1.0, label="float reference")
        ax.plot(c_res.t[:n], c_res.y_true[:n, c] - c_res.r[:n, c], "r--", lw=0.9, label=f"{numeric} C")
        ax.set_ylabel(f"e [{name}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].set_title("Closed loop: tracking error, C controller on the Python plant")
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    save_png(fig, out_dir / "verify_closed_loop.png")
