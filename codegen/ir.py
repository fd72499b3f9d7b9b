"""The numeric plan: the step function as typed operations on signals with fixed-point formats.

:mod:`codegen.lower` builds a :class:`Plan` from a controller; :mod:`codegen.emit`
turns each operation into C; :mod:`codegen.render` lays the plan out in the
templates. Everything here is immutable once built, and every numeric
decision (formats, shifts, table contents, the split of accumulators into
words) is a field, so the C is a function of the plan alone.

A signal ``x`` with format ``frac`` is the int32 ``round(x 2^frac)`` in fixed
mode, a float otherwise; ``Q(31-frac).frac`` in the comments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Mapping, Union

from .c_runtime import EXT_BITS
from .qformat import format_name, q_wide

if TYPE_CHECKING:
    from .ranges import SignalRanges


@dataclass(frozen=True)
class Signal:
    """One value of the step function and its fixed-point format."""
    name: str                 # plan name: c<channel>_<signal>, e.g. c0_e1
    c_name: str               # the C expression naming it (local variable, input or state field)
    range: float              # |value| the format is sized for (headroom included)
    frac: int
    origin: str               # "declared", "unit", or where its max |value| came from (codegen.ranges)
    profiled: float | None = None   # the max |value| it is sized by: profiled, from a log or given
    error: float = 0.0        # worst-case error of the operation producing it

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.frac

    def report_row(self) -> dict:
        return {"signal": self.name, "range": self.range, "profiled": self.profiled, "origin": self.origin,
                "format": format_name(self.frac), "resolution": self.lsb,
                "worst_case_error": max(self.error, 0.5 * self.lsb)}


@dataclass(frozen=True)
class AccPlan:
    """A bounded adaptive quantity: ``count`` 48-bit accumulators (int32 high word, uint16 low word) or
    floats, at ``<P>_<NAME>`` of the state's parameter arrays ``param_hi``, ``param_lo``."""
    name: str                 # e.g. c0_theta_a; the C macro of its first parameter is <P>_C0_THETA_A
    count: int
    frac: int                 # of the int32 high word; the low word adds EXT_BITS
    low: float                # the projection box [low, high] of (36), (38)
    high: float
    initial: float
    comment: str

    @property
    def low_ext(self) -> int:
        """The box's lower end in the accumulator's full format (frac + EXT_BITS), rounded inward."""
        return int(math.ceil(self.low * 2.0 ** (self.frac + EXT_BITS)))

    @property
    def high_ext(self) -> int:
        """The box's upper end in the full format, rounded inward."""
        return int(math.floor(self.high * 2.0 ** (self.frac + EXT_BITS)))

    @property
    def initial_ext(self) -> int:
        """The initial value in the full format (frac + EXT_BITS)."""
        return q_wide(self.initial, self.frac + EXT_BITS)

    @property
    def high_words(self) -> tuple[int, int]:
        """(high word, low word) of high_ext."""
        return divmod(self.high_ext, 2 ** EXT_BITS)

    @property
    def low_words(self) -> tuple[int, int]:
        """(high word, low word) of low_ext."""
        return divmod(self.low_ext, 2 ** EXT_BITS)


# ---------------------------------------------------------------- the IT3FLS


@dataclass(frozen=True)
class FLSInput:
    """One normalised FLS input, signal / scale clamped to [-1, 1] (Section 7), as Q1.30."""
    signal: Signal            # x̂ of a channel, or a channel's previous control
    label: str                # e.g. xhat[link][1]
    inv_scale: float
    k: int                    # 1 / scale with k_frac fractional bits
    k_frac: int
    frac: int                 # pf: format of signal k 2^-32, before it is brought to Q1.30
    wide: bool                # pf outside [8, 30): one int64 product shifted to Q1.30, then clamped


