"""C for the operations of the plan: one emitter per operation type (:mod:`codegen.ir`).

:func:`emit` writes an operation of the step function as C statements, in
fixed point or float; an operation type without an emitter is an error. The
snippets that the FLS templates share with the step (the projected 48-bit
update of an accumulator) are functions here too, so each piece of C is
written in one place. All numbers come from the plan; an emitter only
spells them in C.
"""

from __future__ import annotations

from dataclasses import dataclass

from . import ir
from .ir import ShiftTerm
from .c_runtime import EXT_BITS
from .qformat import format_name, q_literal


@dataclass(frozen=True)
class Target:
    """What the C is emitted for: the symbol prefix and the numeric mode."""
    prefix: str
    fixed: bool
    sparse: bool
    real_t: str = "float"           # the C type of a real number outside fixed point: float or double

    @property
    def P(self) -> str:
        return self.prefix.upper()

    @property
    def suffix(self) -> str:
        """The suffix of a short literal of real_t (1.0f, 1.0)."""
        return "f" if self.real_t == "float" else ""

    def lit(self, v: float) -> str:
        """A literal of real_t."""
        return literal(v, self.real_t)


# ---------------------------------------------------------------- spelling numbers and shifts


def real(v: float) -> str:
    """A real value in a comment."""
    return "%.9g" % v


def flit(v: float) -> str:
    """A float literal."""
    return "%.9ef" % v


def dlit(v: float) -> str:
    """A double literal that reads back as exactly v."""
    return "%.17e" % v


def literal(v: float, real_t: str) -> str:
    """A literal of the C type real_t ("float" or "double")."""
    return flit(v) if real_t == "float" else dlit(v)


def shift_round(expr: str, n: int) -> str:
    """The int64 expression shifted right by n with round-half-up (n < 0: shifted left; beyond 62: 0)."""
    if n > 62:
        return "0"
    if n > 0:
        return f"((({expr}) + (int64_t){2 ** (n - 1)}) >> {n})"
    if n == 0:
        return f"({expr})"
    return f"(({expr}) * (int64_t){2 ** (-n)})"


def shift_round32(p: str, x: str, k: int) -> str:
    """The int32 variable x shifted right by k >= 1 with round-half-up, without overflow (p: the prefix)."""
    return f"{p}_shr_round({x}, {k}u)"


def indent(text: str, width: int) -> str:
    """Every non-empty line of text indented by width spaces."""
    return "\n".join(" " * width + line if line else line for line in text.split("\n"))


# ---------------------------------------------------------------- shared snippets


def param(P: str, acc: ir.AccPlan, word: str, index: str | int | None = None) -> str:
    """Parameter ``index`` of an accumulator in the state's ``param_hi`` / ``param_lo`` (word "hi" or
    "lo"), or with no index a pointer to its first one; P: the upper-case prefix."""
    first = f"{P}_{acc.name.upper()}"
    if index is None:
        return f"s->param_{word} + {first}"
    return f"s->param_{word}[{first}{'' if index in (0, '0') else f' + {index}'}]"



def acc_add_block(acc: ir.AccPlan, hi: str, lo: str, dhi: str, dlo: str) -> str:
    """acc += dhi 2^16 + dlo (hi, lo: the accumulator's words), kept in its box: the projection of (36), (38).

    No overflow: |hi| < 2^30 and |dhi| < 2^30 (qformat.accumulator_frac, lower.increment_format).
    """
    hh, hl = acc.high_words
    lh, ll = acc.low_words
    top = 2 ** EXT_BITS - 1
    above = f"hi_ > {hh}" if hl == top else f"hi_ > {hh} || (hi_ == {hh} && (uint16_t)lo_ > {hl}u)"
    below = f"hi_ < {lh}" if ll == 0 else f"hi_ < {lh} || (hi_ == {lh} && (uint16_t)lo_ < {ll}u)"
    return "\n".join([
        "    {",
        f"        uint32_t lo_ = (uint32_t){lo} + ({dlo});",
        f"        int32_t hi_ = {hi} + ({dhi}) + (int32_t)(lo_ >> 16);",
        f"        if ({above}) {{   /* {real(acc.high)} */",
        f"            hi_ = {hh};",
        f"            lo_ = {hl}u;",
        f"        }} else if ({below}) {{   /* {real(acc.low)} */",
        f"            hi_ = {lh};",
        f"            lo_ = {ll}u;",
        "        }",
        f"        {hi} = hi_;",
        f"        {lo} = (uint16_t)lo_;",
        "    }",
    ])


