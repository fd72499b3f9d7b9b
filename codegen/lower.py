"""Lowering: the controller as a numeric plan (:mod:`codegen.ir`).

:func:`build_plan` follows :meth:`codegen.controller.Controller.step` line by
line and turns every value into a :class:`~codegen.ir.Signal` with a format
and every computation into an operation. A format comes from the signal's
declared range where one exists (projection boxes, control limits, clamps)
or from its measured or given maximum (:mod:`codegen.ranges`: profiled
against the plant, from a log, or from the config) times the headroom; a
signal without either, or that cannot fit its range in 32 bits, is refused
(ConfigError naming the channel and the signal). Each operation's
worst-case error comes from :mod:`codegen.bounds`.

Arithmetic conventions (docs/fixed-point.md):

* products of two signals are formed in 64 bits (``<prefix>_wide_t``: int64_t,
  or two int32 words on AVR), shifted with round-half-up and saturated to
  ``int32_t`` (counted in ``overflow_count``);
* a linear combination adds the high words of 32x32-bit products (a
  constant with 30-31 significant bits times a signal) in one 64-bit
  accumulator (int32 where it provably fits), the coarsest of their formats,
  then rounds and saturates once;
* the adaptive quantities are 48-bit accumulators (``int32_t`` high word
  with one bit of headroom, ``uint16_t`` low word with 16 more fractional
  bits), so an update below the high word's LSB is accumulated, not lost;
* the IT3FLS works on 16-bit words (Q0.16) with 16x16->32-bit products.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import bounds
from .c_runtime import EXT_BITS, MF_BITS, TANH_ERROR_BOUND, TANH_MAX, TANH_X_FRAC, UNIT_FRAC, WEIGHT_FRAC
from .controller import Approximator, ConstantBasis, Controller, LinearController
from .emit import param
from .errors import ConfigError
from .ir import (Abs, AccAdd, AccPlan, AddConst, ChannelPlan, Clamp, FLSEval, FLSInput, FLSPlan, FLSUpdate,
                 LinComb, Load, Mul, MulClamp, Plan, ProductTerm, Recip, ShiftTerm, Signal, Store, Tanh,
                 frozen_mapping)
from .qformat import accumulator_frac, const_bits, frac_bits, power_of_two, q_literal
from .ranges import SignalRanges

DEFAULT_HEADROOM = 4.0
LEVEL_HEADROOM = 8            # each level's contribution to zeta (Q0.32) is shifted right by this
INPUT_REACH_BITS = 24         # an FLS input's range / scale within 2^-24 .. 2^24: 1/scale and signal/scale fit


@dataclass(frozen=True)
class _Context:
    """What every channel's lowering shares."""
    prefix: str
    ranges: SignalRanges
    headroom: float
    ts: float
    fls_eval: str


@dataclass(frozen=True)
class _Format:
    """A signal's name and format, before the operation that forms it gives its error."""
    name: str
    c_name: str
    range: float
    frac: int
    origin: str
    profiled: float | None

    def signal(self, error: float = 0.0) -> Signal:
        return Signal(self.name, self.c_name, self.range, self.frac, self.origin, self.profiled, error)


