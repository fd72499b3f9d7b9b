"""Interval type-3 fuzzy logic system (IT3FLS), float reference.

Implements ``shared/spec/it3fls.md`` ("The IT3 fuzzy logic system,
exactly"), the project's fixed reading of Section 3, eqs (6)-(22), of the
paper. The generated fixed-point C and the independent checks compute the
same numbers; this module is the float reference they are held to.

Conventions (all from the spec):

- inputs are normalized and clamped to [-1, 1];
- triangles ``T(x; c, w) = max(0, 1 - |x - c| / w)``, upper MF with ``wu``,
  lower MF with ``wl``, cut at secondary level ``s`` into
  ``[m - (1 - s) h, m + (1 - s) h]``;
- full-grid rule base, rule ``l`` = ``(j_1, ..., j_n)`` in lexicographic
  order with input 0 most significant;
- ``zeta = [zl_0 .. zl_{M-1}, zu_0 .. zu_{M-1}]`` and ``y = theta . zeta``.

Indices in error keys and messages (``centers[1]``, "input 1") are 0-based.
"""

from __future__ import annotations

import itertools
from fractions import Fraction
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from codegen.errors import ConfigError, counted
from codegen.validate import is_real, number

KINDS = ("type1", "type2", "type3")
SPEC_KEYS = ("kind", "centers", "lower_width", "upper_width", "sigma")
DEFAULT_SIGMA = ((0.2, 0.4), (0.6, 0.8))
# Coverage must hold with every upper support shrunk by this fraction of its
# width, so that D(s) > 0 also survives float rounding (a stricter form of the
# spec's rule, by a margin far below any meaningful width).
COVER_MARGIN = Fraction(1, 10**9)

# Distinct active-set patterns remembered by active_basis (cleared when full).
_PATTERN_CACHE_MAX = 4096


# ---------------------------------------------------------------- validation