def theta_update_block(t: Target, f: ir.FLSPlan, g: str, th: str, tl: str, z: str) -> str:
    """theta += g zeta (36) for the consequent with words th, tl; g in Q(theta + x), zeta in Q0.16:
    the 48-bit product g z shifted right by x = f.update_shift."""
    x = f.update_shift
    if x == 16:
        update = acc_add_block(f.theta, th, tl, "ph >> 16", "(uint16_t)ph")
    else:
        update = acc_add_block(f.theta, th, tl, f"ph >> {x}",
                               f"(uint16_t)(((uint32_t)ph << {16 - x}) | (uint32_t)(plo >> {x}))")
    return "\n".join([
        "    {",
        "        uint16_t plo;",
        f"        int32_t ph = {t.prefix}_mul48({g}, {z}, &plo);   /* g z = ph 2^16 + plo */",
        indent(update, 4),
        "    }",
    ])


# ---------------------------------------------------------------- one emitter per operation


def _clamped(t: Target, value: str, lo: float, hi: float, frac: int) -> str:
    """value (a float expression) clamped to [lo, hi]."""
    return f"{t.prefix}_clampf({value}, {t.lit(lo)}, {t.lit(hi)})"


I32_LO, I32_HI = -2 ** 31, 2 ** 31 - 1


def _wide_shift_ok(shift: int) -> bool:
    """Whether the runtime's ctl_wsat / ctl_wclamp take the shift (-31 .. 62); a plan beyond it (a shift
    that leaves nothing or saturates every non-zero value) gets the int64 form."""
    return -31 <= shift <= 62


def _clamp64(t: Target, value: str, lo: float, hi: float, frac: int) -> str:
    """The int64 expression value (format frac) clamped to [lo, hi]."""
    return f"(int32_t){t.prefix}_clamp64({value}, (int64_t){q_literal(lo, frac)}, (int64_t){q_literal(hi, frac)})"


def _clamp_bounds(lo: float, hi: float, frac: int) -> tuple[int, int]:
    """[lo, hi] in format frac: inside int32 (the clamped signal's format holds its clamp)."""
    qlo, qhi = q_literal(lo, frac), q_literal(hi, frac)
    assert I32_LO <= qlo <= qhi <= I32_HI, (lo, hi, frac)
    return qlo, qhi


def _clamp32(t: Target, x: str, n: int, lo: float, hi: float, frac: int) -> str:
    """The int32 variable x shifted right by n (rounded; n < 0: left) and clamped to [lo, hi] in format frac,
    in int32 arithmetic: a left shift compares x with the bounds shifted back, so it cannot overflow."""
    qlo, qhi = _clamp_bounds(lo, hi, frac)
    if n > 0:
        return f"{t.prefix}_clamp32({shift_round32(t.prefix, x, n)}, {qlo}, {qhi})"
    if n == 0:
        return f"{t.prefix}_clamp32({x}, {qlo}, {qhi})"
    m = -n
    return f"({x} > {qhi >> m} ? {qhi} : ({x} < {-((-qlo) >> m)} ? {qlo} : (int32_t){t.prefix}_shl((uint32_t){x}, {m}u)))"


def _term_interval(term: ir.Term) -> tuple[int, int]:
    """The exact range of a term's contribution to the accumulator over every int32 signal value."""
    if isinstance(term, ir.ProductTerm):
        k = abs(term.k)
        lo, hi = (I32_LO * k) >> 32, (I32_HI * k) >> 32          # floor(x k 2^-32)
        return (lo, hi) if term.k >= 0 else (-hi, -lo)
    if term.shift > 0:
        n = term.shift
        lo, hi = ((I32_LO >> (n - 1)) + 1) >> 1, ((I32_HI >> (n - 1)) + 1) >> 1
    else:
        lo, hi = I32_LO * 2 ** -term.shift, I32_HI * 2 ** -term.shift
    return (lo, hi) if term.sign > 0 else (-hi, -lo)


def _lincomb_fits_i32(op: ir.LinComb) -> bool:
    """Whether the accumulator fits int32 for every value of the terms' signals (each term's range holds
    0, so every partial sum does too): then int32 arithmetic gives the int64 result bit for bit."""
    ranges = [_term_interval(term) for term in op.terms]
    return (I32_LO <= sum(r[0] for r in ranges) and sum(r[1] for r in ranges) <= I32_HI
            and all(isinstance(term, ir.ProductTerm) or term.shift >= 0 for term in op.terms))


