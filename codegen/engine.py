"""The compiled simulation engine (``it3gen simulate --engine c``): the closed loop in C.

The controller is generated in double mode (the float templates with ``double``, libm's tanh and
the reference's plain projected sums, templates/runtime/it3r_double.h), the plant's RK4 period,
channel states and true a, b come from casadi's code generator (the same Functions
:class:`codegen.plants.Plant` evaluates), and ``templates/engine_loop.c.j2`` steps them like
:func:`codegen.simulate.run`. Python precomputes what the loop reads per period (references,
disturbance, noise) and owns the trace buffers the loop fills; :class:`~codegen.simulate.SimResult`
is then built from them, so metrics.json, trace.csv and the plots are those of the Python engine,
whose figures the engine's equal to rounding (tests/test_engine.py). The Python engine stays the
reference (``verify`` uses it).

The library is compiled once per design into the cache (``$XDG_CACHE_HOME/it3gen/engine``, keyed by
the hash of its sources): controller and loop with the strict flags of the generated C; casadi's
file with ``-O2`` and its own warnings, which the strict flags are not meant for.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from .compiler import gcc
from .controller import LinearController
from .errors import ConfigError, SimulationDiverged
from .lower import build_plan
from .ranges import SignalRanges
from .render import environment, render
from .simulate import DIVERGENCE_LIMIT, RECORDED, Scenario, SimResult

ENGINES = ("python", "c")
PREFIX = "it3e"                     # the engine's symbols: controller, plant, loop
PLANT_FUNCTIONS = ("step", "channels", "true")
PLANT_CFLAGS = ["-O2", "-fPIC", "-std=c99", "-c"]     # casadi's generated C, not held to the strict flags
LOOP_CFLAGS = ["-O3", "-fPIC", "-shared"]             # controller and loop, with compiler.CFLAGS (strict)

# The (N, C) series the loop writes, in the order of it3e_trace_t.
_SERIES = ("y", "y_true", "u", "a_hat", "b_hat", "s", "u_s", "u_unsat", "a_true", "b_true")


def check_options(literal_law: bool, freeze_adaptation: bool, controller: str, fls: str | None) -> None:
    """Refuse what the compiled engine does not run (ConfigError naming the option): it is the generated
    adaptive controller, an IT3FLS of any kind, adapting with the surrogate."""
    if controller != "adaptive":
        raise ConfigError("--engine", f"c runs the generated adaptive controller, not --controller {controller}: "
                                      "use --engine python")
    if fls == "bias":
        raise ConfigError("--engine", "c needs an IT3FLS, not --fls bias: use --engine python")
    if literal_law:
        raise ConfigError("--engine", "c adapts with the surrogate s, not --literal-law: use --engine python")
    if freeze_adaptation:
        raise ConfigError("--engine", "c adapts, the generated C has no --freeze-adaptation: use --engine python")


def cache_dir() -> Path:
    """Where compiled engines are kept: $XDG_CACHE_HOME/it3gen/engine (default ~/.cache)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "it3gen" / "engine"