@dataclass(frozen=True)
class FLSPlan:
    """Constants and formats of one IT3FLS in C (the 16-bit evaluation of docs/fixed-point.md)."""
    name: str                 # C identifier stem, e.g. c0_a
    label: str                # e.g. a[link]
    n_inputs: int
    n_sets: tuple[int, ...]
    n_rules: int
    n_levels: int
    strides: tuple[int, ...]
    rule_offsets: tuple[int, ...]   # sparse: sum_i b_i stride_i of the 2^n firing rules (b_0 most significant)
    set_offset: tuple[int, ...]     # index of input i's first set in the flat set tables
    centers: tuple[float, ...]      # flat, per set
    inv_wu: tuple[float, ...]
    inv_wl: tuple[float, ...]
    alpha: tuple[float, ...]        # Xu = alpha U + beta L, Xl = beta U + alpha L, per level
    beta: tuple[float, ...]         # Xu = U - beta (U - L), Xl = L + beta (U - L)
    weight: tuple[float, ...]       # type-reduction weight of each level (sum 1)
    center_q: tuple[int, ...]       # centers, Q1.30
    wu_q: tuple[int, ...]           # upper half-widths, Q1.30 (saturated)
    inv_wu_q: tuple[int, ...]       # 1 / wu, Q(31 - iw_frac).iw_frac
    inv_wl_q: tuple[int, ...]       # 1 / wl
    beta_q: tuple[int, ...]         # s / 2, Q0.16
    beta_steps: tuple[int, ...] | None   # sparse fixed: beta_q[q] - beta_q[q-1] - beta_q[0] in {-1, 0, 1} (lower.beta_steps)
    weight_q: tuple[int, ...]       # weights, Q0.31
    inputs: tuple[FLSInput, ...]
    theta: AccPlan
    iw_frac: int              # format of the inverse widths (int32)
    t_frac: int               # format of |x - c| / w, a multiple of 8
    n_b: int                  # the firing products are formed over inputs 0..n-n_b-1 and n-n_b..n-1
    level_headroom: int       # each level's contribution to zeta (Q0.32) is shifted right by this
    d_shift: int              # sparse: D(s) = (sum fa)(sum fb) 2^-d_shift per side (lower.d_shift)
    zeta_error: float         # bound on sum over the firing rules of |zeta_C - zeta| (bounds.fls_zeta_error)
    out: Signal               # theta . zeta (18): â, or b̂ before its b_min clamp
    max_active: int
    update: str               # "fused": (36) inside the evaluation; "after_u": zeta kept for (36) once u is known; "none"
    update_shift: int         # the increment g zeta has 16 + update_shift more fractional bits than theta
    lends_mf: bool = False    # sparse fixed: keeps the set index of each input for an FLS that reads its memberships
    mf_from: tuple[int, ...] | None = None   # sparse fixed: the inputs of mf_owner whose memberships are this FLS's
    mf_owner: str | None = None
    # sparse fixed memberships, per input i (lower.mf_facts): the tests |x - c_k| < wu_k of the search for
    # the first firing set as (k, x_min, x_max): x_min <= x <= x_max, None where the int32 x always passes;
    # the inverse widths (1/wu, 1/wl) shared by all sets of input i, or None; j >= 1 where 1/wl = 2^j / wu
    # and the low half of 1/wu is 0 (both MFs from the two 16x16 products of d / wu), else 0; mf_runs: the
    # runs [i0, i1) of inputs with the same sets (and shared widths), one loop of the C each
    fire_tests: tuple[tuple[tuple[int, int | None, int | None], ...], ...] = ()
    mf_inv: tuple[tuple[int, int] | None, ...] = ()
    wl_shift: tuple[int, ...] = ()
    mf_runs: tuple[tuple[int, int], ...] = ()

    @property
    def fused_update(self) -> bool:
        return self.update == "fused"

    @property
    def store_zeta(self) -> bool:
        return self.update == "after_u"


# ---------------------------------------------------------------- operations


class _Effect:
    """An operation that forms no signal: it writes state fields or outputs."""
    out = None


@dataclass(frozen=True)
class ProductTerm:
    """coef x in a linear combination: floor(x k 2^-32), k = coef with 30-31 significant bits."""
    signal: Signal
    coef: float
    name: str                 # what the coefficient is, e.g. "-Kc[0]" ("" for +-1)
    k: int


@dataclass(frozen=True)
class ShiftTerm:
    """+-2^m x in a linear combination: x shifted into the accumulator (right shifts round)."""
    signal: Signal
    coef: float
    name: str
    sign: int
    shift: int


Term = Union[ProductTerm, ShiftTerm]


@dataclass(frozen=True)
class LinComb:
    """out = sum(coef x) in one 64-bit accumulator of format acc_frac, rounded once into out
    and saturated (counted), or clamped to ``clamp`` by design (not counted)."""
    out: Signal
    terms: tuple[Term, ...]
    acc_frac: int
    shift: int                # acc_frac - out.frac
    clamp: tuple[float, float] | None
    comment: str


@dataclass(frozen=True)
class Mul:
    """out = (+-) a b, the 64-bit product shifted (rounded) into out, saturated."""
    out: Signal
    a: Signal
    b: Signal
    shift: int
    negate: bool
    comment: str