def _lincomb_term(term: ir.Term, p: str) -> tuple[bool, str, str]:
    """A term as (subtracted, int32 value, comment); a term shifted left (shift < 0) gives x itself."""
    x, text = term.signal.c_name, _term_note(term)
    note = f"   /* {text} */" if text else ""
    if isinstance(term, ir.ProductTerm):
        return term.k < 0, f"{p}_mulhi_xk({x}, {abs(term.k)}u)", note
    return term.sign < 0, shift_round32(p, x, term.shift) if term.shift > 0 else x, note


def _term_note(term: ir.Term) -> str:
    """What a term's coefficient is, for a comment: "Kc[0] = 64", the value of a product's, or ""."""
    if term.name:
        return f"{term.name} = {real(term.coef)}"
    return real(term.coef) if isinstance(term, ir.ProductTerm) else ""


def _lincomb32(op: ir.LinComb, t: Target) -> str:
    """A linear combination whose accumulator provably fits int32 (no 64-bit arithmetic on the AVR)."""
    o, p = op.out, t.prefix
    lines = [f"    /* {op.comment} */", "    {", "        int32_t acc = 0;   /* fits int32 for every input */"]
    for term in op.terms:
        neg, value, note = _lincomb_term(term, p)
        lines.append(f"        acc {'-' if neg else '+'}= {value};{note}")
    formats = f"Q{op.acc_frac} to {format_name(o.frac)}"
    if op.clamp:
        lo, hi = op.clamp
        lines.append(f"        {o.c_name} = {_clamp32(t, 'acc', op.shift, lo, hi, o.frac)};   "
                     f"/* {formats}, [{real(lo)}, {real(hi)}] */")
    elif op.shift > 0:        # |result| <= 2^30: no saturation
        lines.append(f"        {o.c_name} = {shift_round32(p, 'acc', op.shift)};   /* {formats} */")
    elif op.shift == 0:
        lines.append(f"        {o.c_name} = acc;   /* {formats} */")
    else:
        lines.append(f"        {o.c_name} = {p}_sat_shl(acc, {-op.shift}u, s);   /* {formats} */")
    lines.append("    }")
    return "\n".join(lines) + "\n"


def _int32_part(terms: tuple[ir.Term, ...]) -> list[ir.Term]:
    """The terms summed in int32 ahead of the 64-bit accumulator, in their order: taken the narrowest
    first while their sum fits int32 for every input (products and terms shifted right)."""
    taken, lo, hi = set(), 0, 0
    narrow = [i for i, term in enumerate(terms) if isinstance(term, ir.ProductTerm) or term.shift >= 0]
    for i in sorted(narrow, key=lambda i: _term_interval(terms[i])[1] - _term_interval(terms[i])[0]):
        tlo, thi = _term_interval(terms[i])
        if I32_LO <= lo + tlo and hi + thi <= I32_HI:
            taken.add(i)
            lo, hi = lo + tlo, hi + thi
    return [term for i, term in enumerate(terms) if i in taken]


def _int32_sum(part: list[ir.Term], p: str) -> tuple[list[str], str]:
    """The C lines summing ``part`` in int32 and the expression of the sum (a lone term added: itself)."""
    if not part:
        return [], ""
    neg, value, note = _lincomb_term(part[0], p)
    if len(part) == 1 and not neg:
        return ([f"        /* {_term_note(part[0])} */"] if note else []), value
    lines = ["        int32_t part = 0;   /* fits int32 for every input */"]
    for term in part:
        neg, value, note = _lincomb_term(term, p)
        lines.append(f"        part {'-' if neg else '+'}= {value};{note}")
    return lines, "part"