class Engine:
    """The compiled closed loop of one scenario's design and plant (loaded from the cache, built if absent)."""

    def __init__(self, scenario: Scenario):
        sc = scenario
        ctrl = sc.controller
        if isinstance(ctrl, LinearController):
            raise ConfigError("--engine", "c runs the generated adaptive controller: use --engine python")
        self.scenario = sc
        plan = build_plan(ctrl, SignalRanges.measured({}, "profiled"), PREFIX, "double", fls_eval="sparse")
        files = render(plan)
        self.layout = __import__("json").loads(files["layout.json"])
        plant = sc.plant
        functions = {name: _renamed(plant.functions[name], f"{PREFIX}_plant_{name}") for name in PLANT_FUNCTIONS}
        try:
            gen = ca.CodeGenerator(f"{PREFIX}_plant.c", {"with_header": True})
            for fn in functions.values():
                gen.add(fn)
            files[f"{PREFIX}_plant.c"] = gen.dump()
        except RuntimeError as err:
            raise ConfigError("plant", f"--engine c: casadi cannot generate C for the plant "
                                       f"({str(err).strip().splitlines()[-1]}): use --engine python") from None
        files[f"{PREFIX}_plant.h"] = _plant_header(functions)
        self.orders = [ch.order for ch in sc.config.channels]
        z_offsets = [int(v) for v in np.cumsum([0] + self.orders[:-1])]
        self.n_params = sum(acc["count"] for ch in self.layout["channels"] for acc in ch["accs"].values())
        sizes = {f"sz_{kind}": max(1, *(int(getattr(fn, f"sz_{kind}")()) for fn in functions.values()))
                 for kind in ("arg", "res", "iw", "w")}
        seen = _observed(plan, sc.config)
        channels = [{"index": c, "order": ch.order, "z_offset": z_offsets[c], "ref_offset": pch.ref_offset, **seen[c]}
                    for c, (ch, pch) in enumerate(zip(sc.config.channels, plan.channels))]
        files[f"{PREFIX}_loop.c"] = environment().get_template("engine_loop.c.j2").render(
            source=Path(sc.config.source).name, channels=channels, n_states=len(plant.state_names),
            n_inputs=len(plant.input_names), n_z=sum(self.orders), n_ref=plan.n_ref, n_params=self.n_params,
            limit=f"{DIVERGENCE_LIMIT:.17e}", input_index=sc.input_index, z_offsets=z_offsets, **sizes)
        self.lib = ctypes.CDLL(str(_build(files)))
        self.lib.it3e_run.restype = ctypes.c_long
        self.lib.it3e_run.argtypes = [ctypes.c_long, ctypes.c_double] + [ctypes.c_void_p] * 7

    def run(self) -> SimResult:
        """The closed loop of the scenario: a SimResult like :func:`codegen.simulate.run`'s (its wall time
        includes preparing the inputs and the trace, not the build)."""
        sc, cfg, plant = self.scenario, self.scenario.config, self.scenario.plant
        start = time.perf_counter()
        n, n_c, n_z = sc.n_steps, len(cfg.channels), sum(self.orders)
        ref = np.ascontiguousarray(np.hstack([r[:n] for r in sc.references]))
        noise = np.ascontiguousarray(plant.noise_rows(n))
        dist = np.ascontiguousarray(plant.disturbance_rows(n))
        x0 = np.ascontiguousarray(plant.x0, dtype=float)
        buffers = {name: np.full((n, n_c), np.nan) for name in _SERIES}
        buffers["xhat"], buffers["x"] = np.full((n, n_z), np.nan), np.full((n, n_z), np.nan)
        buffers["plant_state"] = np.full((n, len(plant.state_names)), np.nan)
        buffers["params"] = np.full((n, self.n_params), np.nan)
        trace = (ctypes.c_void_p * len(buffers))(*[b.ctypes.data for b in buffers.values()])
        bad, bad_value = ctypes.c_int(-1), ctypes.c_double(0.0)
        steps = int(self.lib.it3e_run(n, cfg.ts, x0.ctypes.data, ref.ctypes.data, noise.ctypes.data,
                                      dist.ctypes.data, ctypes.addressof(trace), ctypes.addressof(bad),
                                      ctypes.addressof(bad_value)))
        t = np.arange(n) * cfg.ts
        diverged = None
        if bad.value >= 0:
            names = [f"plant state {name}" for name in plant.state_names]
            names += [f"u[{ch.name}]" for ch in cfg.channels]
            names += [f"ehat[{ch.name}][{j}]" for ch in cfg.channels for j in range(ch.order)]
            diverged = SimulationDiverged(float(t[steps - 1]), names[bad.value], bad_value.value)
        rec = {name: np.full((n, n_c), np.nan) for name in RECORDED}
        rec.update({name: buffers[name] for name in _SERIES})
        rec["r"] = np.column_stack([r[:n, 0] for r in sc.references])
        rec.update(self._adaptation(buffers["params"], steps))
        split = np.cumsum(self.orders)[:-1]
        wall = time.perf_counter() - start
        return SimResult(sc, t, xhat=np.split(buffers["xhat"], split, axis=1), x=np.split(buffers["x"], split, axis=1),
                         steps=steps, wall_time=wall, diverged=diverged, plant_state=buffers["plant_state"],
                         reports_adaptation=True, **rec)

    def _adaptation(self, params: np.ndarray, steps: int) -> dict[str, np.ndarray]:
        """Ĵa, Ĵb, δ̂, max |θ| and θ at its box per period (simulate._record_adaptation's figures), from
        the adaptive quantities after each step; NaN past ``steps``."""
        n, n_c = params.shape[0], len(self.orders)
        out = {name: np.full((n, n_c), np.nan) for name in ("Ja", "Jb", "delta", "theta_a_max_abs", "theta_b_max_abs",
                                                          "theta_a_at_box", "theta_b_at_box")}
        rows = params[:steps]
        for c, (ch, lay) in enumerate(zip(self.scenario.config.channels, self.layout["channels"])):
            accs = lay["accs"]

            def block(name: str) -> np.ndarray:
                first = accs[name]["offset"]
                return rows[:, first:first + accs[name]["count"]]

            for name in ("Ja", "Jb", "delta"):
                out[name][:steps, c] = block(name)[:, 0]
            for name, fls in (("theta_a", ch.fls_a), ("theta_b", ch.fls_b)):
                if fls is None:
                    continue
                theta = block(name)
                low, high = fls.theta_range
                out[f"{name}_max_abs"][:steps, c] = np.max(np.abs(theta), axis=1)
                on_box = ((theta <= low) | (theta >= high)) & (theta != fls.theta0)
                out[f"{name}_at_box"][:steps, c] = on_box.any(axis=1)
        return out


