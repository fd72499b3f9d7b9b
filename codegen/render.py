"""Rendering: the numeric plan laid out in the Jinja2 templates of ``templates/``.

:func:`render` gives every generated file as text: ``<prefix>_controller.h``
and ``<prefix>_controller.c`` (one template each, ``controller.h.j2`` and
``controller.c.j2``, which imports the FLS templates and includes the step
and the image), ``layout.json`` (what a host harness needs to talk to the C)
and ``plan.json`` (every signal's format). The templates only lay out: the
numbers come from the plan (:mod:`codegen.ir`), the C of each operation from
:mod:`codegen.emit`, the runtime from :mod:`codegen.c_runtime`. The
environment is strict: an undefined name is an error.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import jinja2

from . import c_runtime, emit, resources
from .errors import ConfigError
from .fileio import json_text
from .image import ImageLayout, image_layout
from .ir import Plan
from .qformat import q_literal

TEMPLATES = {"controller.h.j2": "{prefix}_controller.h", "controller.c.j2": "{prefix}_controller.c"}
PREFIX_RE = re.compile(r"[a-z][a-z0-9_]{0,23}")
RESERVED_PREFIXES = ("it3", "it3p", "it3v", "it3r", "hal")   # the firmware's, harnesses' and runtime's own names


def check_prefix(prefix: str) -> str:
    """A prefix for the generated symbols: a C identifier stem of the user's, not one of the firmware's."""
    if not PREFIX_RE.fullmatch(prefix):
        raise ConfigError("--prefix", f"{prefix!r} is not a C identifier stem (lower case, digits, _, <= 24 chars)")
    if prefix in RESERVED_PREFIXES:
        raise ConfigError("--prefix", f"{prefix!r} is reserved for the firmware ({', '.join(RESERVED_PREFIXES)})")
    return prefix


@functools.lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(resources.templates_dir())),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True)
    env.globals.update(real=emit.real, flit=emit.flit)
    env.filters["flit"] = emit.flit
    env.filters["c_comment"] = c_comment
    return env


def c_comment(text: str) -> str:
    """``text`` safe inside a C block comment: no comment delimiters, only printable ASCII (a user's file
    name reaches the generated files' headers)."""
    safe = "".join(ch if " " <= ch <= "~" else "?" for ch in str(text))
    return safe.replace("*/", "*?").replace("/*", "?*")


# The C type of a number of the step, per numeric mode ("double": the compiled simulation engine's, codegen/engine.py).
NUM_TYPES = {"fixed": "int32_t", "float": "float", "double": "double"}


def _state_fields(plan: Plan, image: ImageLayout) -> list[dict]:
    """The state struct after overflow_count, in order: the 32-bit words, then the 16-bit low words (no padding)."""
    num_t = NUM_TYPES[plan.numeric]
    fields = [{"ctype": num_t, "name": f"c{ch.index}_ehat", "count": ch.n, "comment": f"ê of channel {ch.name} (27)"}
              for ch in plan.channels]
    fields.append({"ctype": num_t, "name": "u", "count": len(plan.channels), "comment": "control of the previous period"})
    fields.append({"ctype": num_t, "name": "param_hi", "count": image.n_params,
                   "comment": "the adaptive quantities (offsets above): high words of the 48-bit accumulators"
                   if plan.fixed else "the adaptive quantities (offsets above)"})
    fields.append({"ctype": "uint16_t" if plan.fixed else num_t, "name": "param_lo", "count": image.n_params,
                   "comment": "their low 16 bits" if plan.fixed else "their compensation (value = hi + lo)"})
    return fields


def _channel_context(plan: Plan, ch) -> dict:
    """A channel as the templates see it: its plan, the step's local variables, its safe output in C."""
    local_names = []
    for op in ch.pre_ops + ch.ops:
        if op.out is not None and op.out.c_name.startswith("v_") and op.out.c_name not in local_names:
            local_names.append(op.out.c_name)
    safe = q_literal(ch.safe_u, ch.u_frac) if plan.fixed else emit.flit(ch.safe_u)
    return {"index": ch.index, "name": ch.name, "n": ch.n, "ref_offset": ch.ref_offset, "signals": ch.signals,
            "pre_ops": ch.pre_ops, "ops": ch.ops, "stages": ch.stages, "fls": ch.fls, "locals": local_names, "u_frac": ch.u_frac,
            "safe_u": ch.safe_u, "safe_u_literal": safe}


def context(plan: Plan, image: ImageLayout) -> dict:
    """The template variables of a plan."""
    real_t = "double" if plan.numeric == "double" else "float"
    target = emit.Target(plan.prefix, plan.fixed, plan.fls_eval == "sparse", real_t)
    return {
        "p": plan.prefix, "P": plan.prefix.upper(), "fixed": plan.fixed, "numeric": plan.numeric,
        "fls_eval": plan.fls_eval, "source": Path(plan.source).name, "ts_us": int(round(plan.ts * 1e6)),
        "n_ref": plan.n_ref, "channels": [_channel_context(plan, ch) for ch in plan.channels],
        "num_t": NUM_TYPES[plan.numeric], "state_fields": _state_fields(plan, image),
        "accs": image.accs, "offsets": image.offsets, "n_params": image.n_params, "design_hash": image.design_hash,
        "export": {"bytes": image.total_bytes, "header_bytes": image.header_bytes, "data_bytes": image.data_bytes,
                   "param_bytes": image.param_bytes, "header": image.header},
        "runtime": c_runtime.source(plan.numeric, plan.prefix),
        "emit": functools.partial(emit.emit, target=target),
        "theta_update": functools.partial(emit.theta_update_block, target),
        "param": functools.partial(emit.param, plan.prefix.upper()),
        # outside fixed point: the real type, its literals (suffix fs), its bytes and the integer of its bits
        "real_t": real_t, "flit": target.lit, "lits": lambda values: ", ".join(map(target.lit, values)),
        "fs": "f" if real_t == "float" else "", "real_bytes": 8 if real_t == "double" else 4,
        "word_t": "uint64_t" if real_t == "double" else "uint32_t",
        "double": plan.numeric == "double",
    }



def layout(plan: Plan, image: ImageLayout, state_fields: list[dict]) -> dict:
    """What a host harness needs to talk to the generated code (layout.json)."""
    fields = [{"name": "overflow_count", "ctype": "uint32_t", "count": 1}]
    fields += [{"name": f["name"], "ctype": f["ctype"], "count": f["count"]} for f in state_fields]
    channels = [{
        "name": ch.name, "n": ch.n, "ref_offset": ch.ref_offset,
        "y_frac": ch.signals["y"].frac, "ref_frac": [ch.signals[f"r{j}"].frac for j in range(ch.n + 1)],
        "u_frac": ch.u_frac, "ehat_frac": list(ch.ehat_frac),
        "accs": {name: {"name": acc.name, "frac": acc.frac, "count": acc.count, "offset": image.offsets[acc.name]}
                 for name, acc in ch.accs.items()},
    } for ch in plan.channels]
    return {"prefix": plan.prefix, "numeric": plan.numeric, "fls_eval": plan.fls_eval, "ts": plan.ts,
            "n_ref": plan.n_ref, "ext_bits": c_runtime.EXT_BITS, "state_fields": fields, "channels": channels,
            "export_bytes": image.total_bytes, "design_hash": image.design_hash,
            "files": [name.format(prefix=plan.prefix) for name in TEMPLATES.values()]}


def render(plan: Plan) -> dict[str, str]:
    """File name -> text of every generated file."""
    env = environment()
    image = image_layout(plan)
    ctx = context(plan, image)
    files = {out.format(prefix=plan.prefix): env.get_template(tpl).render(**ctx) for tpl, out in TEMPLATES.items()}
    files["layout.json"] = json_text(layout(plan, image, ctx["state_fields"])) + "\n"
    files["plan.json"] = json_text({"headroom": plan.headroom, "log": plan.ranges.log, "signals": plan.report()}) + "\n"
    return files