def _lincomb(op: ir.LinComb, t: Target) -> str:
    o, p = op.out, t.prefix
    if not t.fixed:
        total = f"0.0{t.suffix}" + "".join(
            f" {'+' if term.coef >= 0 else '-'} "
            + (term.signal.c_name if abs(term.coef) == 1.0 else f"{t.lit(abs(term.coef))} * {term.signal.c_name}")
            for term in op.terms)
        value = _clamped(t, total, *op.clamp, o.frac) if op.clamp else total
        return f"    /* {op.comment} */\n    {o.c_name} = {value};\n"
    if _lincomb_fits_i32(op):
        return _lincomb32(op, t)
    if not (_wide_shift_ok(op.shift) and all(isinstance(term, ir.ProductTerm) or term.shift >= -31 for term in op.terms)):
        return _lincomb64(op, t)
    part = _int32_part(op.terms)
    rest = [term for term in op.terms if all(term is not q for q in part)]
    summed, total = _int32_sum(part, p)
    formats = f"Q{op.acc_frac} to {format_name(o.frac)}"
    lines = [f"    /* {op.comment} */", "    {"]
    last = rest[0]
    if part and len(rest) == 1 and op.clamp is None and op.shift <= 0 and (
            isinstance(last, ir.ProductTerm) or last.shift >= 0):      # two int32 words: no 64-bit accumulator
        neg, value, _ = _lincomb_term(last, p)
        note = f", {_term_note(last)}" if _term_note(last) else ""
        return "\n".join(lines + summed + [
            f"        {o.c_name} = {p}_add_sat({total}, {value}, {int(neg)}u, {-op.shift}u, s);   /* {formats}{note} */",
            "    }"]) + "\n"
    lines += [f"        {p}_wide_t acc;   /* 64 bits: int32 words on AVR */", *summed,
              f"        acc = {f'{p}_wide({total})' if total else f'{p}_wide0()'};"]
    for term in rest:
        neg, value, note = _lincomb_term(term, p)
        if isinstance(term, ir.ShiftTerm) and term.shift < 0:
            call = f"{p}_wadd_shl(&acc, {value}, {-term.shift}u, {int(neg)}u)"
        else:
            call = f"{p}_w{'sub' if neg else 'add'}(&acc, {value})"
        lines.append(f"        {call};{note}")
    if op.clamp:
        qlo, qhi = _clamp_bounds(*op.clamp, o.frac)
        lines.append(f"        {o.c_name} = {p}_wclamp(acc, {op.shift}, {qlo}, {qhi});   "
                     f"/* {formats}, [{real(op.clamp[0])}, {real(op.clamp[1])}] */")
    else:
        lines.append(f"        {o.c_name} = {p}_wsat(acc, {op.shift}, s);   /* {formats} */")
    lines.append("    }")
    return "\n".join(lines) + "\n"


def _lincomb64(op: ir.LinComb, t: Target) -> str:
    """A linear combination in an int64_t accumulator (shifts beyond the wide helpers' range)."""
    o, p = op.out, t.prefix
    lines = [f"    /* {op.comment} */", "    {", "        int64_t acc = 0;"]
    for term in op.terms:
        neg, value, note = _lincomb_term(term, p)
        if isinstance(term, ir.ShiftTerm) and term.shift <= 0:
            value = shift_round(f"(int64_t){value}", term.shift)
        lines.append(f"        acc {'-' if neg else '+'}= {value};{note}")
    value = shift_round("acc", op.shift)
    if op.clamp:
        lines.append(f"        {o.c_name} = {_clamp64(t, value, *op.clamp, o.frac)};")
    else:
        lines.append(f"        {o.c_name} = {p}_sat({value}, s);")
    lines.append("    }")
    return "\n".join(lines) + "\n"


def _mul(op: ir.Mul, t: Target) -> str:
    o, a, b = op.out.c_name, op.a.c_name, op.b.c_name
    sign = "-" if op.negate else ""
    if not t.fixed:
        return f"    {o} = {sign}{a} * {b};   /* {op.comment} */\n"
    if not _wide_shift_ok(op.shift):
        return f"    {o} = {t.prefix}_sat({shift_round(f'{sign}(int64_t){a} * {b}', op.shift)}, s);   /* {op.comment} */\n"
    return (f"    {o} = {t.prefix}_wsat({t.prefix}_wmul({a}, {b}, {int(op.negate)}u), {op.shift}, s);   "
            f"/* {op.comment} */\n")


def _mul_clamp(op: ir.MulClamp, t: Target) -> str:
    o, a, b = op.out, op.a.c_name, op.b.c_name
    sign = "-" if op.negate else ""
    if not t.fixed:
        return f"    /* {op.comment} */\n    {o.c_name} = {_clamped(t, f'{sign}{a} * {b}', op.lo, op.hi, o.frac)};\n"
    if not _wide_shift_ok(op.shift):
        product = _clamp64(t, shift_round(f"{sign}(int64_t){a} * {b}", op.shift), op.lo, op.hi, o.frac)
        return f"    /* {op.comment} */\n    {o.c_name} = {product};\n"
    qlo, qhi = _clamp_bounds(op.lo, op.hi, o.frac)
    product = f"{t.prefix}_wmul({a}, {b}, {int(op.negate)}u)"
    return (f"    /* {op.comment} */\n    {o.c_name} = {t.prefix}_wclamp({product}, {op.shift}, {qlo}, {qhi});   "
            f"/* [{real(op.lo)}, {real(op.hi)}] */\n")


