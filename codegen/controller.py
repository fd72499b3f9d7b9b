"""The float reference of the whole controller, as an explicit-state step function.

One call of :meth:`Controller.step` is one control period ``ts`` for every
channel: state in, measurements in, control and new state out. The C port
(``templates/``) mirrors it line for line; docs/design.md gives the reasons
for each decision marked "decision" below.

Per channel, with ``e_1 = y - r`` measured and ``e~_1 = e_1 - ê_1``:

* FLS inputs: ``x̂ = ê + [r .. r^(n-1)]`` of any channel, or another
  channel's control of the previous period (decision: breaks the algebraic
  loop of Example 3), each divided by its scale;
* ``â = theta_a . zeta_a`` (18); ``b̂ = theta_b . zeta_b`` kept at ``|b̂| >= b_min``
  on the side of b's known sign ``sgn`` (errata (24)), or the known ``b``;
* surrogate ``s = kappa e~_1`` for ``e~^T Po Pi`` (decision, errata (36));
* compensator (56): ``u_s = -tanh(s / w) {Ĵa + Ĵb |u⁻| + δ̂ + eps sgn u⁻ +
  ê^T Pc Lo e~_1 / (|s| + eps_c)}``, ``u⁻`` the previous control (decision,
  errata (40));
* control law (23): ``u = (-â + r^(n) - Kc^T ê + u_s) / (b̂ + eps sgn)``, then
  the control limits;
* adaptive laws (36), (38): explicit Euler at ts, then the bound; the robust
  law (the default) takes ``|s|`` in (38) through a dead zone;
* observer (27): ``ê ← Ad ê + Bd e_1`` (exact ZOH, :mod:`codegen.design`).

Two ablations (float reference only, docs/design.md "Ablation"): every FLS
replaced by one adaptive constant (``fls_kind = "bias"``, :class:`ConstantBasis`),
and :class:`LinearController`, the design's ``Kc`` and observer alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .config import ChannelConfig, Config, FLSConfig
from .design import ChannelDesign
from .errors import ConfigError
from .fls import IT3FLS, KINDS

# What --fls selects: an IT3FLS kind, or "bias", every FLS replaced by one adaptive constant.
FLS_VARIANTS = (*KINDS, "bias")
# What --controller selects: the adaptive controller, or the linear one (Kc and the observer alone).
CONTROLLERS = ("adaptive", "linear")


@dataclass
class ChannelState:
    """The controller state of one channel (what the C state struct holds)."""
    ehat: np.ndarray            # ê, estimated tracking error, (27)
    theta_a: np.ndarray         # consequents of â, (20)
    theta_b: np.ndarray | None  # consequents of b̂, None when b is known
    Ja: float                   # Ĵa, bound of the approximation error of a, (38)
    Jb: float                   # Ĵb, bound of the approximation error of b, (38)
    delta: float                # δ̂, bound of the disturbance, (38)
    u: float                    # control applied in the previous period

    def copy(self) -> "ChannelState":
        return replace(self, ehat=self.ehat.copy(), theta_a=self.theta_a.copy(),
                       theta_b=None if self.theta_b is None else self.theta_b.copy())


@dataclass
class ChannelDiagnostics:
    """Intermediate signals of one channel's step (profiled to size fixed-point formats)."""
    e1: float                   # y - r
    etilde1: float              # e1 - ê1
    a_hat: float
    b_hat: float
    s: float                    # surrogate of e~^T Po Pi
    PcLo_ehat: float            # ê^T Pc Lo
    cross_num: float            # ê^T Pc Lo e~_1
    cross: float                # ê^T Pc Lo e~_1 / (|s| + eps_c), 0 without the cross term
    brace: float                # {..} of (56)
    u_s: float                  # compensator (56)
    numerator: float            # -â + r^(n) - Kc^T ê + u_s of (23)
    u_unsat: float              # (23) before the control limits


