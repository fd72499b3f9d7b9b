"""The C runtime of the generated controller: its source and the contract the plan relies on.

``templates/runtime/it3r_fixed.h`` (fixed point) and ``it3r_float.h`` (float
mode) are ordinary C headers, tested on their own (tests/test_runtime.py).
:func:`source` gives the part between their marker comments with the
placeholder prefix ``it3r_`` / ``IT3R_`` renamed, which the renderer pastes
into every ``<prefix>_controller.c``. The constants below state what that C
does (formats it takes, error bounds it keeps); the planner sizes signals by
them and the runtime's tests hold the C to them.
"""

from __future__ import annotations

import math
import re

from . import resources

PLACEHOLDER = "it3r"
EXT_BITS = 16                 # extra fractional bits of the 48-bit accumulators (low word)
UNIT_FRAC = 30                # Q1.30: normalised FLS inputs, FLS centers, tanh's result
MF_BITS = 16                  # FLS memberships, cuts, firings and zeta: Q0.16 words
WEIGHT_FRAC = 31              # type-reduction weights of the levels, Q0.31
TANH_MAX = 8.0                # tanh(x) = sign(x) beyond |x| = 8 (error < 2.3e-7)
TANH_SEGMENTS_PER_UNIT = 16   # table step h = 1/16
TANH_X_FRAC = 31 - int(TANH_MAX).bit_length()   # tanh's argument: Q4.27
TANH_ERROR_BOUND = 5e-7       # Hermite h^4/384 max|f''''| + tail 1 - tanh(8), rounded up
RECIP_REL_ERROR = 2.0 ** -20  # y0 (1 + e + e^2) from a 64-entry seed: e^3 < 4.7e-7, with the roundings

_BEGIN = "/* it3gen: begin runtime */\n"
_END = "/* it3gen: end runtime */\n"


def header_path(numeric: str):
    """The runtime header of a numeric mode ("fixed" or "float")."""
    return resources.templates_dir() / "runtime" / f"{PLACEHOLDER}_{numeric}.h"


def source(numeric: str, prefix: str) -> str:
    """The runtime's C for ``<prefix>_controller.c``: the marked part, renamed to the prefix."""
    text = header_path(numeric).read_text(encoding="utf-8")
    body = text[text.index(_BEGIN) + len(_BEGIN):text.index(_END)]
    body = re.sub(rf"\b{PLACEHOLDER}_", f"{prefix}_", body)
    return re.sub(rf"\b{PLACEHOLDER.upper()}_", f"{prefix.upper()}_", body)


def tanh_table() -> list[float]:
    """tanh at k / 16, k = 0 .. 128: the nodes of the runtime's Hermite interpolation."""
    n = int(TANH_MAX * TANH_SEGMENTS_PER_UNIT)
    return [math.tanh(k / TANH_SEGMENTS_PER_UNIT) for k in range(n + 1)]
