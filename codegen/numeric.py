"""Numeric planning: a fixed-point format for every signal, and the op list of the step.

The step function of :mod:`codegen.controller` is compiled into an ordered
list of operations (``ops``) per channel, each naming its operands and its
result. Every signal has a format ``Q(31-f).f`` in an ``int32_t`` (``f``
fractional bits); the format comes from the signal's range: the declared
range where one exists (projection boxes, control limits, clamps) or the
profiled maximum of a float-reference run over the config's scenario times a
stated headroom. A signal that cannot fit its range in 32 bits is refused.

Arithmetic conventions of the generated C (docs/fixed-point.md):

* products of two signals are formed in ``int64_t``, shifted with
  round-half-up and saturated to ``int32_t``; a saturation counts into
  ``overflow_count``;
* linear combinations add the high words of 32x32-bit products (a constant
  with 30-31 significant bits times a signal) in one ``int64_t``
  accumulator, the coarsest of their formats, then round and saturate once;
* the adaptive quantities are 48-bit accumulators (``int32_t`` high word
  with the signal's format and one bit of headroom, ``uint16_t`` low word
  with 16 more fractional bits), so an update below the high word's LSB is
  accumulated, not lost;
* the IT3FLS works on 16-bit words (Q0.16 memberships, firings, zeta) with
  16x16->32-bit products, the memberships of each input scaled by a power of
  two and the type-reduction weights given one exponent per evaluation;
* ``1/x`` uses a normalised Newton-Raphson reciprocal (relative error
  <= 2^-27); ``tanh`` a 129-entry cubic Hermite table on [0, 8] (absolute
  error <= 5e-7).

In float mode the same op list is rendered with ``float`` arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .controller import Approximator
from .errors import ConfigError

EXT_BITS = 16                 # extra fractional bits of the 48-bit accumulators
UNIT_FRAC = 30                # Q1.30 for tanh (and the normalised FLS inputs)
MF_BITS = 16                  # FLS memberships, cuts, firings and zeta: Q0.16 words
TANH_MAX = 8.0                # tanh(x) = sign(x) beyond |x| = 8 (error < 2.3e-7)
TANH_SEGMENTS_PER_UNIT = 16   # table step h = 1/16
TANH_ERROR_BOUND = 5e-7       # Hermite h^4/384 max|f''''| + tail 1 - tanh(8), rounded up
RECIP_REL_ERROR = 2.0 ** -27  # Newton-Raphson from 48/17 - 32/17 m: two steps in Q1.15, one in Q1.31
DEFAULT_HEADROOM = 4.0


def frac_bits(value_range: float, name: str, headroom: float = 1.0) -> int:
    """Fractional bits of an int32 holding |x| <= value_range * headroom."""
    span = max(value_range * headroom, 2.0 ** -40)
    int_bits = math.floor(math.log2(span)) + 1          # bits left of the point
    frac = 31 - int_bits
    if frac < 0:
        raise ConfigError(name, f"range +-{value_range * headroom:.6g} does not fit a 32-bit signal")
    return min(frac, 60)


def accumulator_frac(value_range: float, name: str) -> int:
    """Format of an accumulator's high word: one bit of headroom, |hi| < 2^30.

    With increments below 2^30 as well, hi + increment never overflows an
    int32, so the update and its projection are plain 32-bit arithmetic.
    """
    return frac_bits(value_range, name) - 1


def const_bits(value: float) -> int:
    """Fractional bits giving a nonzero constant 30-31 significant bits."""
    return min(62, 30 - math.floor(math.log2(abs(value))))


def power_of_two(value: float) -> int | None:
    """m when |value| = 2^m exactly, else None."""
    mantissa, exponent = math.frexp(abs(value))
    return exponent - 1 if mantissa == 0.5 else None


def q_literal(value: float, frac: int) -> int:
    """round(value * 2^frac) as an int32 literal (saturated)."""
    v = int(round(value * 2.0 ** frac))
    return max(-(2 ** 31), min(2 ** 31 - 1, v))


@dataclass
class Signal:
    """One value of the step function and its fixed-point format."""
    name: str
    c_name: str               # C expression naming it (local variable or state field)
    range: float              # the range the format is sized for (headroom included)
    frac: int
    origin: str               # "declared", "profiled" or "unit"
    profiled: float | None = None
    error: float = 0.0        # worst-case error of the op producing it

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.frac

    def report_row(self) -> dict:
        return {"signal": self.name, "range": self.range, "profiled": self.profiled, "origin": self.origin,
                "format": f"Q{31 - self.frac}.{self.frac}", "resolution": self.lsb,
                "worst_case_error": max(self.error, 0.5 * self.lsb)}


# ---------------------------------------------------------------------------
# Profiling
# ---------------------------------------------------------------------------

class Profile:
    """Running max |value| of every signal of the step, from a float closed-loop run."""

    def __init__(self, scenario):
        self.scenario = scenario
        self.max: dict[str, float] = {}

    def _see(self, name: str, value) -> None:
        v = float(np.max(np.abs(value)))
        if not math.isfinite(v):
            return
        if v >= self.max.get(name, 0.0):
            self.max[name] = v

    def __call__(self, k, y, refs, before, after, u, diags) -> None:
        for c, (des, st, st_new, ref, d) in enumerate(zip(self.scenario.designs, before, after, refs, diags)):
            p = f"c{c}_"
            self._see(p + "y", y[c])
            for j, rj in enumerate(ref):
                self._see(f"{p}r{j}", rj)
            for j in range(len(st.ehat)):
                self._see(f"{p}ehat{j}", st.ehat[j])
                self._see(f"{p}ehat{j}", st_new.ehat[j])
                self._see(f"{p}xhat{j}", st.ehat[j] + ref[j])
            self._see(p + "e1", d.e1)
            self._see(p + "et1", d.etilde1)
            self._see(p + "s", d.s)
            q = float(st.ehat @ des.PcLo)
            self._see(p + "q", q)
            self._see(p + "qx", q * d.etilde1)
            self._see(p + "cross", d.cross)
            self._see(p + "brace", d.brace)
            self._see(p + "us", d.u_s)
            self._see(p + "num", d.numerator)


def profile(scenario, progress: bool = False) -> dict[str, float]:
    """Max |value| of each signal over the config's scenario (float reference)."""
    from .simulate import run
    prof = Profile(scenario)
    result = run(scenario, progress=progress, on_step=prof, label="profile")
    if result.diverged:
        raise ConfigError("", f"the profiling run diverged: {result.diverged}", scenario.config.source)
    return prof.max