def _abs(op: ir.Abs, t: Target) -> str:
    call = f"{t.prefix}_abs({op.x.c_name}, s)" if t.fixed else f"{t.prefix}_absf({op.x.c_name})"
    return f"    {op.out.c_name} = {call};   /* {op.comment} */\n"


def _add_const(op: ir.AddConst, t: Target) -> str:
    o, x = op.out, op.x
    if not t.fixed:
        return f"    {o.c_name} = {x.c_name} + {t.lit(op.value)};   /* {op.comment} */\n"
    n, c, p = x.frac - o.frac, q_literal(op.value, o.frac), t.prefix
    term = ShiftTerm(x, 1.0, "", 1, n)
    lo, hi = _term_interval(term)
    if n >= 0:
        value = x.c_name if n == 0 else shift_round32(p, x.c_name, n)
        if I32_LO <= lo + c and hi + c <= I32_HI:      # no saturation for any x: int32
            return f"    {o.c_name} = {value} + {c};   /* {op.comment} */\n"
        return f"    {o.c_name} = {p}_add_sat({value}, {c}, 0u, 0u, s);   /* {op.comment} */\n"
    return "\n".join([f"    /* {op.comment} */", "    {", f"        {p}_wide_t acc = {p}_wide0();",
                      f"        {p}_wadd_shl(&acc, {x.c_name}, {-n}u, 0u);", f"        {p}_wadd(&acc, {c});",
                      f"        {o.c_name} = {p}_wsat(acc, 0, s);", "    }"]) + "\n"


def _clamp(op: ir.Clamp, t: Target) -> str:
    o, x = op.out, op.x
    if not t.fixed:
        return f"    {o.c_name} = {_clamped(t, x.c_name, op.lo, op.hi, o.frac)};   /* {op.comment} */\n"
    return (f"    {o.c_name} = {_clamp32(t, x.c_name, x.frac - o.frac, op.lo, op.hi, o.frac)};   "
            f"/* {op.comment}, [{real(op.lo)}, {real(op.hi)}] */\n")


def _recip(op: ir.Recip, t: Target) -> str:
    call = f"{t.prefix}_recip({op.x.c_name}, {op.shift}, s)" if t.fixed else f"1.0{t.suffix} / {op.x.c_name}"
    return f"    {op.out.c_name} = {call};   /* {op.comment} */\n"


def _tanh(op: ir.Tanh, t: Target) -> str:
    fmt = f", {format_name(op.x.frac)}" if t.fixed else ""
    return f"    {op.out.c_name} = {t.prefix}_tanh({op.x.c_name});   /* {op.comment}{fmt} */\n"


def _load(op: ir.Load, t: Target) -> str:
    return f"    {op.out.c_name} = {op.source};   /* {op.comment} */\n"


def _store(op: ir.Store, t: Target) -> str:
    return "".join(f"    {dst} = {src.c_name};\n" for dst, src in op.pairs)


def _acc_add(op: ir.AccAdd, t: Target) -> str:
    acc, d, k = op.acc, op.delta.c_name, op.low_shift
    hi, lo = param(t.P, acc, "hi", op.index), param(t.P, acc, "lo", op.index)
    if not t.fixed:
        return (f"    {t.prefix}_acc_add(&{hi}, &{lo}, {d}, {t.lit(acc.low)}, {t.lit(acc.high)});   "
                f"/* {op.comment} */\n")
    dlo = f"(uint16_t)((uint32_t){d} << {k})" if k else f"(uint16_t){d}"
    return f"    /* {op.comment} */\n{acc_add_block(acc, hi, lo, f'{d} >> {EXT_BITS - k}', dlo)}\n"