class _ChannelBuilder:
    """Signals and operations of one channel, in the order of Controller.step."""

    def __init__(self, context: _Context, controller: Controller, c: int, ref_offset: int):
        self.context = context
        self.controller = controller
        self.c = c
        self.cfg = controller.config.channels[c]
        self.des = controller.designs[c]
        self.ref_offset = ref_offset
        self.key = self.cfg.key
        self.signals: dict[str, Signal] = {}
        self.ops: list = []
        self.stage = "errors"               # the profiler's stage of the operations added next (ir.STAGES)
        self.stages: list[str] = []
        self.unranged: list[str] = []      # signals with neither a declared nor a measured or given range

    # -- formats and operations --------------------------------------------
    def fmt(self, name: str, c_name: str | None = None, declared: float | None = None, unit: bool = False,
            floor: float = 1e-6) -> _Format:
        """The format of signal ``name``: unit (Q1.30), declared range, or measured/given range x headroom."""
        full = f"c{self.c}_{name}"
        prof = self.context.ranges.values.get(full)
        if unit:
            rng, frac, origin = 1.0, UNIT_FRAC, "unit"
        elif declared is not None:
            rng, origin = declared, "declared"
            frac = frac_bits(rng, f"{self.key}: signal {name}")
        else:
            if prof is None:             # build_plan refuses the plan, naming every such signal
                self.unranged.append(name)
                return _Format(full, c_name or f"v_c{self.c}_{name}", 1.0, UNIT_FRAC, "none", None)
            headroom = self.context.headroom
            rng, origin = max(prof, floor) * headroom, self.context.ranges.origins[full]
            frac = frac_bits(rng, f"{self.key}: signal {name} ({origin} {prof:.4g}, headroom {headroom:g})")
        return _Format(full, c_name or f"v_c{self.c}_{name}", rng, frac, origin, prof)

    def _record(self, signal: Signal) -> Signal:
        self.signals[signal.name[len(f"c{self.c}_"):]] = signal
        return signal

    def _add(self, op) -> None:
        self.ops.append(op)
        self.stages.append("memberships" if isinstance(op, FLSEval) else self.stage)
        if op.out is not None:
            self._record(op.out)

    def given(self, f: _Format) -> Signal:
        """A signal that no operation forms (an input or a state field)."""
        return self._record(f.signal())

    def lincomb(self, f: _Format, terms: list[tuple], comment: str,
                clamp: tuple[float, float] | None = None) -> Signal:
        """sum(coef x) in one 64-bit accumulator, saturated into f (or clamped to ``clamp``, not counted).

        A term is (coef, x) or (coef, x, name of the coefficient), e.g. "Kc[0]":
        the C names it beside its value.

        A term c x with |c| not a power of two is the high word of the 64-bit
        product of x and c with 30-31 significant bits, floor(k x 2^-32), so
        its format is frac(x) + frac(k) - 32; the accumulator takes the
        coarsest of these and out's (and at most the format in which the sum
        of the terms' bounds fits 62 bits). A term +-2^m x is x shifted into
        it (rounded if finer); a sum of such terms only is exact in the finest
        of their formats.
        """
        names = [t[2] if len(t) == 3 else "" for t in terms if t[0] != 0.0]
        terms = [(t[0], t[1]) for t in terms if t[0] != 0.0]
        bound = sum(abs(c) * s.range for c, s in terms) or 1.0
        self._check_fits_int64(f, bound, [abs(c) * s.range for c, s in terms], names, comment)
        acc_frac = min(61 - (math.floor(math.log2(bound)) + 1), f.frac + 24)
        shifted = [None if power_of_two(c) is None else s.frac - power_of_two(c) for c, s in terms]
        products = [s.frac + const_bits(c) - 32 for (c, s), sf in zip(terms, shifted) if sf is None]
        acc_frac = min(acc_frac, min(products) if products else max(shifted), f.frac)
        rendered = []
        for (coef, s), sf, name in zip(terms, shifted, names):
            if sf is not None:
                rendered.append(ShiftTerm(s, coef, name, 1 if coef > 0 else -1, sf - acc_frac))
            else:
                rendered.append(ProductTerm(s, coef, name, max(-(2 ** 31 - 1), q_literal(coef, acc_frac + 32 - s.frac))))
        error = bounds.lincomb_error(terms, acc_frac, 2.0 ** -f.frac, len(products),
                                     sum(1 for sf in shifted if sf is not None and sf > acc_frac))
        out = f.signal(error)
        self._add(LinComb(out, tuple(rendered), acc_frac, acc_frac - f.frac, clamp, comment))
        return out

    def _check_fits_int64(self, f: _Format, bound: float, parts: list[float], names: list[str],
                          comment: str) -> None:
        """The accumulator of a signal formed from terms reaching ``bound`` in all holds it in f's format:
        bound 2^frac < 2^62, else the C would need an integer wider than int64_t (ConfigError naming the
        signal and its largest term)."""
        if bound * 2.0 ** f.frac < 2.0 ** 62:
            return
        largest = max(range(len(parts)), key=lambda i: parts[i]) if parts else 0
        culprit = f", mostly {names[largest]}" if parts and names[largest] else ""
        raise ConfigError(self.key, f"signal {f.name[len(f'c{self.c}_'):]} ({comment}): its terms reach "
                                    f"{bound:.4g}{culprit}, more than a 64-bit integer holds in its format "
                                    f"(range +-{f.range:.4g}): a constant of the config is out of proportion")

    def mul(self, f: _Format, a: Signal, b: Signal, comment: str, negate: bool = False) -> Signal:
        if a.frac + b.frac < f.frac:         # the product is shifted left into f
            self._check_fits_int64(f, a.range * b.range, [], [], comment)
        out = f.signal(bounds.product_error(a, b, 2.0 ** -f.frac))
        self._add(Mul(out, a, b, a.frac + b.frac - f.frac, negate, comment))
        return out

    def unary(self, op_type, f: _Format, x: Signal, comment: str, error: float = 0.0, **fields) -> Signal:
        out = f.signal(error)
        self._add(op_type(out=out, x=x, comment=comment, **fields))
        return out

    # -- the step -------------------------------------------------------------
    def build_measurements(self, read_states: set[int]) -> None:
        """Operations every channel runs before any FLS: e1, e~1, u⁻ and the x̂_j of ``read_states``, the
        states some FLS (of any channel) reads: an x̂_j no FLS reads is not formed."""
        cfg, c = self.cfg, self.c
        n = cfg.order
        # inputs keep a range of at least 1 (a reference that is 0 in the scenario may not be on a robot)
        self.y = self.given(self.fmt("y", f"in->y[{c}]", floor=1.0))
        self.refs = [self.given(self.fmt(f"r{j}", f"in->ref[{self.ref_offset + j}]", floor=1.0))
                     for j in range(n + 1)]
        self.ehat = [self.given(self.fmt(f"ehat{j}", f"s->c{c}_ehat[{j}]")) for j in range(n)]
        u_lo, u_hi = cfg.u_range
        self.u_max = max(abs(u_lo), abs(u_hi))
        self.u_prev = self.fmt("u_prev", declared=self.u_max).signal()
        self._add(Load(self.u_prev, f"s->u[{c}]", "control of the previous period (u⁻)"))
        self.e1 = self.lincomb(self.fmt("e1"), [(1.0, self.y), (-1.0, self.refs[0])], "e1 = y - r (2)")
        self.etilde1 = self.lincomb(self.fmt("etilde1"), [(1.0, self.e1), (-1.0, self.ehat[0])],
                                "e~1 = e1 - ê1, measurable output error (27)")
        self.xhat = {j: self.lincomb(self.fmt(f"xhat{j}"), [(1.0, self.ehat[j]), (1.0, self.refs[j])],
                                     f"x̂{j + 1} = ê{j + 1} + r^({j}) (2)") for j in sorted(read_states)}
        self.pre_ops, self.ops, self.stages = self.ops, [], []

    def _dead_zone(self, s_abs: Signal, width: float) -> Signal:
        """The robust law's |s| of (38), |s| - min(|s|, width) (controller.dead_zone); |s| itself for width 0.
        The width is rounded to the LSB of |s|: half an LSB more error."""
        if width <= 0:
            return s_abs
        inside = self.unary(Clamp, replace(self.fmt("s_abs_inside", declared=width), frac=s_abs.frac), s_abs,
                            f"|s| within the dead zone {width:.6g}", error=2.0 ** -(s_abs.frac + 1), lo=0.0, hi=width)
        return self.lincomb(self.fmt("s_abs_adapt", declared=s_abs.range), [(1.0, s_abs), (-1.0, inside)],
                            "|s| - min(|s|, dead zone), robust law (38)")

    def build_control(self, channels: list["_ChannelBuilder"]) -> ChannelPlan:
        """Approximators, compensator, control law, adaptive laws and observer of the channel."""
        cfg, des, c = self.cfg, self.des, self.c
        n, ad, comp, ts, sgn = cfg.order, cfg.adaptation, cfg.compensator, self.context.ts, cfg.b_sign
        rates = des.rates
        pm, neg = ("+", "") if sgn > 0 else ("-", "-")       # spelling sgn in the comments
        ehat, etilde1, u_max = self.ehat, self.etilde1, self.u_max
        u_lo, u_hi = cfg.u_range

        # surrogate s = kappa e~1 of e~^T Po Pi (docs/design.md)
        self.stage = "compensator"
        s_fmt = self.fmt("s")
        s = self.lincomb(s_fmt, [(des.surrogate_gain, etilde1, "kappa")],
                         f"s = {des.surrogate_gain:.6g} e~1, surrogate of e~^T Po Pi")

        # IT3FLS approximations (18); theta_a's update (36) is fused into the evaluation, gain ts gamma_a s
        approx_a = self.controller.fls_a[c]
        approx_b = self.controller.fls_b[c]
        gain_theta_a_fmt, shift_a = None, 0
        if rates.gamma_theta_a > 0:
            theta_frac = _theta_frac(approx_a)
            gain_theta_a_fmt, shift_a = increment_format(
                self.fmt("gain_theta_a", declared=ts * rates.gamma_theta_a * s.range), theta_frac,
                f"{self.key}.adaptation.gamma_theta_a")
        share = (shared_inputs(approx_a, approx_b, channels, self.key)
                 if approx_b is not None and self.context.fls_eval == "sparse" else None)
        fls_a = self._fls(approx_a, "a", channels, "fused" if gain_theta_a_fmt else "none", shift_a,
                          lends_mf=share is not None)
        self.stage = "theta_zeta_36"
        gain_theta_a = None
        if gain_theta_a_fmt is not None:
            gain_theta_a = self.lincomb(gain_theta_a_fmt, [(ts * rates.gamma_theta_a, s, "ts gamma_theta_a")],
                                        "ts gamma_theta_a s (36)")
        self.stage = "control_law"          # b̂ >= b_min, after the evaluations ("memberships")
        self._add(FLSEval(fls_a, gain_theta_a, "â = theta_a . zeta_a (18), theta_a update (36)"))
        fls_b = b_hat = None
        if approx_b is not None:
            gain_theta_b_fmt, shift_b = None, 0
            if rates.gamma_theta_b > 0:      # zeta_b is kept for the update once u is known
                gain_theta_b_fmt, shift_b = increment_format(
                    self.fmt("gain_theta_b", declared=ts * rates.gamma_theta_b * s.range * u_max), _theta_frac(approx_b),
                    f"{self.key}.adaptation.gamma_theta_b")
            fls_b = self._fls(approx_b, "b", channels, "after_u" if gain_theta_b_fmt else "none", shift_b,
                              mf_from=share, mf_owner=fls_a.name if share is not None else None)
            self._add(FLSEval(fls_b, None, "b̂ = theta_b . zeta_b (18)"))
            lo, hi = (cfg.b_min, fls_b.theta.high) if sgn > 0 else (fls_b.theta.low, -cfg.b_min)
            b_hat = self.unary(Clamp, self.fmt("b_hat", declared=max(-lo, hi)), fls_b.out,
                               "b̂ >= b_min (errata (24))" if sgn > 0 else "b̂ <= -b_min, b < 0 (errata (24))",
                               lo=lo, hi=hi)

        # compensator (56), with the previous control u⁻ in place of u (errata (40))
        self.stage = "compensator"
        accs = {}
        for name, initial, high in (("Ja", ad.Ja0, ad.J_max), ("Jb", ad.Jb0, ad.J_max),
                                    ("delta", ad.delta0, ad.delta_max)):
            accs[name] = AccPlan(f"c{c}_{name}", 1, accumulator_frac(high, f"{self.key}.adaptation.{name}"), 0.0,
                                 high, initial, f"bound estimate {name} of channel {cfg.name} (38)")
        J = {name: Signal(f"c{c}_{name}", param(self.context.prefix.upper(), acc, "hi", 0), acc.high, acc.frac, "declared")
             for name, acc in accs.items()}
        brace_terms = [(1.0, J["Ja"]), (1.0, J["delta"]), (sgn * cfg.epsilon, self.u_prev, f"{neg}epsilon")]
        uses_jb = fls_b is not None and (rates.gamma_Jb > 0 or ad.Jb0 > 0)
        if uses_jb:
            u_prev_abs = self.unary(Abs, self.fmt("u_prev_abs", declared=u_max), self.u_prev, "|u⁻|")
            Jb_u_prev = self.mul(self.fmt("Jb_u_prev", declared=ad.J_max * u_max), J["Jb"], u_prev_abs, "Ĵb |u⁻|")
            brace_terms.append((1.0, Jb_u_prev))
        if comp.cross_term:
            PcLo_ehat = self.lincomb(self.fmt("PcLo_ehat"),
                                     [(float(v), e, f"(Pc Lo)[{j}]") for j, (v, e) in enumerate(zip(des.PcLo, ehat))],
                                     "ê^T Pc Lo")
            cross_num = self.mul(self.fmt("cross_num"), PcLo_ehat, etilde1, "ê^T Pc Lo e~1")
            s_abs = self.unary(Abs, self.fmt("s_abs", declared=s.range), s, "|s|")
            s_den = self.unary(AddConst, self.fmt("s_den", declared=s.range + comp.epsilon), s_abs,
                              f"|s| + {comp.epsilon:g}", value=comp.epsilon)
            s_den_inv = self._recip(self.fmt("s_den_inv", declared=1.0 / comp.epsilon), s_den, "1 / (|s| + eps_c)")
            cross = self.mul(self.fmt("cross"), cross_num, s_den_inv, "ê^T Pc Lo e~1 / (|s| + eps_c) (56)")
            brace_terms.append((1.0, cross))
        brace = self.lincomb(self.fmt("brace"), brace_terms, f"{{Ĵa + Ĵb|u⁻| + δ̂ {pm} eps u⁻ + cross}} (56)")
        tanh_arg_fmt = replace(self.fmt("tanh_arg", declared=TANH_MAX), frac=TANH_X_FRAC)   # the runtime's tanh format
        tanh_arg = self.lincomb(tanh_arg_fmt, [(1.0 / comp.width, s, "1/width")], f"s / width, width = {comp.width:g}")
        tanh_s = self.unary(Tanh, self.fmt("tanh_s", unit=True), tanh_arg, "tanh(s / width) (56)",
                        error=TANH_ERROR_BOUND)
        u_s = self.mul(self.fmt("u_s"), tanh_s, brace, "u_s = -tanh(s / w) {..} (56)", negate=True)

        # control law (23)
        self.stage = "control_law"
        terms = [(-1.0, fls_a.out), (1.0, self.refs[n]), (1.0, u_s)]
        terms += [(-float(k), e, f"-Kc[{j}]") for j, (k, e) in enumerate(zip(des.Kc, ehat))]
        numerator = self.lincomb(self.fmt("numerator"), terms, "-â + r^(n) - Kc^T ê + u_s (23)")
        # b̂ + eps sgn = sgn (|b̂| + eps): the reciprocal of the magnitude, the sign in the product
        u_fmt = self.fmt("u", declared=u_max)
        if fls_b is None:
            u = self.lincomb(u_fmt, [(1.0 / (cfg.b + sgn * cfg.epsilon), numerator, f"1/(b {pm} epsilon)")],
                             f"u = (..) / (b {pm} eps), b = {cfg.b:g} known, control limits (23)", clamp=(u_lo, u_hi))
        else:
            b_mag, mag = b_hat, "b̂" if sgn > 0 else "|b̂|"
            if sgn < 0:
                b_mag = self.unary(Abs, self.fmt("b_hat_abs", declared=b_hat.range), b_hat, "|b̂|")
            b_den = self.unary(AddConst, self.fmt("b_den", declared=b_mag.range + cfg.epsilon), b_mag,
                               f"{mag} + eps", value=cfg.epsilon)
            b_den_inv = self._recip(self.fmt("b_den_inv", declared=1.0 / (cfg.b_min + cfg.epsilon)), b_den,
                                    f"1 / ({mag} + eps)")
            u = u_fmt.signal()
            if numerator.frac + b_den_inv.frac < u.frac:
                self._check_fits_int64(u_fmt, numerator.range * b_den_inv.range, [], [], "u (23)")
            self._add(MulClamp(u, numerator, b_den_inv, numerator.frac + b_den_inv.frac - u.frac, sgn < 0, u_lo, u_hi,
                               f"u = {neg}(..) / ({mag} + eps), control limits (23)"))

        # adaptive laws (36), (38): the theta_b update needs u
        self.stage = "theta_zeta_36"
        if fls_b is not None and fls_b.update != "none":
            gain_theta_b_s = self.lincomb(self.fmt("gain_theta_b_s", declared=ts * rates.gamma_theta_b * s.range),
                              [(ts * rates.gamma_theta_b, s, "ts gamma_theta_b")], "ts gamma_theta_b s")
            gain_theta_b = self.mul(gain_theta_b_fmt, gain_theta_b_s, u, "ts gamma_theta_b s u (36)")
            self._add(FLSUpdate(fls_b, gain_theta_b, "theta_b += ts gamma_b s zeta_b u (36)"))
        laws = [(name, rate) for name, rate in (("Ja", rates.gamma_Ja), ("Jb", rates.gamma_Jb),
                                                ("delta", rates.gamma_delta))
                if rate > 0 and (name != "Jb" or uses_jb)]
        self.stage = "bounds_38"
        s_abs = self.signals.get("s_abs")           # formed for the cross term, or here if a law (38) runs
        if s_abs is None and laws:
            s_abs = self.unary(Abs, self.fmt("s_abs", declared=s.range), s, "|s|")
        if laws:
            s_abs = self._dead_zone(s_abs, rates.dead_zone_s)
        u_abs = None
        if uses_jb and rates.gamma_Jb > 0:
            u_abs = self.unary(Abs, self.fmt("u_abs", declared=u_max), u, "|u|")
        increments = {}               # (gain, accumulator format) -> ts gamma |s|: Ja and delta share it when equal
        for name, rate in laws:
            extra = u_abs if name == "Jb" else None
            gain, acc = ts * rate, accs[name]
            key = (gain, acc.frac)
            if extra is None and key in increments:
                inc = increments[key]
            else:
                inc_fmt = self.fmt(f"d{name}", declared=gain * s.range * (extra.range if extra else 1.0))
                # at most the low word's resolution (one rounding), an increment below 2^30 LSB of the high word
                inc_fmt = replace(inc_fmt, frac=max(min(inc_fmt.frac, acc.frac + EXT_BITS), acc.frac + 1))
                if extra is None:
                    inc = increments[key] = self.lincomb(inc_fmt, [(gain, s_abs, f"ts gamma_{name}")],
                                                                      f"ts gamma_{name} |s| (38)")
                else:
                    g = self.lincomb(self.fmt(f"gain_{name}", declared=gain * s.range), [(gain, s_abs, f"ts gamma_{name}")],
                                     f"ts gamma_{name} |s|")
                    inc = self.mul(inc_fmt, g, extra, f"ts gamma_{name} |s| |u| (38)")
            self._add(AccAdd(acc, 0, inc, acc.frac + EXT_BITS - inc.frac,
                             f"{name} += ts gamma |s|{' |u|' if extra else ''}, kept in [0, {acc.high:g}] (38)"))

        # observer (27), exact ZOH: ê <- Ad ê + Bd e1, in increment form ê + ((Ad - I) ê + Bd e1)
        self.stage = "observer"
        ehat_next = []
        for j in range(n):
            next_fmt = replace(self.fmt(f"ehat{j}"), name=f"c{c}_ehat{j}_next", c_name=f"v_c{c}_ehat{j}_next")
            terms = [(float(des.Ad[j, k]) - (1.0 if j == k else 0.0), ehat[k], f"Ad[{j}][{k}]" + (" - 1" if j == k else ""))
                     for k in range(n)]
            terms += [(float(des.Bd[j]), self.e1, f"Bd[{j}]"), (1.0, ehat[j])]
            ehat_next.append(self.lincomb(next_fmt, terms, f"ê{j + 1} <- Ad ê + Bd e1 (27), exact zero-order hold"))
        self._add(Store(tuple((f"s->c{c}_ehat[{j}]", e) for j, e in enumerate(ehat_next)), "observer state"))
        self._add(Store(((f"out->u[{c}]", u),), "control output"))
        accs["theta_a"] = fls_a.theta
        if fls_b is not None:
            accs["theta_b"] = fls_b.theta
        self._add(Store(((f"s->u[{c}]", u),), "u⁻ of the next period"))
        return ChannelPlan(c, cfg.name, n, self.ref_offset, frozen_mapping(self.signals), tuple(self.pre_ops),
                           tuple(self.ops), tuple(f for f in (fls_a, fls_b) if f is not None), frozen_mapping(accs),
                           tuple(e.frac for e in ehat), u.frac, min(max(0.0, u_lo), u_hi), tuple(self.stages))

    def _recip(self, f: _Format, x: Signal, comment: str) -> Signal:
        out = f.signal(bounds.reciprocal_error(f.range, 2.0 ** -f.frac))
        self._add(Recip(out, x, x.frac + f.frac, comment))
        return out

    def _fls(self, approx: Approximator, function: str, channels: list["_ChannelBuilder"], update: str,
             update_shift: int, lends_mf: bool = False, mf_from: tuple[int, ...] | None = None,
             mf_owner: str | None = None) -> FLSPlan:
        """The plan of one IT3FLS: its tables in their formats, its inputs, its consequents; ``mf_from``:
        the inputs of ``mf_owner`` (lends_mf) whose memberships are this FLS's (sparse fixed C)."""
        f = approx.fls
        check_two_adjacent(f, approx.cfg.key)
        lo, hi = approx.theta_low, approx.theta_high
        theta_frac = _theta_frac(approx)
        label = f"{function}[{self.cfg.name}]"
        name = f"c{self.c}_{function}"
        theta = AccPlan(f"c{self.c}_theta_{function}", f.n_params, theta_frac, lo, hi, approx.cfg.theta0,
                        f"consequents of {label} (20), [thl, thu]")
        levels, weights = sparse_levels(f) if self.context.fls_eval == "sparse" else (f.levels, f.weights)
        levels = np.asarray(levels, dtype=float)
        inv_wu = tuple(1.0 / float(w) for ws in f.upper_width for w in ws)
        inv_wl = tuple(1.0 / float(w) for ws in f.lower_width for w in ws)
        t_frac = _t_frac(f, approx.cfg.key)
        iw_frac = t_frac + 2
        dk = d_shift(f.n_inputs) if self.context.fls_eval == "sparse" and f.n_inputs > 1 else None
        zeta_error = bounds.fls_zeta_error(f, t_frac, levels, weights, dk)
        theta_bound = max(abs(lo), abs(hi))
        out_name = "a_hat" if function == "a" else "b_hat_raw"      # b̂ is clamped to |b̂| >= b_min afterwards
        out = Signal(f"c{self.c}_{out_name}", f"v_c{self.c}_{out_name}", theta_bound, theta_frac, "declared", None,
                     bounds.fls_output_error(theta_bound, zeta_error, f.n_inputs, 2.0 ** -theta_frac))
        strides = tuple(int(np.prod(f.n_sets[i + 1:])) for i in range(f.n_inputs))
        centers = tuple(float(v) for c in f.centers for v in c)
        beta = tuple(levels / 2.0)
        weight = tuple(float(w) for w in weights)
        set_offset = tuple(int(o) for o in np.concatenate(([0], np.cumsum(f.n_sets)[:-1])))
        tables = dict(center_q=tuple(q_literal(v, UNIT_FRAC) for v in centers),
                      wu_q=tuple(q_literal(1.0 / v, UNIT_FRAC) for v in inv_wu),
                      inv_wu_q=tuple(q_literal(v, iw_frac) for v in inv_wu),
                      inv_wl_q=tuple(q_literal(v, iw_frac) for v in inv_wl))
        sets = list(zip(*tables.values()))
        beta_q = tuple(q_literal(v, MF_BITS) for v in beta)
        return FLSPlan(
            name=name, label=label, n_inputs=f.n_inputs, n_sets=tuple(f.n_sets), n_rules=f.n_rules,
            n_levels=len(levels), strides=strides,
            rule_offsets=tuple(sum(strides[i] for i in range(f.n_inputs) if (k >> (f.n_inputs - 1 - i)) & 1)
                               for k in range(2 ** f.n_inputs)),
            set_offset=set_offset,
            centers=centers, inv_wu=inv_wu, inv_wl=inv_wl, alpha=tuple((2.0 - levels) / 2.0), beta=beta,
            weight=weight,
            **tables,
            beta_q=beta_q, beta_steps=beta_steps(beta_q),
            weight_q=tuple(q_literal(v, WEIGHT_FRAC) for v in weight),
            inputs=tuple(self._fls_input(inp, channels, f"{approx.cfg.key}.inputs[{i}].scale")
                         for i, inp in enumerate(approx.inputs)), theta=theta,
            iw_frac=iw_frac, t_frac=t_frac, n_b=f.n_inputs // 2, level_headroom=LEVEL_HEADROOM, d_shift=d_shift(f.n_inputs),
            zeta_error=zeta_error, out=out,
            max_active=f.n_rules if self.context.fls_eval == "dense" else 2 ** f.n_inputs,
            update=update, update_shift=update_shift, lends_mf=lends_mf, mf_from=mf_from, mf_owner=mf_owner,
            **mf_facts([sets[o:o + k] for o, k in zip(set_offset, f.n_sets)]))

    @staticmethod
    def _fls_input(inp, channels: list["_ChannelBuilder"], key: str) -> FLSInput:
        """x̂ of a channel (formed before any FLS runs) or its previous control, divided by the scale."""
        owner = channels[inp.channel]
        signal = owner.xhat[inp.state] if inp.source == "state" else owner.u_prev
        inv_scale = 1.0 / inp.scale
        k_frac = const_bits(inv_scale)
        pf = k_frac + signal.frac - 32
        reach = signal.range * inv_scale         # the largest |signal| / scale
        if not 2.0 ** -INPUT_REACH_BITS <= reach <= 2.0 ** INPUT_REACH_BITS:
            raise ConfigError(key, f"{inp.label} / {inp.scale:g} reaches {reach:.4g} over the signal's range "
                                   f"+-{signal.range:.4g}, outside 2^-{INPUT_REACH_BITS} .. 2^{INPUT_REACH_BITS}, "
                                   "where 1/scale and the product fit the C's integers: give a scale near the "
                                   "signal's range")
        return FLSInput(signal, inp.label, inv_scale, q_literal(inv_scale, k_frac), k_frac, pf,
                        wide=pf >= UNIT_FRAC or pf < 8)


