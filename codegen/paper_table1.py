"""The paper's Table 1 as printed, and how the runs of ``it3gen table1`` differ from the paper's setup.

Source: ``shared/paper/it3fls-observer-controller.txt``, Table 1 "Example 5:
The comparison of results", lines 486-498 (the figures of Examples 3 and 4,
columns Type-1, Type-2, Type-3), its text at line 480, the gains (61)
(lines 418-419) and (64) (lines 473-474); ``shared/spec/paper-errata.md``
for the readings. The line numbers are those of that file.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import Config
from .design import design

PAPER = "shared/paper/it3fls-observer-controller.txt"
COLUMNS = ("type1", "type2", "type3")       # the order of the printed columns and of every tuple below


@dataclass(frozen=True)
class PaperExample:
    number: int                                            # the paper's example
    figures: dict[tuple, tuple[tuple[str, str, str], int]]   # row key -> (Type-1, Type-2, Type-3) as printed, line
    mfs: tuple[int, int, int]                              # "No. of MFs", line 498
    gains: dict[str, tuple[float, str]]                    # config key -> (the paper's value, where)
    notes: tuple[str, ...]                                 # setup differences of this example


def _rows(outputs: tuple[str, str], inputs: tuple[str, str], columns: list[tuple[str, str, str]]) -> dict:
    """Row keys of the printed rows (lines 490-497: e1, e2, ê11, ê12, ê21, ê22, u1, u2) with the figures."""
    keys = [("e", outputs[0]), ("e", outputs[1]), ("xtilde", outputs[0], 0), ("xtilde", outputs[0], 1),
            ("xtilde", outputs[1], 0), ("xtilde", outputs[1], 1), ("u", inputs[0]), ("u", inputs[1])]
    return {key: (figures, 490 + i) for i, (key, figures) in enumerate(zip(keys, columns))}


EXAMPLES: dict[str, PaperExample] = {      # by the built-in plant model of the example
    "two_link_manipulator": PaperExample(
        number=3,
        figures=_rows(("q1", "q2"), ("tau1", "tau2"), [
            ("8.9794", "6.5043", "4.1074"), ("11.4152", "9.2876", "5.4501"), ("0.6345", "0.0970", "0.0140"),
            ("537.1854", "514.1561", "414.0144"), ("10.2552", "14.1018", "12.2114"), ("96.8741", "53.8202", "34.5704"),
            ("30824", "18573", "18602"), ("905.1204", "977.7816", "980.7014")]),
        mfs=(3, 2, 2),
        gains={"gamma_theta_a": (10, "(61), line 418"), "gamma_theta_b": (10, "(61), lines 418-419"),
               "gamma_Ja": (0.1, "(61), line 418"), "gamma_Jb": (0.1, "(61) γŵb, line 419"),
               "gamma_delta": (0.1, "(61), line 418"), "epsilon": (0.001, "(61), line 419")},
        notes=("plant (57) as the errata reads it: second line H21 q1'' + H22 q2'' + h q1'^2 = τ2, H11 without "
               "the stray φ; (60) has the opposite sign of (57) in its velocity terms, the plant follows (57)",
               "outputs the positions q1, q2 ((59) prints y_i = x_i2, the velocities; errata (59))",
               "the b FLSs take q̂2 as input (the inertia matrix depends on q2 only): the paper does not say")),
    "inverted_pendulums": PaperExample(
        number=4,
        figures=_rows(("x11", "x21"), ("u1", "u2"), [
            ("3.9922", "3.9118", "2.0147"), ("3.9633", "3.9456", "3.9840"), ("6.5331", "4.7794", "4.8014"),
            ("904.7340", "803.7724", "541.1040"), ("2.5352", "0.8003", "0.2547"), ("363.0379", "468.0687", "314.9457"),
            ("14101", "13940", "13871"), ("18171", "18332", "19041")]),
        mfs=(5, 2, 2),
        gains={"gamma_theta_a": (5, "(64), line 474"), "gamma_Ja": (0.05, "(64), line 473"),
               "epsilon": (0.001, "(64), line 474")},
        notes=("plant (62)-(63) as the errata reads it: φ(t) = sin(ω t), anchors x1 = sin(ω1 t), "
               "x2 = sin(ω2 t) + L; the printed input gain 1/(c m²) read as 1/(c m l²) = 1.6863 (errata (62)-(63))",
               "the spring constant k is not given: k = 1 here (plants.inverted_pendulums)",
               "outputs the angles x11, x21 ((62) prints y_i = x_i2, the rates; errata (59), (62))",
               "the text (line 478) compares Example 4 with [47] (Liu et al. 2010); the table has no column "
               "for it")),
}


def paper_example(config: Config) -> PaperExample | None:
    """The paper's Table 1 entry of the config's plant, None for a plant the table does not cover."""
    return None if config.plant is None else EXAMPLES.get(config.plant.model)


def _values(values: set) -> str:
    return ", ".join(f"{v:g}" for v in sorted(values))


def differences(config: Config, example: PaperExample, T: float, sets: str, x0: list[float]) -> list[str]:
    """How the runs of ``it3gen table1`` (length ``T``, ``sets`` MFs per input, plant state ``x0`` at t = 0)
    differ from the setup of the paper's Table 1 for ``example``."""
    mfs = ", ".join(f"{kind.replace('type', 'Type-')} {n}" for kind, n in zip(COLUMNS, example.mfs))
    lines = [
        "columns: the paper's Type-1 and Type-2 are \"previous results of type-1/type-2 fuzzy-based "
        "strategies\" (line 480), other controllers, not cited, with their own MF counts; here every column is "
        "this controller with every FLS of that kind (shared/spec/it3fls.md: type-2 one slice at s = 0, "
        "type-1 the widths averaged)",
        f"T: the paper gives none (errata, \"Table 1 metric\"); here T = {T:g} s at ts = {config.ts:g} s "
        "(the paper's ts = 0.001 s)",
        f"No. of MFs per input: the paper's {mfs} (line 498), though Section 7 (line 333) uses 3 per input in "
        f"every example; here {sets} in every column",
        "rows ê_ij: the paper's label, defined as e_ij = x_ij − x̂_ij (line 480); here "
        "sqrt(sum (x_ij − x̂_ij)^2) with the plant's true companion state",
        "adaptation: the paper's (36), (38), (56) use ẽ^T Po Pi, which needs the unmeasured e; here the "
        "surrogate s = κ ẽ1, every adaptive quantity bounded, u_s with the previous period's u (errata (36), "
        "(38), (40); docs/design.md)",
        f"initial state: the paper gives none; here the plant's {[float(f'{v:.6g}') for v in x0]}",
        "control limits: the paper has none; here u in "
        + ", ".join(sorted({f"[{low:g}, {high:g}]" for low, high in (ch.u_range for ch in config.channels)})),
    ]
    designs = design(config)
    for key, (paper, where) in example.gains.items():
        ours = {getattr(ch, key) if key == "epsilon" else getattr(des.rates, key)       # the rates used, "auto" resolved
                for ch, des in zip(config.channels, designs)}
        if ours != {paper}:
            lines.append(f"{key}: the paper's {paper:g} ({where}); here {_values(ours)}")
    if config.plant.params:
        lines.append("plant parameters changed from the built-in (the paper's) values: "
                     + ", ".join(f"{name} = {value:g}" for name, value in config.plant.params.items()))
    return lines + list(example.notes)