def _fls_input(i: int, inp: ir.FLSInput, t: Target) -> list[str]:
    """x[i] = the input / scale clamped to [-1, 1], Q1.30 (or float)."""
    expr, note = inp.signal.c_name, f"{inp.label} / {real(1.0 / inp.inv_scale)}"
    if not t.fixed:
        return [f"        x[{i}] = {t.prefix}_clampf({expr} * {t.lit(inp.inv_scale)}, -1.0{t.suffix}, 1.0{t.suffix});   /* {note} */"]
    pf = inp.frac
    if inp.wide:
        return [f"        x[{i}] = (int32_t){t.prefix}_clamp64({shift_round(f'(int64_t){inp.k} * {expr}', pf + 2)}, "
                f"-{t.P}_ONE, {t.P}_ONE);   /* {note}, Q1.30 */"]
    one = 2 ** pf
    return [f"        x[{i}] = {t.prefix}_mulhi_xk({expr}, {inp.k}u);   /* {note}, {format_name(pf)} */",
            f"        x[{i}] = (x[{i}] > {one} ? {one} : (x[{i}] < -{one} ? -{one} : x[{i}])) * {2 ** (30 - pf)};   "
            "/* in [-1, 1], Q1.30 */"]


def _fls_work_member(f: ir.FLSPlan) -> str:
    """The member of the work union p_fls_work that is f's work space: its own, or in the struct g_<owner>
    when f lends its memberships or reads another FLS's (they live together)."""
    owner = f.mf_owner or (f.name if f.lends_mf else None)
    return f"g_{owner}.{f.name}" if owner is not None else f.name


def _fls_eval(op: ir.FLSEval, t: Target) -> str:
    f, p = op.fls, t.prefix
    work = t.fixed and t.sparse
    borrowed = work and f.mf_from is not None
    lines = [f"    /* {op.comment}: {f.label} */", "    {"]
    if not borrowed:
        lines.append(f"        {'int32_t' if t.fixed else t.real_t} x[{f.n_inputs}];")
        for i, inp in enumerate(f.inputs):
            lines += _fls_input(i, inp, t)
    args = (f", z_{f.name}, z_{f.name}_idx" if f.store_zeta else f", {op.gain.c_name}" if op.gain is not None else "")
    source = f"&{p}_fls_work.g_{f.mf_owner}.{f.mf_owner}" if borrowed else "x"
    wp = f", &{p}_fls_work.{_fls_work_member(f)}" if work else ""
    lines.append(f"        {f.out.c_name} = {p}_fls_{f.name}(s, {source}{args}{wp});")
    lines.append("    }")
    return "\n".join(lines) + "\n\n"


def _fls_update(op: ir.FLSUpdate, t: Target) -> str:
    f, g = op.fls, op.gain.c_name
    hi, lo, z = param(t.P, f.theta, "hi", "k"), param(t.P, f.theta, "lo", "k"), f"z_{f.name}[side][rule]"
    if t.fixed:
        update = indent(theta_update_block(t, f, g, hi, lo, z), 12)
    else:
        update = f"                {t.prefix}_acc_add(&{hi}, &{lo}, {g} * {z}, {t.lit(f.theta.low)}, {t.lit(f.theta.high)});"
    loop = "\n".join([
        "    {",
        "        uint16_t rule;",
        "        uint8_t side;",
        f"        for (rule = 0; rule < {f.max_active}u; rule++) {{",
        "            for (side = 0; side < 2u; side++) {",
        f"                uint16_t k = (uint16_t)(z_{f.name}_idx[rule] + (side ? {f.n_rules}u : 0u));   "
        "/* lower, upper consequent */",
        update,
        "            }",
        "        }",
        "    }",
    ])
    if t.fixed and t.sparse and f.max_active < 256 and f.update_shift in (8, 16):   # the AVR kernel (fls_fixed_sparse.c.j2)
        loop = "\n".join([f"#if defined({t.P}_THETA_ASM)",
                          f"    {t.prefix}_fls_{f.name}_update(s, z_{f.name}_idx, z_{f.name}[0], {g});",
                          "#else", loop, "#endif"])
    return f"    /* {op.comment} */\n{loop}\n\n"


EMITTERS = {
    ir.LinComb: _lincomb, ir.Mul: _mul, ir.MulClamp: _mul_clamp, ir.Abs: _abs, ir.AddConst: _add_const,
    ir.Clamp: _clamp, ir.Recip: _recip, ir.Tanh: _tanh, ir.Load: _load, ir.Store: _store,
    ir.AccAdd: _acc_add, ir.FLSEval: _fls_eval, ir.FLSUpdate: _fls_update,
}


def emit(op, target: Target) -> str:
    """The C statements of one operation; TypeError for an operation without an emitter."""
    emitter = EMITTERS.get(type(op))
    if emitter is None:
        raise TypeError(f"no C emitter for operation {type(op).__name__}")
    return emitter(op, target)
