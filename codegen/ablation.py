"""The ablation of ``it3gen ablate``: does the fuzzy part earn its place?

One config run as six variants of the same loop (:data:`VARIANTS`): the
three FLS kinds, one adaptive constant per FLS (``bias``), the config's
controller with its adaptation frozen, and the linear controller (``Kc`` and
the observer alone). :func:`variant_entry` summarizes a run (a row of the
table, an entry of ablate.json), :func:`markdown` prints the rows.
docs/design.md, "Ablation", gives the reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .simulate import SimResult, metrics


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    options: dict           # keyword arguments of codegen.simulate.build_scenario


VARIANTS = {v.name: v for v in (
    Variant("type3", "every FLS an IT3FLS", {"fls_kind": "type3"}),
    Variant("type2", "every FLS an IT2FLS (one slice at s = 0)", {"fls_kind": "type2"}),
    Variant("type1", "every FLS a T1FLS (the widths averaged)", {"fls_kind": "type1"}),
    Variant("bias", "every FLS one adaptive constant: â = θ (b̂ = θ beyond b_min), law (36), theta_range",
            {"fls_kind": "bias"}),
    Variant("frozen", "the config's FLS kind, every adaptive quantity held at its initial value",
            {"freeze_adaptation": True}),
    Variant("linear", "Kc and the observer alone: â = 0, u_s = 0, b̂ = b or fls_b.theta0, nothing adapts",
            {"controller_kind": "linear"}),
)}


def a_error_ratio(result: SimResult) -> list[float | None]:
    """Per channel RMS(a - â) / RMS(a) over the run, a the plant's; None where a is not known or is 0."""
    a, a_hat = result.valid(result.a_true), result.valid(result.a_hat)
    out = []
    for c in range(a.shape[1]):
        rms_a = float(np.sqrt(np.mean(a[:, c] ** 2)))
        known = np.isfinite(a[:, c]).all() and np.isfinite(a_hat[:, c]).all() and rms_a > 0
        out.append(float(np.sqrt(np.mean((a[:, c] - a_hat[:, c]) ** 2))) / rms_a if known else None)
    return out


def variant_entry(variant: Variant, result: SimResult) -> dict:
    """A variant's figures (up to the divergence of a diverged run), its status and its metrics."""
    m = metrics(result)
    lost = [entry for entry in m["lost"] if entry]
    if result.diverged:
        status, message = "diverged", str(result.diverged)
    elif lost:
        status, message = "lost", "; ".join(entry["message"] for entry in lost)
    else:
        status, message = "ok", None
    return {"variant": variant.name, "description": variant.description, "status": status, "message": message,
            "T": m["T"], "rms_e_tail": m["rms_e_tail"], "sqrt_sum_e2": m["sqrt_sum_e2"],
            "sqrt_sum_u2": m["sqrt_sum_u2"], "u_saturated": [d["u_saturated"] for d in m["diagnostics"]],
            "a_error_ratio": a_error_ratio(result), "metrics": m}


def failed_entry(variant: Variant, error: Exception) -> dict:
    """A variant that could not be run: its error, no figures."""
    return {"variant": variant.name, "description": variant.description, "status": "failed",
            "message": str(error), "T": None, "rms_e_tail": None, "sqrt_sum_e2": None, "sqrt_sum_u2": None,
            "u_saturated": None, "a_error_ratio": None, "metrics": None}


def cells(values: list | None, fmt) -> str:
    """One value per channel as a table cell: ``fmt`` of each, joined by " / "; "-" for none."""
    if values is None:
        return "-"
    return " / ".join("-" if v is None else fmt(v) for v in values)


def _status(entry: dict, outputs: list[str]) -> str:
    if entry["status"] == "diverged":
        diverged = entry["metrics"]["diverged"]
        return f"diverged at t = {diverged['time']:.4g} s ({diverged['signal']}), figures up to then"
    if entry["status"] == "lost":
        return "lost: " + ", ".join(f"{name} ({lost['reason']})"
                                    for name, lost in zip(outputs, entry["metrics"]["lost"]) if lost)
    if entry["status"] == "failed":
        return f"failed: {entry['message']}"
    return "ok"


def markdown(summary: dict) -> str:
    """The ablation table (one row per variant) with its header line and the variants' legend."""
    outputs = summary["outputs"]
    per_channel = f" ({' / '.join(outputs)})" if len(outputs) > 1 else ""
    lines = [f"Ablation of {summary['source']} (the config's FLS: {summary['fls']}): T = {summary['T']:g} s, "
             f"ts = {summary['ts']:g} s, seed {summary['seed']}"
             + (f"; each cell per channel{per_channel}" if per_channel else ""), "",
             "| variant | tail RMS e | sqrt(sum e^2) | sqrt(sum u^2) | u saturated | RMS(a - â)/RMS(a) | run |",
             "|---|---|---|---|---|---|---|"]
    for name, e in summary["variants"].items():
        lines.append(f"| {name} | {cells(e['rms_e_tail'], lambda v: f'{v:.4g}')} "
                     f"| {cells(e['sqrt_sum_e2'], lambda v: f'{v:.5g}')} "
                     f"| {cells(e['sqrt_sum_u2'], lambda v: f'{v:.5g}')} "
                     f"| {cells(e['u_saturated'], lambda v: f'{100 * v:.1f}%')} "
                     f"| {cells(e['a_error_ratio'], lambda v: f'{v:.3g}')} | {_status(e, outputs)} |")
    lines.append("")
    lines += [f"- {name}: {e['description']}" for name, e in summary["variants"].items()]
    lines.append("- tail: the last quarter of the run; u saturated: share of the periods at a limit of u_limit")
    return "\n".join(lines)