# ---------------------------------------------------------------------------
# The plan
# ---------------------------------------------------------------------------

@dataclass
class FLSPlan:
    """Constants and formats of one IT3FLS in C."""
    name: str                     # C identifier stem, e.g. "c0_a"
    label: str
    n_inputs: int
    n_sets: list[int]
    n_rules: int
    n_levels: int
    strides: list[int]
    rule_offsets: list[int]       # sparse: sum_i b_i stride_i of the 2^n firing rules (b_0 most significant)
    set_offset: list[int]         # index of input i's first set in the flat set tables
    centers: list[float]          # flat, per set
    inv_wu: list[float]
    inv_wl: list[float]
    alpha: list[float]            # Xu = alpha U + beta L, Xl = beta U + alpha L, per level
    beta: list[float]             # Xu = U - beta (U - L), Xl = L + beta (U - L)
    weight: list[float]           # type reduction weight of each level (sum 1)
    inputs: list[dict]            # {"expr": C expr, "frac": f, "inv_scale": 1/scale, "label"}
    theta: "AccPlan"
    theta0: float
    iw_frac: int                  # format of the inverse widths (int32)
    t_frac: int                   # format of |x - c| / w, a multiple of 8
    n_b: int                      # the firing products are formed over inputs 0..n-n_b-1 and n-n_b..n-1
    level_headroom: int           # each level's contribution to zeta (Q0.32) is shifted right by this
    zeta_error: float             # bound on sum over the firing rules of |zeta_C - zeta| (fls_zeta_error)
    out: Signal                   # â or b̂ (before the b_min floor)
    max_active: int
    update_gain: Signal | None = None   # ts gamma s (a) or ts gamma s u (b), format Q(theta + update_shift)
    update_shift: int = 0               # the increment g zeta has 16 + update_shift more fractional bits than theta
    store_zeta: bool = False            # b: keep zeta of the firing rules for the update after u

    @property
    def fused_update(self) -> bool:
        """The update (36) runs inside the evaluation (the a FLS), not after u is known."""
        return self.update_gain is not None and not self.store_zeta


@dataclass
class AccPlan:
    """A bounded adaptive quantity held in a 48-bit accumulator (or a float)."""
    name: str
    count: int
    frac: int                     # of the int32 high word; the low word adds EXT_BITS
    low: float
    high: float

    @property
    def low_ext(self) -> int:
        return int(math.ceil(self.low * 2.0 ** (self.frac + EXT_BITS)))

    @property
    def high_ext(self) -> int:
        return int(math.floor(self.high * 2.0 ** (self.frac + EXT_BITS)))


