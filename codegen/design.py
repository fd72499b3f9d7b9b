"""Gain design: Kc, Lo from poles, Pc, Po from (34), and the discretisation at ts.

Companion form (4): Xi is the n x n shift matrix, Pi = e_n, Psi = e_1.
``Kc = [k_c1 .. k_cn]`` multiplies ``e_1 .. e_n``, so the closed loop
``Xi_c = Xi - Pi Kc^T`` has the characteristic polynomial
``s^n + k_cn s^(n-1) + ... + k_c1``; ``Lo = [l_o1 .. l_on]`` has ``l_o1`` on
``e_1``, so ``Xi_o = Xi - Lo Psi^T`` has ``s^n + l_o1 s^(n-1) + ... + l_on``
(errata, "Facts checked").

Discretisation (shared with the generated C, see docs/design.md):

* observer (27) with the measurable output error (errata):
  ``ê' = Xi_c ê + Lo (e_1 - ê_1) = A_obs ê + Lo e_1`` with
  ``A_obs = Xi - Pi Kc^T - Lo Psi^T``; the tracking error ``e_1`` is sampled
  and held over the period, so the exact zero-order hold
  ``ê[k+1] = Ad ê[k] + Bd e_1[k]`` applies;
* adaptive laws (36), (38) are nonlinear in the state: explicit Euler at ts
  followed by the bound (projection or leakage), see :mod:`codegen.controller`.

Rates (:func:`adaptation_rates`, docs/design.md "Rates from the design"): a rate
the config leaves at "auto" makes the adaptation loop of the consequents,
``theta' = -gamma zeta.zeta kappa H_1(s) theta`` through the observer-error system (28),
cross over at ``omega_theta = min(omega_o tan(PHASE_LAG / n), INTEGRAL_SHARE omega_c)``
(slowest observer and controller poles): ``gamma_theta_a = omega_theta / (H_p(0) max zeta.zeta)``,
``gamma_theta_b`` the same over ``u_limit^2`` (b̂ acts through u); the bound estimates (38)
stay at their initial values.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.linalg

from .config import U_LIMIT, ChannelConfig, Config
from .errors import ConfigError

PHASE_LAG = math.radians(45.0)   # of H_1 = 1 / (observer polynomial) at the adaptation crossover
INTEGRAL_SHARE = 0.25         # adaptation crossover at most this share of the slowest controller pole
DEAD_ZONE_STDS = 2.0          # dead zone on e~_1 in standard deviations of the output's measurement noise


def companion(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Xi, Pi, Psi of (4)."""
    xi = np.eye(n, k=1)
    pi = np.zeros(n)
    pi[-1] = 1.0
    psi = np.zeros(n)
    psi[0] = 1.0
    return xi, pi, psi


def gains_from_poles(poles: list[complex]) -> tuple[np.ndarray, np.ndarray]:
    """(Kc, Lo) placing the roots of both characteristic polynomials at ``poles``."""
    coeffs = np.real_if_close(np.poly(poles))          # [1, c_1, ..., c_n], c_j on s^(n-j)
    coeffs = np.real(coeffs)
    return coeffs[1:][::-1].copy(), coeffs[1:].copy()