def _renamed(fn: ca.Function, name: str) -> ca.Function:
    """The casadi Function ``fn`` under ``name`` (the generated C's symbol), the same expressions."""
    args = fn.sx_in()
    return ca.Function(name, args, fn.call(args))


def _plant_header(functions: dict[str, ca.Function]) -> str:
    """it3e_plant.h: casadi's types and the calls the loop makes."""
    lines = ["/* it3e_plant.h - the plant's casadi-generated functions (codegen/engine.py). */",
             "#ifndef IT3E_PLANT_H", "#define IT3E_PLANT_H", "", "typedef double casadi_real;",
             "typedef long long int casadi_int;", ""]
    lines += [f"int {fn.name()}(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);"
              for fn in functions.values()]
    return "\n".join(lines + ["", "#endif", ""])


def _observed(plan, config) -> list[dict[str, str]]:
    """Per channel, the C of â, b̂, s, u_s and the law (23) before the limits among the step's locals."""
    out = []
    for pch, ch in zip(plan.channels, config.channels):
        sig = pch.signals
        if "b_den_inv" in sig:                     # u = sgn numerator / (|b̂| + eps)
            sign = "-" if ch.b_sign < 0 else ""
            b_hat, u_unsat = sig["b_hat"].c_name, f"{sign}{sig['numerator'].c_name} * {sig['b_den_inv'].c_name}"
        else:                                      # b known: numerator / (b + sgn eps)
            b_hat = f"{ch.b:.17e}"
            u_unsat = f"{1.0 / (ch.b + ch.b_sign * ch.epsilon):.17e} * {sig['numerator'].c_name}"
        out.append({"a_hat": sig["a_hat"].c_name, "b_hat": b_hat, "s": sig["s"].c_name, "u_s": sig["u_s"].c_name,
                    "u_unsat": u_unsat})
    return out


def _build(files: dict[str, str]) -> Path:
    """The engine's shared library for these sources: from the cache, else compiled into it."""
    names = (f"{PREFIX}_controller.h", f"{PREFIX}_controller.c", f"{PREFIX}_plant.h", f"{PREFIX}_plant.c",
             f"{PREFIX}_loop.c")
    digest = hashlib.sha256()
    for name in names:
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(repr((PLANT_CFLAGS, LOOP_CFLAGS)).encode())
    target = cache_dir() / digest.hexdigest()[:24] / f"lib{PREFIX}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="it3gen-engine-", dir=target.parent) as tmp:
        build = Path(tmp)
        for name in names:
            (build / name).write_text(files[name], encoding="utf-8")
        plant_o = build / f"{PREFIX}_plant.o"
        _gcc_plant(build / f"{PREFIX}_plant.c", plant_o)
        lib = build / target.name
        gcc([*LOOP_CFLAGS, f"-I{build}", str(build / f"{PREFIX}_loop.c"), str(plant_o), "-lm",
             "-o", str(lib)], "the compiled simulation engine")
        os.replace(lib, target)                    # atomic: a concurrent build leaves one whole library
    return target


def _gcc_plant(source: Path, obj: Path) -> None:
    """casadi's C of the plant, with PLANT_CFLAGS (its code is casadi's, not held to the strict flags)."""
    import subprocess
    from .compiler import CompileError
    if shutil.which("gcc") is None:
        gcc([], "the plant")                       # the one message for a missing gcc
    proc = subprocess.run(["gcc", *PLANT_CFLAGS, str(source), "-o", str(obj)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"gcc refused casadi's C of the plant:\n{proc.stderr.strip()}")


def run(scenario: Scenario) -> SimResult:
    """The closed loop of ``scenario`` in the compiled engine."""
    return Engine(scenario).run()