@dataclass(frozen=True)
class MulClamp:
    """out = (+-) a b clamped to [lo, hi] by design."""
    out: Signal
    a: Signal
    b: Signal
    shift: int
    negate: bool
    lo: float
    hi: float
    comment: str


@dataclass(frozen=True)
class Abs:
    out: Signal
    x: Signal
    comment: str


@dataclass(frozen=True)
class AddConst:
    """out = x + value."""
    out: Signal
    x: Signal
    value: float
    comment: str


@dataclass(frozen=True)
class Clamp:
    """out = x clamped to [lo, hi]."""
    out: Signal
    x: Signal
    lo: float
    hi: float
    comment: str


@dataclass(frozen=True)
class Recip:
    """out = 1 / x, the runtime's reciprocal with 2^shift / x, shift = x.frac + out.frac."""
    out: Signal
    x: Signal
    shift: int
    comment: str


@dataclass(frozen=True)
class Tanh:
    """out = tanh(x), x in the runtime's tanh format."""
    out: Signal
    x: Signal
    comment: str


@dataclass(frozen=True)
class Load:
    """out = a state field."""
    out: Signal
    source: str
    comment: str


@dataclass(frozen=True)
class Store(_Effect):
    """State fields and outputs written from signals."""
    pairs: tuple[tuple[str, Signal], ...]
    comment: str


@dataclass(frozen=True)
class AccAdd(_Effect):
    """acc[index] += delta, kept in the accumulator's box (projection of (38))."""
    acc: AccPlan
    index: int
    delta: Signal
    low_shift: int            # delta has EXT_BITS - low_shift more fractional bits than acc's high word
    comment: str


@dataclass(frozen=True)
class FLSEval:
    """out = theta . zeta (18) of an FLS at its normalised inputs; with a gain, (36) fused in."""
    fls: FLSPlan
    gain: Signal | None       # ts gamma s of the fused update
    comment: str

    @property
    def out(self) -> Signal:
        return self.fls.out


@dataclass(frozen=True)
class FLSUpdate(_Effect):
    """theta += gain zeta (36) on the firing rules, from the zeta kept by the evaluation."""
    fls: FLSPlan
    gain: Signal
    comment: str


Op = Union[LinComb, Mul, MulClamp, Abs, AddConst, Clamp, Recip, Tanh, Load, Store, AccAdd, FLSEval, FLSUpdate]


# ---------------------------------------------------------------- the plan


# The stages of the step a profiler attributes its lines to (a `/* stage: KEY */` comment before each group
# in the C): e1, e~1, x̂; the FLS inputs and calls; theta updates and gains (36); the compensator (56);
# the control law (23); the bound estimates (38); the observer (27).
STAGES = ("errors", "memberships", "theta_zeta_36", "compensator", "control_law", "bounds_38", "observer")


@dataclass(frozen=True)
class ChannelPlan:
    index: int
    name: str
    n: int
    ref_offset: int
    signals: Mapping[str, Signal]   # by short name (e1, u, ...), in the order they were formed
    pre_ops: tuple[Op, ...]         # e1, e~1, x̂, u⁻: every channel's come before any FLS runs
    ops: tuple[Op, ...]
    fls: tuple[FLSPlan, ...]
    accs: Mapping[str, AccPlan]     # Ja, Jb, delta, theta_a[, theta_b]
    ehat_frac: tuple[int, ...]
    u_frac: int
    safe_u: float                   # the control on a fault: 0 within the control limits
    stages: tuple[str, ...] = ()    # the stage (STAGES) of each of ops; pre_ops are "errors"


@dataclass(frozen=True)
class Plan:
    source: str                     # the config file the plan is of
    prefix: str
    numeric: str                    # "fixed", "float" or "double" (the compiled simulation engine's)
    fls_eval: str                   # "sparse" or "dense"
    ts: float
    headroom: float
    channels: tuple[ChannelPlan, ...]
    ranges: SignalRanges            # the measured or given ranges the signals are sized by

    @property
    def fixed(self) -> bool:
        return self.numeric == "fixed"

    @property
    def n_ref(self) -> int:
        return sum(ch.n + 1 for ch in self.channels)

    def report(self) -> list[dict]:
        return [sig.report_row() for ch in self.channels for sig in ch.signals.values()]


def frozen_mapping(items: Mapping) -> Mapping:
    """A read-only copy of a mapping."""
    return MappingProxyType(dict(items))
