"""Worst-case error bounds of the fixed-point step, operation by operation.

Each function bounds |C - exact| of one operation's result from its
operands' bounds and the formats the plan chose (docs/fixed-point.md,
"Error bounds" and "Precision of the FLS"). The plan records them per
signal (``it3gen generate --report``); the tests hold the C to them.
"""

from __future__ import annotations

import math

import numpy as np

from .c_runtime import MF_BITS, RECIP_REL_ERROR


def lincomb_error(terms, acc_frac: int, out_lsb: float, n_products: int, n_rounded_shifts: int) -> float:
    """sum coef x into an accumulator of format acc_frac, then rounded into out.

    A product term is floored (below 1 LSB of the accumulator) with its
    constant rounded (1/4 LSB at |x| = 2^31), a +-x term finer than the
    accumulator is rounded (1/2 LSB), then out is rounded (1/2 LSB of out).
    ``terms``: (coef, signal) pairs.
    """
    lsb = 2.0 ** -acc_frac
    return (sum(abs(c) * s.error for c, s in terms) + 1.25 * n_products * lsb
            + 0.5 * lsb * n_rounded_shifts + 0.5 * out_lsb)


def product_error(a, b, out_lsb: float) -> float:
    """a b rounded into out: first order in the operands' errors."""
    return a.range * b.error + b.range * a.error + 0.5 * out_lsb


def reciprocal_error(out_range: float, out_lsb: float) -> float:
    """The runtime's normalised Newton-Raphson reciprocal, rounded into out."""
    return out_range * RECIP_REL_ERROR + 0.5 * out_lsb


def fls_output_error(theta_bound: float, zeta_error: float, n_inputs: int, out_lsb: float) -> float:
    """theta . zeta (18) with sum |zeta_C - zeta| <= zeta_error, each of the
    2^(n+1) products theta zeta rounded to 1/2 LSB."""
    return theta_bound * zeta_error + 2 ** n_inputs * out_lsb


def fls_zeta_error(fls, t_frac: int, levels=None, weights=None, d_shift: int | None = None) -> float:
    """Bound on sum_k |zeta_k(C) - zeta_k| over the firing rules of one evaluation.

    First-order worst case over every rounding of the 16-bit evaluation
    (docs/fixed-point.md, "Precision of the FLS"), eps = 2^-17 (half an LSB
    of Q0.16), at the secondary ``levels`` with ``weights`` the C evaluates
    (default the FLS's own; lower.sparse_levels): the memberships (scaled by 2^k_i, k_i <= k_max) and the cuts,
    the firing products, r fb, the 16-bit weights / D(s), the rounding of
    zeta itself, and with ``d_shift`` (the sparse C) the floor of D(s) = (sum fa)(sum fb) 2^-d_shift. The sums of the cuts are at least s_min = (1 - beta_max) / 2
    (the larger upper MF of an input is at least 1/2 after scaling).
    """
    eps = 2.0 ** -(MF_BITS + 1)
    n, nb = fls.n_inputs, fls.n_inputs // 2
    na = n - nb
    levels = fls.levels if levels is None else levels
    weights = fls.weights if weights is None else weights
    q_levels = len(levels)
    beta_max = float(np.max(levels)) / 2.0
    w_max = float(np.max(weights))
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
    # D(s) of the two sides floored (< 1 unit of 2^(d_shift - 32) each), D(s) >= 2 s_min^n: relative
    z_d = 2.0 ** (d_shift - 32) / s_min ** n if d_shift is not None else 0.0
    return z_cut + z_kron + z_rb + z_r + z_zeta + z_recip + z_d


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