class ConstantBasis:
    """The bias ablation's stand-in for an IT3FLS: one consequent and ζ = [1] whatever the inputs, so â = θ.

    It has the shape of :class:`IT3FLS` that :meth:`Controller.step` and its update read, which
    take θ·ζ as θ[idx]·zl + θ[n_rules + idx]·zu: ``n_rules = 0`` points both at the one
    consequent, zl = 1 and zu = 0 make θ·ζ = θ and the update (36) θ += gain.
    """
    kind = "bias"
    n_rules = 0
    n_params = 1

    def __init__(self):
        self._basis = (np.zeros(1, dtype=np.intp), np.ones(1), np.zeros(1))

    def active_basis(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._basis


class Approximator:
    """One IT3FLS with its input wiring and consequent bounds.

    ``kind`` other than the config's rebuilds the FLS of that kind from the
    same memberships (validated again: type-1 averages the widths, so its
    coverage may differ); ``"bias"`` puts a :class:`ConstantBasis`, which reads
    no input, in its place, with the same theta0 and theta_range.
    """

    def __init__(self, cfg: FLSConfig, kind: str | None):
        self.cfg = cfg
        self.fls = cfg.fls
        self.inputs = cfg.inputs
        if kind == "bias":
            self.fls, self.inputs = ConstantBasis(), []
        elif kind not in (None, cfg.kind):
            try:
                self.fls = IT3FLS.from_spec(cfg.spec(kind))
            except ConfigError as err:
                raise err.with_prefix(cfg.key) from None
        self.scales = np.array([inp.scale for inp in self.inputs])
        self.theta_low, self.theta_high = cfg.theta_range

    def normalized_inputs(self, xhat: list[np.ndarray], u_prev: np.ndarray) -> np.ndarray:
        """The FLS input vector (Section 7: each input divided by its scale)."""
        raw = [xhat[i.channel][i.state] if i.source == "state" else u_prev[i.channel]
               for i in self.inputs]
        return np.asarray(raw) / self.scales

    def initial_theta(self) -> np.ndarray:
        return np.full(self.fls.n_params, self.cfg.theta0)


def dead_zone(s: float, width: float) -> float:
    """0 for |s| <= width, s moved towards 0 by width beyond: the robust law's |s| in (38)
    (docs/design.md, "Robust adaptive law")."""
    return s - min(max(s, -width), width)


def control_law(ch: ChannelConfig, numerator: float, b_hat: float) -> tuple[float, float]:
    """(23): u = numerator / (b̂ + eps sgn), |b̂| >= b_min so sign(b̂) = sgn, b's known sign; before and
    after the control limits."""
    u_unsat = numerator / (b_hat + ch.b_sign * ch.epsilon)
    return u_unsat, min(max(u_unsat, ch.u_range[0]), ch.u_range[1])


def observe(st: ChannelState, des: ChannelDesign, e1: float, u: float) -> float:
    """Observer (27), exact zero-order hold of e_1 over the period; u kept as next period's u⁻."""
    st.ehat = des.Ad @ st.ehat + des.Bd * e1
    st.u = u
    return u


class Controller:
    """The adaptive IT3FLS observer-based controller of a whole config (``fls_kind``: one of FLS_VARIANTS
    for every FLS, None for the config's)."""

    def __init__(self, config: Config, designs: list[ChannelDesign], fls_kind: str | None = None,
                 freeze_adaptation: bool = False):
        self.config = config
        self.ts = config.ts
        self.channels: list[ChannelConfig] = config.channels
        self.designs = designs
        self.freeze_adaptation = freeze_adaptation
        self.reports_estimates = True
        self.fls_a = [Approximator(ch.fls_a, fls_kind) for ch in self.channels]
        self.fls_b = [Approximator(ch.fls_b, fls_kind) if ch.fls_b else None for ch in self.channels]

    def initial_state(self) -> list[ChannelState]:
        states = []
        for ch, fa, fb in zip(self.channels, self.fls_a, self.fls_b):
            ad = ch.adaptation
            states.append(ChannelState(
                ehat=np.zeros(ch.order), theta_a=fa.initial_theta(),
                theta_b=fb.initial_theta() if fb else None,
                Ja=ad.Ja0, Jb=ad.Jb0, delta=ad.delta0, u=0.0))
        return states

    def step(self, state: list[ChannelState], y: np.ndarray, refs: list[np.ndarray],
             s_override: list[float] | None = None
             ) -> tuple[np.ndarray, list[ChannelState], list[ChannelDiagnostics]]:
        """One period: measurements ``y`` (per channel) and references
        ``refs[c] = [r, r', .., r^(n)]`` in; controls, new state, diagnostics out.

        ``s_override`` replaces the surrogate by a given signal (the paper's
        literal law with the true e~, simulation only).
        """
        ts = self.ts
        u_prev = np.array([st.u for st in state])
        xhat = [st.ehat + r[:-1] for st, r in zip(state, refs)]
        new_state = [st.copy() for st in state]
        u_out = np.zeros(len(state))
        diags = []
        for c, (ch, des, st) in enumerate(zip(self.channels, self.designs, new_state)):
            r = refs[c]
            e1 = y[c] - r[0]
            etilde1 = e1 - st.ehat[0]
            comp = ch.compensator
            sgn = ch.b_sign

            # FLS approximations (18)
            fa = self.fls_a[c]
            idx_a, zl_a, zu_a = fa.fls.active_basis(fa.normalized_inputs(xhat, u_prev))
            m_a = fa.fls.n_rules
            a_hat = float(st.theta_a[idx_a] @ zl_a + st.theta_a[m_a + idx_a] @ zu_a)
            fb = self.fls_b[c]
            if fb is None:
                b_hat = ch.b
            else:
                idx_b, zl_b, zu_b = fb.fls.active_basis(fb.normalized_inputs(xhat, u_prev))
                m_b = fb.fls.n_rules
                b_raw = float(st.theta_b[idx_b] @ zl_b + st.theta_b[m_b + idx_b] @ zu_b)
                b_hat = sgn * max(sgn * b_raw, ch.b_min)

            # Surrogate of e~^T Po Pi (decision: s = kappa e~_1)
            s = des.surrogate_gain * etilde1 if s_override is None else s_override[c]

            # Compensator (56): u_s, with the previous control in place of u
            PcLo_ehat = float(st.ehat @ des.PcLo)
            cross_num = PcLo_ehat * etilde1
            cross = cross_num / (abs(s) + comp.epsilon) if comp.cross_term else 0.0
            brace = st.Ja + st.Jb * abs(st.u) + st.delta + sgn * ch.epsilon * st.u + cross
            u_s = -math.tanh(s / comp.width) * brace

            # Control law (23)
            numerator = -a_hat + r[-1] - float(des.Kc @ st.ehat) + u_s
            u_unsat, u = control_law(ch, numerator, b_hat)

            if not self.freeze_adaptation:
                ad, rates = ch.adaptation, des.rates
                # (36): theta_a' = gamma_a s zeta_a, theta_b' = gamma_b s zeta_b u
                self._adapt_theta(st.theta_a, fa, idx_a, zl_a, zu_a, ts * rates.gamma_theta_a * s, ad)
                if fb is not None:
                    self._adapt_theta(st.theta_b, fb, idx_b, zl_b, zu_b, ts * rates.gamma_theta_b * s * u, ad)
                # (38): bounds of the approximation errors and of the disturbance; the robust law's dead zone
                # on |s| (0 for the paper's law)
                s_abs = dead_zone(abs(s), rates.dead_zone_s)
                st.Ja = self._adapt_bound(st.Ja, ts * rates.gamma_Ja * s_abs, ad.Ja0, ad.J_max, ad)
                st.Jb = self._adapt_bound(st.Jb, ts * rates.gamma_Jb * s_abs * abs(u), ad.Jb0, ad.J_max, ad)
                st.delta = self._adapt_bound(st.delta, ts * rates.gamma_delta * s_abs, ad.delta0,
                                             ad.delta_max, ad)

            u_out[c] = observe(st, des, e1, u)
            diags.append(ChannelDiagnostics(e1, etilde1, a_hat, b_hat, s, PcLo_ehat, cross_num, cross, brace, u_s,
                                            numerator, u_unsat))
        return u_out, new_state, diags

    def _adapt_theta(self, theta: np.ndarray, approx: Approximator, idx: np.ndarray,
                     zl: np.ndarray, zu: np.ndarray, gain: float, ad) -> None:
        """theta += gain * zeta on the firing rules, then the bound (in place)."""
        m = approx.fls.n_rules
        if ad.bound == "leakage":
            theta -= self.ts * ad.leakage * (theta - approx.cfg.theta0)
            theta[idx] += gain * zl
            theta[m + idx] += gain * zu
            return
        lo, hi = approx.theta_low, approx.theta_high
        theta[idx] = np.clip(theta[idx] + gain * zl, lo, hi)
        theta[m + idx] = np.clip(theta[m + idx] + gain * zu, lo, hi)

    def _adapt_bound(self, value: float, increment: float, initial: float, limit: float, ad) -> float:
        """One Euler step of a bound estimate of (38), kept in [0, limit]."""
        if ad.bound == "leakage":
            return value + increment - self.ts * ad.leakage * (value - initial)
        return min(value + increment, limit)


class LinearController(Controller):
    """The linear ablation: the design's Kc and observer, no FLS, no compensator, no adaptation.

    ``u = (r^(n) - Kc^T ê) / (b̂ + eps sgn)`` within the control limits: â = 0, u_s = 0, b̂ the known
    b or fls_b's theta0. Its state is the adaptive controller's, left at its initial values;
    ``s_override`` is ignored (nothing adapts).
    """

    def __init__(self, config: Config, designs: list[ChannelDesign]):
        super().__init__(config, designs, freeze_adaptation=True)
        self.b_hat = [ch.b if ch.fls_b is None else ch.fls_b.theta0 for ch in self.channels]

    def step(self, state: list[ChannelState], y: np.ndarray, refs: list[np.ndarray],
             s_override: list[float] | None = None
             ) -> tuple[np.ndarray, list[ChannelState], list[ChannelDiagnostics]]:
        new_state = [st.copy() for st in state]
        u_out = np.zeros(len(state))
        diags = []
        for c, (ch, des, st, r, b_hat) in enumerate(zip(self.channels, self.designs, new_state, refs, self.b_hat)):
            e1 = y[c] - r[0]
            numerator = r[-1] - float(des.Kc @ st.ehat)
            u_unsat, u = control_law(ch, numerator, b_hat)
            # no FLS, surrogate or compensator: their signals are 0
            diags.append(ChannelDiagnostics(e1, e1 - st.ehat[0], a_hat=0.0, b_hat=b_hat, s=0.0, PcLo_ehat=0.0,
                                            cross_num=0.0, cross=0.0, brace=0.0, u_s=0.0, numerator=numerator,
                                            u_unsat=u_unsat))
            u_out[c] = observe(st, des, e1, u)
        return u_out, new_state, diags