@dataclass
class ChannelPlan:
    index: int
    name: str
    n: int
    ref_offset: int
    signals: dict[str, Signal]
    pre_ops: list[dict]           # e1, e~1, x̂, u⁻ of every channel come first
    ops: list[dict]
    fls: list[FLSPlan]
    accs: dict[str, AccPlan]
    ehat_frac: list[int]
    u_frac: int


@dataclass
class Plan:
    prefix: str
    numeric: str                  # "fixed" or "float"
    ts: float
    headroom: float
    channels: list[ChannelPlan]
    profiled: dict[str, float]
    fls_eval: str = "sparse"
    tanh_table: list[float] = field(default_factory=list)

    @property
    def n_ref(self) -> int:
        return sum(ch.n + 1 for ch in self.channels)

    def report(self) -> list[dict]:
        rows = []
        for ch in self.channels:
            rows += [sig.report_row() for sig in ch.signals.values()]
        return rows


class _ChannelBuilder:
    """Builds the signals and ops of one channel, mirroring Controller.step."""

    def __init__(self, plan: Plan, scenario, c: int, ref_offset: int, profiled: dict[str, float]):
        self.plan = plan
        self.scenario = scenario
        self.c = c
        self.cfg = scenario.config.channels[c]
        self.des = scenario.designs[c]
        self.ref_offset = ref_offset
        self.profiled = profiled
        self.signals: dict[str, Signal] = {}
        self.ops: list[dict] = []
        self.key = self.cfg.key

    # -- signals ----------------------------------------------------------
    def sig(self, name: str, c_name: str | None = None, declared: float | None = None,
            unit: bool = False, floor: float = 1e-6) -> Signal:
        full = f"c{self.c}_{name}"
        prof = self.profiled.get(full)
        if unit:
            rng, frac, origin = 1.0, UNIT_FRAC, "unit"
        elif declared is not None:
            rng, origin = declared, "declared"
            frac = frac_bits(rng, f"{self.key}: signal {name}")
        else:
            if prof is None:
                raise ConfigError(self.key, f"signal {name} was not profiled")
            rng, origin = max(prof, floor) * self.plan.headroom, "profiled"
            frac = frac_bits(rng, f"{self.key}: signal {name} (profiled {prof:.4g}, headroom {self.plan.headroom:g})")
        s = Signal(full, c_name or f"v_c{self.c}_{name}", rng, frac, origin, prof)
        self.signals[name] = s
        return s

    def op(self, kind: str, out: Signal | None, **kw) -> None:
        self.ops.append({"kind": kind, "out": out, **kw})

    def lincomb(self, out: Signal, terms: list[tuple[float, Signal]], comment: str,
                clamp: tuple[float, float] | None = None) -> None:
        """out = sum(coef * signal) in one int64 accumulator, saturated into out
        (or clamped to ``clamp``, by design and not counted).

        A term c x with |c| not a power of two is the high word of the 64-bit
        product of x and c with 30-31 significant bits, floor(k x 2^-32), so
        its format is frac(x) + frac(k) - 32; the accumulator takes the
        coarsest of these and out's (and at most the format in which the sum
        of the terms' bounds fits 62 bits). A term +-2^m x is x shifted into
        it (rounded if finer); a sum of such terms only is exact in the finest
        of their formats.
        """
        terms = [(c, s) for c, s in terms if c != 0.0]
        bound = sum(abs(c) * s.range for c, s in terms) or 1.0
        acc_frac = min(61 - (math.floor(math.log2(bound)) + 1), out.frac + 24)
        # per term: the format of x 2^-m for a term +-2^m x, None for a product term
        shifted = [None if power_of_two(c) is None else s.frac - power_of_two(c) for c, s in terms]
        products = [s.frac + const_bits(c) - 32 for (c, s), f in zip(terms, shifted) if f is None]
        acc_frac = min(acc_frac, min(products) if products else max(shifted), out.frac)
        rendered = []
        for (coef, s), f in zip(terms, shifted):
            if f is not None:
                rendered.append({"shifted": True, "sign": 1 if coef > 0 else -1, "x": s.c_name,
                                 "shift": f - acc_frac, "real": coef})
            else:
                rendered.append({"shifted": False, "k": max(-(2 ** 31 - 1), q_literal(coef, acc_frac + 32 - s.frac)), "x": s.c_name,
                                 "real": coef})
        # a product term is floored (below 1 LSB of the accumulator) with k rounded (1/4 LSB at
        # |x| = 2^31), a +-x term finer than the accumulator is rounded (1/2 LSB), then out is rounded
        lsb = 2.0 ** -acc_frac
        out.error = (sum(abs(c) * s.error for c, s in terms) + 1.25 * len(products) * lsb
                     + sum(0.5 * lsb for f in shifted if f is not None and f > acc_frac) + 0.5 * out.lsb)
        self.op("lincomb", out, terms=rendered, acc_frac=acc_frac, shift=acc_frac - out.frac,
                clamp=clamp, comment=comment)

    def mul(self, out: Signal, a: Signal, b: Signal, comment: str, negate: bool = False) -> None:
        out.error = a.range * b.error + b.range * a.error + 0.5 * out.lsb
        self.op("mul", out, a=a.c_name, b=b.c_name, shift=a.frac + b.frac - out.frac, negate=negate,
                comment=comment)

    # -- the step ---------------------------------------------------------
    def build(self) -> ChannelPlan:
        cfg, des, c = self.cfg, self.des, self.c
        n = cfg.order
        ad = cfg.adaptation
        comp = cfg.compensator
        # inputs keep a range of at least 1 (a reference that is 0 in the scenario may not be on a robot)
        y = self.sig("y", f"in->y[{c}]", floor=1.0)
        refs = [self.sig(f"r{j}", f"in->ref[{self.ref_offset + j}]", floor=1.0) for j in range(n + 1)]
        ehat = [self.sig(f"ehat{j}", f"s->c{c}_ehat[{j}]") for j in range(n)]
        u_lo, u_hi = cfg.u_range
        u_max = max(abs(u_lo), abs(u_hi))
        u_prev = self.sig("uprev", declared=u_max)
        self.op("load", u_prev, x=f"s->u[{c}]", comment="control of the previous period (u⁻)")
        e1 = self.sig("e1")
        self.lincomb(e1, [(1.0, y), (-1.0, refs[0])], "e1 = y - r (2)")
        et1 = self.sig("et1")
        self.lincomb(et1, [(1.0, e1), (-1.0, ehat[0])], "e~1 = e1 - ê1, measurable output error (27)")
        xhat = []
        for j in range(n):
            xj = self.sig(f"xhat{j}")
            self.lincomb(xj, [(1.0, ehat[j]), (1.0, refs[j])], f"x̂{j + 1} = ê{j + 1} + r^({j}) (2)")
            xhat.append(xj)
        self.xhat = xhat
        # every channel's x̂ and u⁻ exist before any FLS runs (cross-channel inputs)
        self.pre_ops, self.ops = self.ops, []

        # IT3FLS approximations (18)
        approx_a = self.scenario.controller.fls_a[c]
        approx_b = self.scenario.controller.fls_b[c]
        s_sig = self.sig("s")
        fls_a = self._fls(approx_a, "a")
        fls_b = self._fls(approx_b, "b") if approx_b else None

        # surrogate s = kappa e~1
        self.lincomb(s_sig, [(des.surrogate_gain, et1)], f"s = {des.surrogate_gain:.6g} e~1, surrogate of e~^T Po Pi")
        # a-FLS: evaluation fused with the theta_a update of (36), gain ts gamma_a s
        gsa = None
        if ad.gamma_theta_a > 0:
            gsa = self.sig("gsa", declared=self.plan.ts * ad.gamma_theta_a * s_sig.range)
            fls_a.update_shift = increment_format(gsa, fls_a.theta.frac)
            self.lincomb(gsa, [(self.plan.ts * ad.gamma_theta_a, s_sig)], "ts gamma_theta_a s (36)")
            fls_a.update_gain = gsa
        self.op("fls", fls_a.out, fls=fls_a, comment=f"â = theta_a . zeta_a (18), theta_a update (36)")
        if fls_b is not None:
            fls_b.store_zeta = ad.gamma_theta_b > 0      # kept for its update once u is known
            self.op("fls", fls_b.out, fls=fls_b, comment="b̂ = theta_b . zeta_b (18)")
            b_hat = self.sig("bhat", declared=fls_b.theta.high)
            self.op("clamp", b_hat, x=fls_b.out.c_name, x_frac=fls_b.out.frac, lo=cfg.b_min, hi=fls_b.theta.high,
                    comment="b̂ >= b_min (errata (24))")
        # compensator (56)
        accs = {}
        for name, initial, high in (("Ja", ad.Ja0, ad.J_max), ("Jb", ad.Jb0, ad.J_max),
                                    ("delta", ad.delta0, ad.delta_max)):
            accs[name] = AccPlan(f"c{c}_{name}", 1, accumulator_frac(high, f"{self.key}.adaptation.{name}"), 0.0, high)
        J = {name: Signal(f"c{c}_{name}", f"s->c{c}_{name}_hi[0]", acc.high, acc.frac, "declared")
             for name, acc in accs.items()}
        brace_terms = [(1.0, J["Ja"]), (1.0, J["delta"]), (cfg.epsilon, u_prev)]
        uses_jb = fls_b is not None and (ad.gamma_Jb > 0 or ad.Jb0 > 0)
        if uses_jb:
            u_abs_prev = self.sig("uabs_prev", declared=u_max)
            self.op("abs", u_abs_prev, x=u_prev.c_name, comment="|u⁻|")
            jbu = self.sig("jbu", declared=ad.J_max * u_max)
            self.mul(jbu, J["Jb"], u_abs_prev, "Ĵb |u⁻|")
            brace_terms.append((1.0, jbu))
        if comp.cross_term:
            q = self.sig("q")
            self.lincomb(q, [(float(v), e) for v, e in zip(des.PcLo, ehat)], "ê^T Pc Lo")
            qx = self.sig("qx")
            self.mul(qx, q, et1, "ê^T Pc Lo e~1")
            sabs = self.sig("sabs", declared=s_sig.range)
            self.op("abs", sabs, x=s_sig.c_name, comment="|s|")
            sden = self.sig("sden", declared=s_sig.range + comp.epsilon)
            self.op("add_const", sden, x=sabs.c_name, x_frac=sabs.frac, value=comp.epsilon,
                    comment=f"|s| + {comp.epsilon:g}")
            rse = self.sig("rse", declared=1.0 / comp.epsilon)
            self.op("recip", rse, x=sden.c_name, x_frac=sden.frac, comment="1 / (|s| + eps_c)")
            rse.error = rse.range * RECIP_REL_ERROR + 0.5 * rse.lsb
            cross = self.sig("cross")
            self.mul(cross, qx, rse, "ê^T Pc Lo e~1 / (|s| + eps_c) (56)")
            brace_terms.append((1.0, cross))
        brace = self.sig("brace")
        self.lincomb(brace, brace_terms, "{Ĵa + Ĵb|u⁻| + δ̂ + eps u⁻ + cross} (56)")
        targ = self.sig("targ", declared=TANH_MAX)
        assert targ.frac == 31 - int(TANH_MAX).bit_length()   # the format the C tanh takes
        self.lincomb(targ, [(1.0 / comp.width, s_sig)], f"s / width, width = {comp.width:g}")
        th = self.sig("tanh", unit=True)
        self.op("tanh", th, x=targ.c_name, x_frac=targ.frac, comment="tanh(s / width) (56)")
        th.error = TANH_ERROR_BOUND
        us = self.sig("us")
        self.mul(us, th, brace, "u_s = -tanh(s / w) {..} (56)", negate=True)
        # control law (23)
        num = self.sig("num")
        terms = [(-1.0, fls_a.out), (1.0, refs[n]), (1.0, us)]
        terms += [(-float(k), e) for k, e in zip(des.Kc, ehat)]
        self.lincomb(num, terms, "-â + r^(n) - Kc^T ê + u_s (23)")
        u = self.sig("u", declared=u_max)
        if fls_b is None:
            self.lincomb(u, [(1.0 / (cfg.b + cfg.epsilon), num)],
                         f"u = (..) / (b + eps), b = {cfg.b:g} known, control limits (23)", clamp=(u_lo, u_hi))
        else:
            bden = self.sig("bden", declared=fls_b.theta.high + cfg.epsilon)
            self.op("add_const", bden, x=b_hat.c_name, x_frac=b_hat.frac, value=cfg.epsilon, comment="b̂ + eps")
            invb = self.sig("invb", declared=1.0 / (cfg.b_min + cfg.epsilon))
            self.op("recip", invb, x=bden.c_name, x_frac=bden.frac, comment="1 / (b̂ + eps)")
            self.op("mul_clamp", u, a=num.c_name, b=invb.c_name, shift=num.frac + invb.frac - u.frac,
                    lo=u_lo, hi=u_hi, comment="u = (..) / (b̂ + eps), control limits (23)")
        # adaptive laws (36), (38): the theta_b update needs u
        if fls_b is not None and ad.gamma_theta_b > 0:
            gsb = self.sig("gsb", declared=self.plan.ts * ad.gamma_theta_b * s_sig.range * u_max)
            gs = self.sig("gs_b", declared=self.plan.ts * ad.gamma_theta_b * s_sig.range)
            self.lincomb(gs, [(self.plan.ts * ad.gamma_theta_b, s_sig)], "ts gamma_theta_b s")
            fls_b.update_shift = increment_format(gsb, fls_b.theta.frac)
            self.mul(gsb, gs, u, "ts gamma_theta_b s u (36)")
            fls_b.update_gain = gsb
            self.op("fls_update", None, fls=fls_b, comment="theta_b += ts gamma_b s zeta_b u (36)")
        sabs_all = self.signals.get("sabs")
        if sabs_all is None:
            sabs_all = self.sig("sabs", declared=s_sig.range)
            self.op("abs", sabs_all, x=s_sig.c_name, comment="|s|")
        uabs = None
        if uses_jb and ad.gamma_Jb > 0:
            uabs = self.sig("uabs", declared=u_max)
            self.op("abs", uabs, x=u.c_name, comment="|u|")
        increments = {}               # (gain, accumulator format) -> ts gamma |s|: Ja and delta share it when equal
        for name, rate, extra in (("Ja", ad.gamma_Ja, None), ("Jb", ad.gamma_Jb, uabs),
                                  ("delta", ad.gamma_delta, None)):
            if rate <= 0 or (name == "Jb" and not uses_jb):
                continue
            gain = self.plan.ts * rate
            key = (gain, accs[name].frac)
            if extra is None and key in increments:
                inc = increments[key]
            else:
                inc = self.sig(f"d{name}", declared=gain * s_sig.range * (extra.range if extra else 1.0))
                # at most the low word's resolution (one rounding), an increment below 2^30 LSB of the high word
                inc.frac = max(min(inc.frac, accs[name].frac + EXT_BITS), accs[name].frac + 1)
                if extra is None:
                    increments[key] = inc
                    self.lincomb(inc, [(gain, sabs_all)], f"ts gamma_{name} |s| (38)")
                else:
                    g = self.sig(f"g{name}", declared=gain * s_sig.range)
                    self.lincomb(g, [(gain, sabs_all)], f"ts gamma_{name} |s|")
                    self.mul(inc, g, extra, f"ts gamma_{name} |s| |u| (38)")
            self.op("acc_add", None, acc=accs[name], index="0", delta=inc.c_name, delta_frac=inc.frac,
                    comment=f"{name} += ts gamma |s|{' |u|' if extra else ''}, kept in [0, {accs[name].high:g}] (38)")
        # observer (27), exact ZOH: ê <- Ad ê + Bd e1
        new_ehat = []
        for j in range(n):
            nj = Signal(f"c{c}_ehat{j}_next", f"v_c{c}_ehat{j}_next", ehat[j].range, ehat[j].frac, ehat[j].origin,
                        ehat[j].profiled)
            # increment form ê + ((Ad - I) ê + Bd e1): the small terms are summed first
            terms = [(float(des.Ad[j, k]) - (1.0 if j == k else 0.0), ehat[k]) for k in range(n)]
            terms += [(float(des.Bd[j]), e1), (1.0, ehat[j])]
            self.lincomb(nj, terms, f"ê{j + 1} <- Ad ê + Bd e1 (27), exact zero-order hold")
            new_ehat.append(nj)
        self.op("store", None, pairs=[(f"s->c{c}_ehat[{j}]", nj.c_name) for j, nj in enumerate(new_ehat)],
                comment="observer state")
        self.op("store", None, pairs=[(f"out->u[{c}]", u.c_name)], comment="control output")
        accs["theta_a"] = fls_a.theta
        if fls_b is not None:
            accs["theta_b"] = fls_b.theta
        flss = [fls_a] + ([fls_b] if fls_b else [])
        self.op("store", None, pairs=[(f"s->u[{c}]", u.c_name)], comment="u⁻ of the next period")
        return ChannelPlan(c, cfg.name, n, self.ref_offset, self.signals, self.pre_ops, self.ops, flss, accs,
                           [e.frac for e in ehat], u.frac)

    def _fls(self, approx: Approximator, function: str) -> FLSPlan:
        f = approx.fls
        check_two_adjacent(f, approx.cfg.key)
        name = f"c{self.c}_{function}"
        inputs = []
        for inp in approx.inputs:
            if inp.source == "state":
                if inp.channel == self.c:
                    src = self.xhat[inp.state]
                    expr, frac = src.c_name, src.frac
                else:
                    expr, frac = None, None   # filled by the plan
            else:
                expr, frac = f"v_c{inp.channel}_uprev", None
            inputs.append({"expr": expr, "frac": frac, "inv_scale": 1.0 / inp.scale, "label": inp.label,
                           "source": inp.source, "channel": inp.channel, "state": inp.state})
        lo, hi = approx.theta_low, approx.theta_high
        theta_frac = accumulator_frac(max(abs(lo), abs(hi)), f"{approx.cfg.key}.theta_range")
        theta = AccPlan(f"{name}_theta", f.n_params, theta_frac, lo, hi)
        levels = np.asarray(f.levels, dtype=float)
        alpha = list((2.0 - levels) / 2.0)
        beta = list(levels / 2.0)
        inv_w = [1.0 / w for ws in f.upper_width for w in ws] + [1.0 / w for ws in f.lower_width for w in ws]
        # |x - c| / w is Q(t_frac), t_frac a multiple of 8: 1 - t in Q0.32 is then a byte shift
        t_frac = min(24, (frac_bits(max(inv_w), f"{approx.cfg.key}: inverse widths") - 2) // 8 * 8)
        if t_frac < 8:
            raise ConfigError(approx.cfg.key, "a membership width below 2^-22 is not supported")
        out = self.sig(f"{function}hat_raw", declared=max(abs(lo), abs(hi)))
        out.frac = theta_frac
        zeta_error = fls_zeta_error(f, t_frac)
        # (18) with |zeta_C - zeta| summed below zeta_error and each theta zeta rounded to 1/2 LSB
        out.error = max(abs(lo), abs(hi)) * zeta_error + 2 ** f.n_inputs * out.lsb
        offsets = list(np.concatenate(([0], np.cumsum(f.n_sets)[:-1])).astype(int))
        strides = [int(np.prod(f.n_sets[i + 1:])) for i in range(f.n_inputs)]
        return FLSPlan(
            name=name, label=f"{function}[{self.cfg.name}]", n_inputs=f.n_inputs, n_sets=list(f.n_sets),
            n_rules=f.n_rules, n_levels=len(levels), strides=strides,
            rule_offsets=[sum(strides[i] for i in range(f.n_inputs) if (k >> (f.n_inputs - 1 - i)) & 1)
                          for k in range(2 ** f.n_inputs)],
            set_offset=[int(o) for o in offsets],
            centers=[float(v) for c in f.centers for v in c],
            inv_wu=[1.0 / float(w) for ws in f.upper_width for w in ws],
            inv_wl=[1.0 / float(w) for ws in f.lower_width for w in ws],
            alpha=alpha, beta=beta, weight=[float(w) for w in f.weights], inputs=inputs, theta=theta,
            theta0=approx.cfg.theta0, iw_frac=t_frac + 2, t_frac=t_frac, n_b=f.n_inputs // 2,
            level_headroom=8, zeta_error=zeta_error, out=out,
            max_active=f.n_rules if self.plan.fls_eval == "dense" else 2 ** f.n_inputs)


def fls_zeta_error(fls, t_frac: int) -> float:
    """Bound on sum_k |zeta_k(C) - zeta_k| over the firing rules of one evaluation.

    First-order worst case over every rounding of the 16-bit evaluation
    (docs/fixed-point.md, "Precision of the FLS"), eps = 2^-17 (half an LSB
    of Q0.16): the memberships (scaled by 2^k_i, k_i <= k_max) and the cuts,
    the firing products, r fb, the 16-bit weights / D(s), the rounding of
    zeta itself. The sums of the cuts are at least s_min = (1 - beta_max) / 2
    (the larger upper MF of an input is at least 1/2 after scaling).
    """
    eps = 2.0 ** -(MF_BITS + 1)
    n, nb = fls.n_inputs, fls.n_inputs // 2
    na = n - nb
    q_levels = len(fls.levels)
    beta_max = float(np.max(fls.levels)) / 2.0
    w_max = float(np.max(fls.weights))
    s_min = (1.0 - beta_max) / 2.0
    k_max = max(math.ceil(math.log2(0.5 / u)) if u < 0.5 else 0 for u in min_upper_membership(fls))
    d_mf = eps + 2.0 ** (k_max + 1 - t_frac)                   # U, L: rounding, 2 LSB of |x - c| / w
    d_cut = 2 * d_mf + eps                                     # Xu = U - t, Xl = L + t, t rounded
    z_cut = 8 * n * d_cut / s_min                              # through the firings and D(s)
    # a product of d cuts rounded: it and D(s) change for the rules it is in, each by <= eps / s_min^d
    z_kron = 2 * 2 * sum(2 ** d * 2 * eps / s_min ** d for m in (na, nb) for d in range(2, m + 1))
    z_rb = q_levels * 2 * 2 ** nb * 2 * eps * w_max / s_min ** nb   # r fb rounded
    z_r = 4 * eps * q_levels * w_max / (1.0 - beta_max) ** n   # r rounded to 16 bits, one exponent
    z_zeta = 2 ** (n + 1) * eps                                # zeta rounded to Q0.16
    z_recip = RECIP_REL_ERROR                                  # weight / D(s), relative
    return z_cut + z_kron + z_rb + z_r + z_zeta + z_recip


def min_upper_membership(fls) -> list[float]:
    """Per input, min over x in [-1, 1] of the largest upper MF (where the C scales the MFs most)."""
    out = []
    for c, wu in zip(fls.centers, fls.upper_width):
        c, wu = np.asarray(c, dtype=float), np.asarray(wu, dtype=float)
        pts = [-1.0, 1.0] + list(c) + list(c - wu) + list(c + wu)
        pts += [(c[j] / wu[j] + c[j + 1] / wu[j + 1]) / (1.0 / wu[j] + 1.0 / wu[j + 1]) for j in range(len(c) - 1)]
        pts = np.clip(np.array(pts), -1.0, 1.0)
        upper = np.clip(1.0 - np.abs(pts[:, None] - c[None, :]) / wu[None, :], 0.0, None).max(axis=1)
        out.append(float(upper.min()))
    return out


def increment_format(gain: Signal, theta_frac: int) -> int:
    """Format of the gain g of theta += g zeta: theta's plus x in [1, 16] fractional bits.

    The increment g zeta (zeta in Q0.16) is then a 48-bit product with 16 + x
    more fractional bits than theta, shifted right by x into the accumulator.
    x = 16 resolves g to 2^-16 of theta's LSB; fewer when g's range needs the
    bits, 8 rather than 9 .. 15 (byte shifts are cheap on 8-bit MCUs). x >= 1
    keeps the high-word increment below 2^30 (a g beyond theta's range
    saturates, counted).
    """
    x = max(1, min(16, gain.frac - theta_frac))
    if 8 < x < 16:
        x = 8
    gain.frac = theta_frac + x
    return x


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


def tanh_table() -> list[float]:
    """tanh at k / 16, k = 0 .. 128 (the Hermite interpolation nodes)."""
    n = int(TANH_MAX * TANH_SEGMENTS_PER_UNIT)
    return [math.tanh(k / TANH_SEGMENTS_PER_UNIT) for k in range(n + 1)]


def build_plan(scenario, prefix: str, numeric: str = "fixed", headroom: float = DEFAULT_HEADROOM,
               profiled: dict[str, float] | None = None, fls_eval: str = "sparse",
               progress: bool = False) -> Plan:
    """The numeric plan of a scenario's controller (profiles it unless given the ranges)."""
    cfg = scenario.config
    for ch in cfg.channels:
        if ch.adaptation.bound != "projection":
            raise ConfigError(f"{ch.key}.adaptation.bound", "the C generator supports bound = \"projection\" only",
                              cfg.source)
    if profiled is None:
        profiled = profile(scenario, progress)
    plan = Plan(prefix, numeric, cfg.ts, headroom, [], profiled, fls_eval, tanh_table())
    offset = 0
    try:
        for c in range(len(cfg.channels)):
            builder = _ChannelBuilder(plan, scenario, c, offset, profiled)
            plan.channels.append(builder.build())
            offset += cfg.channels[c].order + 1
    except ConfigError as err:
        raise ConfigError(err.key, err.message, cfg.source) from None
    _resolve_cross_channel_inputs(plan)
    return plan


def _resolve_cross_channel_inputs(plan: Plan) -> None:
    """FLS inputs from other channels: their x̂ (computed first) or previous control."""
    for ch in plan.channels:
        for fls in ch.fls:
            for inp in fls.inputs:
                if inp["frac"] is not None:
                    continue
                other = plan.channels[inp["channel"]]
                if inp["source"] == "state":
                    sig = other.signals[f"xhat{inp['state']}"]
                    inp["expr"], inp["frac"] = sig.c_name, sig.frac
                else:
                    inp["frac"] = other.u_frac
