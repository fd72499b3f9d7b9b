"""The cost of one step on the emulated MCU (``it3gen bench``).

The BENCH firmware image runs the generated step on recorded measurements
and prints the counter difference around every call: CPU cycles in simavr
(cycle-accurate ATmega328P), instructions in QEMU with ``-icount shift=0``
(Cortex-M3; QEMU does not model cycles; :mod:`hil.cost` traces the exact
count and models the cycles). Variants: fixed point with the sparse FLS (the
product), single-precision float, and the dense FLS. The tables hold the
recorded measurements, then inputs drawn over the plan's ranges, in one
image or two (:func:`codegen.pipeline.bench_images`); :func:`summarize`
reports them apart.
"""

from __future__ import annotations

import re
import statistics
from pathlib import Path

from .emulators import EmulatorError, run_qemu_serial_stdout, run_simavr

UNITS = {"atmega328p": "cycles (simavr, ATmega328P at 16 MHz)",
         "stm32f1": "instructions (QEMU -icount shift=0, Cortex-M3)"}
_STEP_RE = re.compile(r"C (\d+)")


def run_bench_image(elf: Path, target: str, timeout_s: float = 300.0) -> list[int]:
    """Per-step counts printed by a BENCH image."""
    if target == "atmega328p":
        text = run_simavr(elf, timeout_s)
    elif target == "stm32f1":
        text = run_qemu_serial_stdout(elf, "stm32f1", timeout_s, icount=True)
    else:
        raise ValueError(f"no bench emulator for {target!r}")
    counts = [int(v) for v in _STEP_RE.findall(text)]
    if not counts or "DONE" not in text:
        raise EmulatorError(f"bench image printed no step counts: {text[-300:]!r}")
    return counts


def summarize(counts: list[int], n_recorded: int | None = None, name: str = "cycles_per_step") -> dict:
    """Median, max and min of the first ``n_recorded`` steps (the recorded measurements), then the median and
    max of the rest (the inputs drawn over the plan's ranges: ``random_*``). ``name``: the keys' stem."""
    n = len(counts) if n_recorded is None else n_recorded
    rec, drawn = counts[:n], counts[n:]
    out = {f"{name}_median": int(statistics.median(rec)), f"{name}_max": max(rec), f"{name}_min": min(rec)}
    if name == "cycles_per_step":
        out["steps"] = len(rec)
    if drawn:
        stem = "random" if name == "cycles_per_step" else f"random_{name}"
        out.update({f"{stem}_median": int(statistics.median(drawn)), f"{stem}_max": max(drawn)})
        if name == "cycles_per_step":
            out["random_steps"] = len(drawn)
    return out