def mf_facts(sets: list[list[tuple[int, int, int, int]]]) -> dict:
    """The FLSPlan fields fire_tests, mf_inv, wl_shift, mf_runs (ir.py) from each input's sets (center, wu,
    1/wu, 1/wl as in the C tables). The search for the first set whose upper MF fires stops at the last
    but one: set ns - 2 is the answer when no earlier one fires."""
    i32_min, i32_max = -2 ** 31, 2 ** 31 - 1
    fire_tests, mf_inv, wl_shift = [], [], []
    for s in sets:
        tests = []
        for k, (c, wu, _, _) in enumerate(s[:-2]):
            lo, hi = c - wu + 1, c + wu - 1                      # |x - c| < wu, x an int32
            if lo <= hi and lo <= i32_max and hi >= i32_min:     # else set k never fires
                tests.append((k, lo if lo > i32_min else None, hi if hi < i32_max else None))
                if tests[-1][1:] == (None, None):
                    break                                        # set k always fires
        fire_tests.append(tuple(tests))
        inv = {(iwu, iwl) for (_, _, iwu, iwl) in s}
        mf_inv.append(next(iter(inv)) if len(inv) == 1 else None)
        iwu, iwl = mf_inv[-1] or (1, 0)
        wl_shift.append(next((j for j in range(1, 16) if iwu % 2 ** 16 == 0 and iwl == iwu << j), 0))
    runs = [[0, 1]]
    for i in range(1, len(sets)):
        if sets[i] == sets[i - 1] and mf_inv[i] is not None:   # the same sets, no table read
            runs[-1][1] = i + 1
        else:
            runs.append([i, i + 1])
    return dict(fire_tests=tuple(fire_tests), mf_inv=tuple(mf_inv), wl_shift=tuple(wl_shift),
                mf_runs=tuple(tuple(r) for r in runs))