def lyapunov(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """P with a^T P + P a = -q, (34)."""
    p = scipy.linalg.solve_continuous_lyapunov(a.T, -q)
    return 0.5 * (p + p.T)


def zoh(a: np.ndarray, b: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of x' = a x + b u."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = b
    phi = scipy.linalg.expm(m * ts)
    return phi[:n, :n], phi[:n, n]


def _is_hurwitz(a: np.ndarray) -> bool:
    return bool(np.all(np.linalg.eigvals(a).real < 0))


@dataclass(frozen=True)
class AdaptationRates:
    """The rates of (36), (38) the controller uses (the config's, or the design's for "auto"), and the
    robust law's dead zone on s (0: none, the paper's law)."""
    gamma_theta_a: float
    gamma_theta_b: float
    gamma_Ja: float
    gamma_Jb: float
    gamma_delta: float
    dead_zone_s: float        # |s| below which nothing adapts: kappa times the dead zone on e~_1
    crossover: float          # gamma_theta_a H_p(0) max zeta.zeta, rad/s: theta_a's adaptation bandwidth


@dataclass
class ChannelDesign:
    """Everything the controller of one channel needs, derived from its config."""
    name: str
    n: int
    Kc: np.ndarray
    Lo: np.ndarray
    Qc: np.ndarray
    Qo: np.ndarray
    Pc: np.ndarray
    Po: np.ndarray
    Xi_c: np.ndarray
    Xi_o: np.ndarray
    Ad: np.ndarray          # observer transition over one period
    Bd: np.ndarray          # observer input (e_1) over one period
    surrogate_gain: float   # kappa: s = kappa * e~_1 stands for e~^T Po Pi
    PcLo: np.ndarray        # Pc Lo, for the cross term ê^T Pc Lo e~_1 of (56)
    controller_poles: list[complex]   # of Xi_c: the config's, or polynomial_roots of Kc
    observer_poles: list[complex]     # of Xi_o: the config's, or polynomial_roots of Lo
    Hp0: float                        # H_p(0) = Pi^T Po (-Xi_o)^-1 Pi, DC gain from the lumped error to e~^T Po Pi
    rates: AdaptationRates


ROOT_MATCH = 1e-9           # relative coefficient error up to which averaged roots stand for the polynomial


def polynomial_roots(coeffs: np.ndarray) -> list[complex]:
    """The roots of the polynomial ``coeffs`` (highest power first), repeated roots as the repeated values.

    A root of multiplicity m comes out of np.roots as a cluster of spread
    ~eps^(1/m) (1e-4 relative for m = 4): the coarsest clustering whose
    averaged roots reproduce the coefficients within ROOT_MATCH (relative to
    the polynomial of the roots' magnitudes) replaces each cluster by its
    mean, which is accurate to ~eps. Sorted by real, then imaginary part.
    """
    coeffs = np.asarray(coeffs, dtype=float)
    roots = np.sort_complex(np.roots(coeffs))
    scale = max(1.0, float(np.max(np.abs(roots), initial=0.0)))
    bound = np.abs(np.poly(-np.abs(roots))) * abs(coeffs[0])
    for tol in (1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-9):
        clusters: list[list[complex]] = []
        for r in roots:
            near = next((c for c in clusters if abs(r - np.mean(c)) <= tol * scale), None)
            if near is None:
                clusters.append([r])
            else:
                near.append(r)
        merged = []
        for c in clusters:
            mean = complex(np.mean(c))
            merged += [complex(mean.real) if abs(mean.imag) <= ROOT_MATCH * scale else mean] * len(c)
        if np.all(np.abs(coeffs[0] * np.poly(merged) - coeffs) <= ROOT_MATCH * bound):
            return sorted(merged, key=lambda v: (v.real, v.imag))
    return [complex(r) for r in roots]


def dc_gains(xi_o: np.ndarray, po: np.ndarray) -> tuple[float, float]:
    """H_p(0) and H_1(0), the DC gains from the lumped error w to e~^T Po Pi and to e~_1.

    Both are outputs of the observer-error system (28), e~' = Xi_o e~ + Pi w,
    H_p(s) = Pi^T Po (sI - Xi_o)^-1 Pi and H_1(s) = Psi^T (sI - Xi_o)^-1 Pi.
    By (34), H_p is strictly positive real, so H_p(0) > 0, and so is H_1(0)
    = 1 / l_on; kappa = H_p(0) / H_1(0) makes kappa * e~_1 equal the paper's
    signal for slowly varying w.
    """
    n = xi_o.shape[0]
    _, pi, psi = companion(n)
    steady = np.linalg.solve(-xi_o, pi)
    return float(pi @ po @ steady), float(psi @ steady)


def peak_zeta_square(fls) -> float:
    """zeta . zeta at the centers of the sets (the largest over that grid), the loop gain of the FLS's
    consequents relative to one bias consequent's (zeta = [1]). At a center one rule fires with its full
    weight; off the centers, where one rule still fires alone but its lower and upper memberships split
    unevenly, zeta . zeta is up to ~15 % more (docs/design.md)."""
    best = 0.0
    for x in itertools.product(*fls.centers):
        _, zl, zu = fls.active_basis(np.asarray(x, dtype=float))
        best = max(best, float(zl @ zl + zu @ zu))
    return best


def adaptation_rates(ch: ChannelConfig, hp0: float, kappa: float, controller_poles: list[complex],
                     observer_poles: list[complex],
                     noise_std: float) -> AdaptationRates:
    """The config's rates, the design's where it says "auto" (module docstring), and the dead zone.

    The dead zone of the robust law on e~_1 is the config's ``dead_zone`` or DEAD_ZONE_STDS standard
    deviations of the output's measurement noise; s = kappa e~_1 carries it as kappa times that.
    """
    ad = ch.adaptation
    omega = min(min(abs(p) for p in observer_poles) * math.tan(PHASE_LAG / ch.order),
                INTEGRAL_SHARE * min(abs(p) for p in controller_poles))
    zeta_a = peak_zeta_square(ch.fls_a.fls)
    theta_a = omega / (hp0 * zeta_a) if ad.gamma_theta_a is None else ad.gamma_theta_a
    theta_b = ad.gamma_theta_b                  # 0 without fls_b (config.py)
    if theta_b is None:                         # theta_b's loop gain has u^2
        u_limit = max(abs(v) for v in ch.u_range)
        if u_limit >= U_LIMIT:
            raise ConfigError(f"{ch.key}.adaptation.gamma_theta_b",
                              "the design's rate of theta_b is over u_limit^2: give the channel's u_limit "
                              "or gamma_theta_b")
        theta_b = omega / (hp0 * peak_zeta_square(ch.fls_b.fls) * u_limit ** 2)
    if ad.law == "paper":
        dead_zone = 0.0
    else:
        dead_zone = DEAD_ZONE_STDS * noise_std if ad.dead_zone is None else ad.dead_zone
    # the bounds (38): "auto" (None) leaves them at their initial values (docs/design.md, "Rates from the design")
    return AdaptationRates(theta_a, theta_b, ad.gamma_Ja or 0.0, ad.gamma_Jb or 0.0, ad.gamma_delta or 0.0,
                           kappa * dead_zone, theta_a * hp0 * zeta_a)


def design_channel(ch: ChannelConfig, ts: float, noise_std: float = 0.0) -> ChannelDesign:
    """Derive gains, Lyapunov matrices, the discrete observer and the adaptation rates of one channel
    (``noise_std``: of its output's measurement noise, which sizes the dead zone)."""
    n = ch.order
    xi, pi, psi = companion(n)
    key_c = "Kc" if ch.Kc is not None else "controller_poles"
    key_o = "Lo" if ch.Lo is not None else "observer_poles"
    with np.errstate(all="ignore"):          # a design beyond double precision is refused by _check_finite
        kc = np.array(ch.Kc) if ch.Kc is not None else gains_from_poles(ch.controller_poles)[0]
        lo = np.array(ch.Lo) if ch.Lo is not None else gains_from_poles(ch.observer_poles)[1]
    _check_finite(ch, key_c, kc)
    _check_finite(ch, key_o, lo)
    xi_c = xi - np.outer(pi, kc)
    xi_o = xi - np.outer(lo, psi)
    if not _is_hurwitz(xi_c):
        raise ConfigError(f"{ch.key}.Kc", f"Xi - Pi Kc^T is not Hurwitz (poles {_fmt(np.linalg.eigvals(xi_c))})")
    if not _is_hurwitz(xi_o):
        raise ConfigError(f"{ch.key}.Lo", f"Xi - Lo Psi^T is not Hurwitz (poles {_fmt(np.linalg.eigvals(xi_o))})")
    qc, qo = np.array(ch.Qc), np.array(ch.Qo)
    for name, q in (("Qc", qc), ("Qo", qo)):
        if not np.allclose(q, q.T) or np.min(np.linalg.eigvalsh(0.5 * (q + q.T))) <= 0:
            raise ConfigError(f"{ch.key}.{name}", "must be symmetric positive definite")
    pc = _solved(ch, key_c, lambda: lyapunov(xi_c, qc))
    po = _solved(ch, key_o, lambda: lyapunov(xi_o, qo))
    ad, bd = _solved(ch, key_o, lambda: zoh(xi_c - np.outer(lo, psi), lo, ts))
    hp0, h10 = _solved(ch, key_o, lambda: dc_gains(xi_o, po))
    kappa = ch.compensator.surrogate_gain or hp0 / h10
    poles_c = ch.controller_poles or polynomial_roots(np.concatenate(([1.0], kc[::-1])))
    poles_o = ch.observer_poles or polynomial_roots(np.concatenate(([1.0], lo)))
    rates = adaptation_rates(ch, hp0, kappa, poles_c, poles_o, noise_std)
    return ChannelDesign(ch.name, n, kc, lo, qc, qo, pc, po, xi_c, xi_o, ad, bd, kappa, pc @ lo,
                         list(poles_c), list(poles_o), hp0, rates)


def _solved(ch: ChannelConfig, key: str, solve: Callable[[], Any]) -> Any:
    """What ``solve`` returns, refused (ConfigError at the channel's ``key``) when it is not finite or the
    solver warns that it is not accurate (poles nearly on the imaginary axis, or far beyond ts)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            result = solve()
        except (np.linalg.LinAlgError, ValueError, ZeroDivisionError, RuntimeWarning):
            result = math.nan
    parts = result if isinstance(result, tuple) else (result,)
    _check_finite(ch, key, np.concatenate([np.ravel(p) for p in parts]))
    return result


def _check_finite(ch: ChannelConfig, key: str, values) -> None:
    """ConfigError at the channel's ``key`` when a quantity of its design is not a finite double."""
    if not np.all(np.isfinite(np.asarray(values, dtype=complex))):
        raise ConfigError(f"{ch.key}.{key}", "the design is beyond double precision (gains, Lyapunov matrices "
                                             "or the discrete observer): poles or gains too far from 0, or too near "
                                             "the imaginary axis")


def _fmt(values: np.ndarray) -> str:
    return ", ".join(f"{v.real:.4g}{v.imag:+.4g}j" if abs(v.imag) > 1e-12 else f"{v.real:.4g}"
                     for v in values)


def design(config: Config) -> list[ChannelDesign]:
    """The gain design of every channel; raises ConfigError naming the key."""
    noise = config.plant.noise if config.plant is not None else None
    return [design_channel(ch, config.ts, noise.std_of(ch.output) if noise else 0.0) for ch in config.channels]