def _as_list(value: Any) -> list | None:
    """``value`` as a list if it is a list, tuple or numpy array, else None."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    return None


def _parse_centers(value: Any) -> list[list[float]]:
    """``centers``: one non-empty, strictly increasing list per input."""
    rows = _as_list(value)
    if rows is None:
        raise ConfigError("centers", "must be a list with one list of centers per input")
    if not rows:
        raise ConfigError("centers", "needs at least one input")
    centers = []
    for i, row in enumerate(rows):
        key = f"centers[{i}]"
        items = _as_list(row)
        if items is None:
            raise ConfigError(key, f"must be a list of centers (one per set), got {row!r}")
        if not items:
            raise ConfigError(key, "needs at least one fuzzy set")
        cs = [number(c, f"{key}[{j}]") for j, c in enumerate(items)]
        for j in range(1, len(cs)):
            if not cs[j] > cs[j - 1]:
                raise ConfigError(
                    key, f"centers must be strictly increasing, set {j} ({cs[j]!r}) "
                    f"does not exceed set {j - 1} ({cs[j - 1]!r})")
        centers.append(cs)
    return centers


def _parse_widths(value: Any, name: str, n_sets: list[int]) -> list[list[tuple[float, str]]]:
    """A width key: one number, one number per input, or one list per input.

    Returns ``[input][set] -> (width, key path of the value it came from)``.
    """
    if is_real(value):
        w = float(value)
        per_input: list[Any] = [w] * len(n_sets)
        keys = [name] * len(n_sets)
    else:
        per_input = _as_list(value)
        if per_input is None:
            raise ConfigError(name, "must be a number, one number per input, "
                              f"or one list (one number per set) per input, got {value!r}")
        if len(per_input) != len(n_sets):
            raise ConfigError(name, f"has {counted(len(per_input), 'entry', 'entries')}, expected one per input "
                              f"({len(n_sets)})")
        keys = [f"{name}[{i}]" for i in range(len(n_sets))]
    out = []
    for i, (entry, key, p) in enumerate(zip(per_input, keys, n_sets)):
        items = _as_list(entry)
        if items is None:
            pairs = [(number(entry, key), key)] * p
        else:
            if len(items) != p:
                raise ConfigError(key, f"has {counted(len(items), 'entry', 'entries')}, expected one per set ({p})")
            pairs = [(number(w, f"{key}[{j}]"), f"{key}[{j}]") for j, w in enumerate(items)]
        for w, k in pairs:
            if not w > 0:
                raise ConfigError(k, f"widths must be > 0, got {w!r}")
        out.append(pairs)
    return out


def _parse_sigma(value: Any) -> np.ndarray:
    """``sigma``: non-empty list of ``[sl, su]`` with ``0 < sl <= su <= 1``."""
    rows = _as_list(value)
    if rows is None:
        raise ConfigError("sigma", f"must be a list of [sl, su] pairs, got {value!r}")
    if not rows:
        raise ConfigError("sigma", "needs at least one [sl, su] slice")
    slices = []
    for k, row in enumerate(rows):
        key = f"sigma[{k}]"
        pair = _as_list(row)
        if pair is None or len(pair) != 2:
            raise ConfigError(key, f"must be a pair [sl, su], got {row!r}")
        sl, su = (number(v, f"{key}[{m}]") for m, v in enumerate(pair))
        for m, s in enumerate((sl, su)):
            if not 0.0 < s <= 1.0:
                raise ConfigError(f"{key}[{m}]", f"secondary levels must be in (0, 1], got {s!r}")
        if sl > su:
            raise ConfigError(key, f"needs sl <= su, got sl = {sl!r} > su = {su!r}")
        slices.append((sl, su))
    return np.array(slices, dtype=float)


def _first_uncovered(centers: np.ndarray, wu: np.ndarray,
                     shrink: Fraction = Fraction(0)) -> Fraction | None:
    """The smallest x in [-1, 1] outside every open support
    (c - (1 - shrink) wu, c + (1 - shrink) wu); None if [-1, 1] is covered.

    Exact rational arithmetic on the float values. Sweep: every point of
    [-1, cur) is covered; cur is covered iff some support has lo < cur < hi,
    and then [-1, max hi) is covered.
    """
    supports = [(Fraction(c) - (1 - shrink) * Fraction(w), Fraction(c) + (1 - shrink) * Fraction(w))
                for c, w in zip(centers.tolist(), wu.tolist())]
    cur = Fraction(-1)
    while True:
        reach = max((hi for lo, hi in supports if lo < cur), default=cur)
        if reach <= cur:
            return cur
        if reach > 1:
            return None
        cur = reach


# ---------------------------------------------------------------- the FLS


class IT3FLS:
    """An interval type-3 (or type-2 / type-1 special case) FLS, spec exact.

    Build it with :meth:`from_spec`, which validates. Public attributes:

    ``kind`` ("type1" | "type2" | "type3"), ``n_inputs`` (n), ``n_sets``
    (tuple p_i), ``n_rules`` (M = prod p_i), ``n_params`` (2M, the length of
    theta and zeta); ``centers``, ``lower_width``, ``upper_width`` (one
    read-only float array per input, type-1 widths already averaged);
    ``slices`` (K, 2) array of ``(sl_k, su_k)``; ``levels`` and ``weights``
    (Q,) arrays: the secondary levels where firings are evaluated and their
    type-reduction weights, ``zl_l = sum_q weights[q] Fl_l(levels[q]) /
    D(levels[q])`` (``zu`` likewise with Fu); ``spec``, the validated spec
    in one form (a list per input, widths per set as given, before type-1
    averaging, sigma as given or the default), which ``from_spec`` accepts
    again with any ``kind``.

    - type3: ``levels = [sl_0, su_0, sl_1, su_1, ...]``,
      ``weights = levels / S`` with ``S = sum_k (sl_k + su_k)`` (21)-(22).
    - type2: one slice at s = 0 with weight 1 (spec, "type-2"), so
      ``slices = [[0, 0]]``, ``levels = [0]``, ``weights = [1]``; ``sigma``
      is validated if given but not used.
    - type1: every set gets ``wl = wu = (wl + wu) / 2``; the slices of
      ``sigma`` (or the default) are kept and the type-3 formulas applied.
      With coincident MFs, Xu = Xl = T at every level and D(s) does not
      depend on s, so the result is the classical normalized type-1 FLS
      whatever sigma is: ``zl_l = zu_l = w_l / (2 sum w)``.
    """

    def __init__(self, kind: str, centers: list[np.ndarray], lower_width: list[np.ndarray],
                 upper_width: list[np.ndarray], slices: np.ndarray, spec: dict):
        """Store already validated values; use :meth:`from_spec` to validate."""
        self.kind = kind
        self.spec = spec
        self.centers = [_frozen(c) for c in centers]
        self.lower_width = [_frozen(w) for w in lower_width]
        self.upper_width = [_frozen(w) for w in upper_width]
        self.n_inputs = len(self.centers)
        self.n_sets = tuple(len(c) for c in self.centers)
        self.n_rules = int(np.prod(self.n_sets))
        self.n_params = 2 * self.n_rules
        self.slices = _frozen(slices)
        if kind == "type2":
            self.levels = _frozen(np.zeros(1))
            self.weights = _frozen(np.ones(1))
        else:
            self.levels = _frozen(self.slices.ravel())
            self.weights = _frozen(self.levels / self.levels.sum())

        # Flat per-set arrays over all inputs (P = sum p_i sets).
        self._c = np.concatenate(self.centers)
        self._owner = np.repeat(np.arange(self.n_inputs), self.n_sets)
        self._offsets = np.concatenate(([0], np.cumsum(self.n_sets)[:-1])).astype(np.intp)
        # Mixed-radix strides of the rule index, input 0 most significant (14).
        self._strides = np.array([int(np.prod(self.n_sets[i + 1:])) for i in range(self.n_inputs)],
                                 dtype=np.intp)
        self._widths = np.stack((np.concatenate(self.upper_width),
                                 np.concatenate(self.lower_width)))
        # [Xl | Xu] at level s = U (1 -/+ (1 - s)) / 2 + L (1 +/- (1 - s)) / 2.
        t = 1.0 - self.levels
        self._cut = np.array([np.concatenate(((1 - t) / 2, (1 + t) / 2)),
                              np.concatenate(((1 + t) / 2, (1 - t) / 2))])
        self._pattern_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any]) -> "IT3FLS":
        """Validate a spec dict (keys ``kind``, ``centers``, ``lower_width``,
        ``upper_width``, optional ``sigma``) and build the FLS.

        Raises ConfigError naming the offending key for unknown or missing
        keys, wrong shapes or kinds, widths <= 0, lower > upper width,
        sigma levels outside (0, 1] or sl > su, empty or non-increasing
        centers, and upper MFs whose open supports leave a point of [-1, 1]
        uncovered (then D(s) = 0 there) or cover one only within
        ``COVER_MARGIN`` of a width.
        """
        if not isinstance(spec, Mapping):
            raise ConfigError("", f"an FLS spec must be a table/dict, got {type(spec).__name__}")
        for key in spec:
            if key not in SPEC_KEYS:
                raise ConfigError(str(key), f"unknown key (expected one of: {', '.join(SPEC_KEYS)})")
        for key in ("kind", "centers", "lower_width", "upper_width"):
            if key not in spec:
                raise ConfigError(key, "missing required key")
        kind = spec["kind"]
        if kind not in KINDS:
            raise ConfigError("kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")

        centers = _parse_centers(spec["centers"])
        n_sets = [len(c) for c in centers]
        lower = _parse_widths(spec["lower_width"], "lower_width", n_sets)
        upper = _parse_widths(spec["upper_width"], "upper_width", n_sets)
        slices = _parse_sigma(spec.get("sigma", DEFAULT_SIGMA))

        wl_out, wu_out = [], []
        for i, (lows, ups) in enumerate(zip(lower, upper)):
            for j, ((wl, kl), (wu, _)) in enumerate(zip(lows, ups)):
                if wl > wu:
                    raise ConfigError(kl, f"lower width {wl!r} exceeds upper width {wu!r} "
                                      f"(input {i}, set {j}); need 0 < wl <= wu")
            wl = np.array([w for w, _ in lows])
            wu = np.array([w for w, _ in ups])
            if kind == "type1":
                wl = wu = (wl + wu) / 2.0
            wl_out.append(wl)
            wu_out.append(wu)

        c_arrays = [np.array(c, dtype=float) for c in centers]
        for i, (c, wu) in enumerate(zip(c_arrays, wu_out)):
            note = " (type1 uses the mean width (wl + wu) / 2)" if kind == "type1" else ""
            gap = _first_uncovered(c, wu)
            if gap is not None:
                raise ConfigError(
                    f"centers[{i}]",
                    f"input {i}: upper MFs leave x = {float(gap)!r} uncovered; the open supports "
                    f"(c - wu, c + wu) must cover [-1, 1]{note}")
            # Covered, but so narrowly that float rounding could still give D = 0.
            thin = _first_uncovered(c, wu, COVER_MARGIN)
            if thin is not None:
                raise ConfigError(
                    f"centers[{i}]",
                    f"input {i}: upper MFs cover x = {float(thin)!r} only by less than "
                    f"{float(COVER_MARGIN):g} of a width; widen them{note}")

        spec = {"kind": kind, "centers": centers,
                "lower_width": [[w for w, _ in lows] for lows in lower],
                "upper_width": [[w for w, _ in ups] for ups in upper],
                "sigma": slices.tolist()}
        if kind == "type2":
            slices = np.zeros((1, 2))
        return cls(kind, c_arrays, wl_out, wu_out, slices, spec)

    # ------------------------------------------------------------ evaluation

    @cached_property
    def _gather_all(self) -> np.ndarray:
        """Flat set index of input i in rule l, shape (n, M), for the dense
        basis (built on first use: large rule bases may only go sparse)."""
        grid = np.indices(self.n_sets).reshape(self.n_inputs, -1)
        return grid + self._offsets[:, None]

    def _levels_and_norm(self, x: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Memberships at every level and the type-reduction coefficients.

        Returns ``U`` (P,) upper MFs, ``X`` (P, 2, Q) with ``X[:, 0]`` =
        Xl(x|s_q) and ``X[:, 1]`` = Xu(x|s_q), and ``coef`` (Q,) =
        ``weights / D(s_q)``. ValueError for a wrong shape or NaN in ``x``.
        """
        xa = np.asarray(x, dtype=float)
        if xa.shape != (self.n_inputs,):
            raise ValueError(f"x must have shape ({self.n_inputs},), got {xa.shape}")
        xc = np.minimum(np.maximum(xa, -1.0), 1.0)
        d = np.abs(xc[self._owner] - self._c)
        ul = np.maximum(1.0 - d / self._widths, 0.0)        # [U; L], (2, P) triangles (6)-(9)
        # Xl, Xu = m -/+ (1 - s) h with m = (U + L)/2, h = (U - L)/2, written
        # as one linear map of (U, L): shape (P, 2, Q).
        X = (ul.T @ self._cut).reshape(len(d), 2, len(self.levels))
        # D(s) = sum_l (Fu_l + Fl_l) factorises over inputs:
        # sum_l prod_i X_{i,j_i} = prod_i sum_j X_{i,j}  (for Xu and for Xl).
        D = np.add.reduceat(X, self._offsets, axis=0).prod(axis=0).sum(axis=0)
        if not D.item(0) > 0.0:   # D(s) = 0 iff no upper MF fires on some input: level-free
            raise ValueError(f"D(s) is not positive at x = {xa!r} (NaN input?)")
        return ul[0], X, self.weights / D

    @staticmethod
    def _zeta(X: np.ndarray, gather: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """(2, R) array, rows zl and zu, of the rules whose flat set indices
        are the columns of ``gather`` (n, R).

        Only elementwise products and einsum's sequential sum over levels
        (no BLAS), so a rule gets bit-identical values whatever R is: the
        dense and the sparse paths agree exactly.
        """
        firing = np.take(X, gather, axis=0).prod(axis=0)     # product t-norm (10)-(13), (R, 2, Q)
        return np.einsum("raq,q->ar", firing, coef)          # type reduction (21)-(22)

    def basis(self, x: Any) -> np.ndarray:
        """zeta(x) of (19), shape (2M,): ``[zl_0..zl_{M-1}, zu_0..zu_{M-1}]``.

        ``x`` (n,) is clamped to [-1, 1]; NaN raises ValueError.
        """
        _, X, coef = self._levels_and_norm(x)
        return self._zeta(X, self._gather_all, coef).ravel()

    def active_basis(self, x: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sparse zeta: ``(rules, zl, zu)`` with ``rules`` sorted rule indices.

        ``basis(x)[rules] == zl``, ``basis(x)[M + rules] == zu`` exactly, and
        every other entry of ``basis(x)`` is 0. The rules are the cartesian
        product of the sets with U > 0 on each input (at most 2 per input,
        so at most 2^n rules, when no point lies in three open upper
        supports). Only those rules' firings are formed; D(s) comes from
        the per-input sums, to which other sets contribute 0.
        """
        upper, X, coef = self._levels_and_norm(x)
        active = np.flatnonzero(upper > 0.0)
        key = active.tobytes()
        pattern = self._pattern_cache.get(key)
        if pattern is None:
            pattern = self._pattern(active)
            if len(self._pattern_cache) >= _PATTERN_CACHE_MAX:
                self._pattern_cache.clear()
            self._pattern_cache[key] = pattern
        gather, rules = pattern
        z = self._zeta(X, gather, coef)
        return rules, z[0], z[1]

    def _pattern(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gather matrix (n, R) and sorted rule indices (R,) of the rules
        formed by the active flat set indices ``active``."""
        per_input: list[list[int]] = [[] for _ in range(self.n_inputs)]
        owner = self._owner.tolist()
        for f in active.tolist():
            per_input[owner[f]].append(f)
        combos = list(itertools.product(*per_input))
        gather = np.array(combos, dtype=np.intp).reshape(len(combos), self.n_inputs).T
        # Lexicographic product of sorted lists -> increasing rule indices.
        rules = self._strides @ (gather - self._offsets[:, None])
        gather.flags.writeable = False
        rules.flags.writeable = False
        return gather, rules

    def output(self, x: Any, theta: Any) -> float:
        """y = theta . zeta(x) of (18); ``theta`` (2M,) ordered as (20)."""
        th = np.asarray(theta, dtype=float)
        if th.shape != (self.n_params,):
            raise ValueError(f"theta must have shape ({self.n_params},), got {th.shape}")
        rules, zl, zu = self.active_basis(x)
        return float(th[rules] @ zl + th[self.n_rules + rules] @ zu)

    def rule_sets(self, l: int) -> tuple[int, ...]:
        """The set indices ``(j_1, ..., j_n)`` of rule ``l`` (14): lexicographic,
        input 0 most significant, the last input changing fastest."""
        if not 0 <= l < self.n_rules:
            raise IndexError(f"rule index {l} out of range 0..{self.n_rules - 1}")
        out = []
        for p in reversed(self.n_sets):
            l, j = divmod(l, p)
            out.append(j)
        return tuple(reversed(out))


def _frozen(a: Any) -> np.ndarray:
    """A read-only float copy of ``a``."""
    arr = np.array(a, dtype=float)
    arr.flags.writeable = False
    return arr