def beta_steps(beta_q: tuple[int, ...]) -> tuple[int, ...] | None:
    """beta_q[q] - beta_q[q - 1] - beta_q[0] for q >= 1 where each is -1, 0 or 1 (evenly spaced levels,
    rounded), else None: the sparse C then forms every level's (s_q / 2)(U - L) from the one product of
    level 0 by additions, exactly."""
    steps = tuple(b - a - beta_q[0] for a, b in zip(beta_q, beta_q[1:]))
    return steps if all(abs(e) <= 1 for e in steps) else None


def _t_frac(f, key: str) -> int:
    """|x - c| / w is Q(t_frac), t_frac a multiple of 8: 1 - t in Q0.32 is then a byte shift."""
    inv = [1.0 / float(w) for ws in list(f.upper_width) + list(f.lower_width) for w in ws]
    t_frac = min(24, (frac_bits(max(inv), f"{key}: inverse widths") - 2) // 8 * 8)
    if t_frac < 8:
        raise ConfigError(key, "a membership width below 2^-22 is not supported")
    return t_frac


def shared_inputs(approx_a: Approximator, approx_b: Approximator, channels: list["_ChannelBuilder"],
                  key: str) -> tuple[int, ...] | None:
    """For each input of b, an input of a of the same signal, scale and sets (so the same memberships
    (6)-(9) in C), or None when some input of b has none: b then reads a's memberships."""
    fa, fb = approx_a.fls, approx_b.fls
    try:                         # a config error is reported where each FLS is planned
        if _t_frac(fa, key) != _t_frac(fb, key):
            return None
        ins_a = [_ChannelBuilder._fls_input(inp, channels, key) for inp in approx_a.inputs]
        ins_b = [_ChannelBuilder._fls_input(inp, channels, key) for inp in approx_b.inputs]
    except ConfigError:
        return None
    out = []
    for i, inp in enumerate(ins_b):
        j = next((j for j, other in enumerate(ins_a) if other.signal is inp.signal and other.k == inp.k
                  and other.k_frac == inp.k_frac and np.array_equal(fa.centers[j], fb.centers[i])
                  and np.array_equal(fa.lower_width[j], fb.lower_width[i])
                  and np.array_equal(fa.upper_width[j], fb.upper_width[i])), None)
        if j is None:
            return None
        out.append(j)
    return tuple(out)


def _theta_frac(approx: Approximator) -> int:
    """Format of an FLS's consequents: the accumulator format of their projection box."""
    lo, hi = approx.theta_low, approx.theta_high
    return accumulator_frac(max(abs(lo), abs(hi)), f"{approx.cfg.key}.theta_range")


def increment_format(gain: _Format, theta_frac: int, key: str) -> tuple[_Format, int]:
    """The gain g of theta += g zeta in theta's format plus x in [1, 16] fractional bits, and x.

    The increment g zeta (zeta in Q0.16) is then a 48-bit product with 16 + x
    more fractional bits than theta, shifted right by x into the accumulator.
    x = 16 resolves g to 2^-16 of theta's LSB; fewer when g's range needs the
    bits, 8 rather than 9 .. 15 (byte shifts are cheap on 8-bit MCUs). x >= 1
    keeps the high-word increment below 2^30. A g whose range needs x < 1 (one
    period's step larger than the consequents' whole format) would saturate
    where the float reference does not: refused, ConfigError at ``key``.
    """
    if gain.frac - theta_frac < 1:
        raise ConfigError(key, f"one period's update ts gamma |s| reaches {gain.range:.4g}, beyond the "
                               f"consequents' box and its format (2^{30 - theta_frac:d}): lower the rate or widen "
                               "theta_range")
    x = min(16, gain.frac - theta_frac)
    if 8 < x < 16:
        x = 8
    return replace(gain, frac=theta_frac + x), x


def d_shift(n_inputs: int) -> int:
    """The sparse C's D(s) = (sum fa)(sum fb) 2^-d_shift per side, floored: 8 up to 7 inputs (whole-byte
    shifts, < 2^(24 + n) fits 32 bits), else n + 1 (Q(n+1).(31-n), from the 64-bit product)."""
    return 8 if n_inputs <= 7 else n_inputs + 1


def sparse_levels(fls) -> tuple[np.ndarray, np.ndarray]:
    """The secondary levels and weights the sparse C evaluates: for one input D(s) = sum_j (U_j + L_j)
    at every level, so (21)-(22) are the cuts at the one level s = sum_q w_q s_q, weight 1."""
    if fls.n_inputs == 1:
        return np.array([float(np.dot(fls.weights, fls.levels))]), np.ones(1)
    return np.asarray(fls.levels, dtype=float), np.asarray(fls.weights, dtype=float)


def check_two_adjacent(fls, key: str) -> None:
    """The C evaluates two adjacent sets per input: refuse sets where three overlap."""
    for i, (c, wu) in enumerate(zip(fls.centers, fls.upper_width)):
        for j in range(len(c)):
            for k in range(j + 2, len(c)):
                if (c[k] - wu[k]) < (c[j] + wu[j]) and max(c[j] - wu[j], c[k] - wu[k]) < min(c[j] + wu[j], c[k] + wu[k]):
                    lo = max(c[j] - wu[j], c[k] - wu[k], -1.0)
                    hi = min(c[j] + wu[j], c[k] + wu[k], 1.0)
                    if lo < hi:
                        raise ConfigError(f"{key}.upper_width",
                                          f"input {i}: sets {j} and {k} overlap on ({lo:.4g}, {hi:.4g}); "
                                          "the C FLS needs at most two adjacent sets firing")


def build_plan(controller: Controller, ranges: SignalRanges, prefix: str, numeric: str = "fixed",
               headroom: float = DEFAULT_HEADROOM, fls_eval: str = "sparse") -> Plan:
    """The numeric plan of a controller, its signals sized by ``ranges`` (:func:`codegen.ranges.signal_ranges`)."""
    cfg = controller.config
    if isinstance(controller, LinearController):
        raise ConfigError("--controller", "the linear controller is an ablation of the float reference only: "
                                          "the C generator implements the adaptive controller")
    if any(isinstance(a.fls, ConstantBasis) for a in controller.fls_a + controller.fls_b if a is not None):
        raise ConfigError("--fls", "bias (one adaptive constant per FLS) is an ablation of the float reference "
                                   "only: the C generator needs an IT3FLS (type1, type2 or type3)")
    for ch in cfg.channels:
        if ch.adaptation.bound != "projection":
            raise ConfigError(f"{ch.key}.adaptation.bound", "the C generator supports bound = \"projection\" only")
    context = _Context(prefix, ranges, headroom, cfg.ts, fls_eval)
    builders, offset = [], 0
    for c, ch in enumerate(cfg.channels):
        builders.append(_ChannelBuilder(context, controller, c, offset))
        offset += ch.order + 1
    approximators = [a for a in controller.fls_a + controller.fls_b if a is not None]
    read = {(inp.channel, inp.state) for a in approximators for inp in a.inputs if inp.source == "state"}
    for c, b in enumerate(builders):   # every channel's x̂ and u⁻ exist before any FLS runs
        b.build_measurements({j for ch, j in read if ch == c})
    channels = tuple(b.build_control(builders) for b in builders)
    unranged = {b.key: list(dict.fromkeys(b.unranged)) for b in builders if b.unranged}
    if unranged and numeric != "double":         # double (the simulation engine's) has no formats to size
        first, *others = unranged
        missing = "; ".join([", ".join(unranged[first])] + [f"{key}.ranges: {', '.join(unranged[key])}"
                                                            for key in others])
        raise ConfigError(f"{first}.ranges",
                          f"no [plant] to profile the signals and no range given for {missing}; give a log of "
                          "the robot (--profile-from LOG.csv) or the [low, high] of each in [channel.ranges] "
                          "(docs/fixed-point.md)")
    return Plan(cfg.source, prefix, numeric, fls_eval, cfg.ts, headroom, channels, ranges)
