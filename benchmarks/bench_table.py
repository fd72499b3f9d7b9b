"""The bench table of every example on both targets: fixed/float, sparse/dense, median and max, flash and RAM.

    python benchmarks/bench_table.py [--work DIR] [--out benchmarks/bench_table.md] [--fresh]
                                     [--target stm32f1|atmega328p ...] [--example NAME ...]

Runs ``it3gen bench`` (:func:`codegen.pipeline.bench`) for every examples/*.toml on each target, one
run at a time (it takes long: not part of the test suite). Each run's bench.json stays in
WORK/<example>/<target>/ (default out/bench_table); a rerun, after an interruption, takes the runs
found there and runs the rest (``--fresh``: all again). Writes one markdown file, per target:
per example and variant the form measured (fast / small code), the recorded and random steps,
the counts (stm32f1: exact traced instructions median, max, random max and modelled cycles median,
max, random max; atmega328p: simavr cycles median, max, random max), flash and static RAM of the
bench image; then per example the product's protocol image and its period load.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen import pipeline  # noqa: E402
from codegen.errors import ConfigError, RunFailed  # noqa: E402
from hil.emulators import EmulatorError  # noqa: E402

TARGETS = {"stm32f1": "STM32F1 (Cortex-M3 at 72 MHz, QEMU)", "atmega328p": "ATmega328P (16 MHz, simavr)"}
COUNTS = {"stm32f1": (("instructions median", "instructions_median"), ("max", "instructions_max"),
                      ("random max", "random_instructions_max"), ("cycles (model) median", "cycles_model_median"),
                      ("max", "cycles_model_max"), ("random max", "random_cycles_model_max")),
          "atmega328p": (("cycles median", "cycles_per_step_median"), ("max", "cycles_per_step_max"),
                         ("random max", "random_max"))}


def run_one(path: Path, target: str, work: Path, fresh: bool) -> tuple[dict | None, str]:
    """The bench summary of one example on one target (from WORK when there), or None and why it failed."""
    out = work / path.stem / target
    if not fresh and (out / "bench.json").exists():
        return json.loads((out / "bench.json").read_text()), "cached"
    start = time.monotonic()
    try:
        summary = pipeline.bench(pipeline.load(path), out, target)
    except (ConfigError, RunFailed, EmulatorError) as err:
        return None, f"failed: {err}"
    return summary, f"done in {time.monotonic() - start:.0f} s"


def variant_rows(example: str, target: str, summary: dict) -> list[str]:
    rows = []
    for name, e in summary["variants"].items():
        if not e["fits"]:
            why = f"does not fit: {e['reason']}" if "reason" in e else f"failed: {e['error']}"
            rows.append(f"| {example} | {name} | {why} |" + " |" * (len(COUNTS[target]) + 3))
            continue
        form = e["form"] + (" (the fast form does not fit)" if "form_note" in e else "")
        steps = f"{e['steps']} + {e.get('random_steps', 0)}" + (" (two images)" if e["images"] == 2 else "")
        cells = [f"{e[k]:,}" if e.get(k) is not None else "" for _, k in COUNTS[target]]
        if "trace_note" in e:                  # not traced: QEMU's SysTick figures, within ~42 instructions
            cells[:3] = [f"≈{e[k]:,}" for k in ("cycles_per_step_median", "cycles_per_step_max", "random_max")]
        rows.append(f"| {example} | {name} | {form} | {steps} | " + " | ".join(cells)
                    + f" | {e['flash_bytes']:,} | {e['ram_bytes']:,} |")
    return rows


def product_row(example: str, target: str, summary: dict) -> str:
    def cell(x, fmt="{:,}"):
        return fmt.format(x) if x else ""
    image = (f"{summary['flash_bytes']:,} | {summary['ram_bytes']:,} + {summary['stack_bytes']:,}"
             if summary["fits"] else "does not fit |")
    row = (f"| {example} | {image} | {summary['ts'] * 1e3:g} ms | {cell(summary['step_worst'])} | "
           f"{cell((summary['interrupts'] or {}).get('cycles_per_period'))} | "
           f"{cell(summary['period_load'] and 100 * summary['period_load'], '{:.1f}%')} |")
    if target == "stm32f1":
        row += (f" {cell(summary.get('cycles_model_worst'))} |"
                f" {cell(summary.get('period_load_model') and 100 * summary['period_load_model'], '{:.1f}%')} |")
    return row


def markdown(results: dict[str, dict[str, dict | str]]) -> str:
    """The tables of :func:`main`; ``results[target][example]``: a bench summary or why it failed."""
    lines = ["# it3gen bench, every example", "",
             "`python benchmarks/bench_table.py`. Per variant: the form measured, recorded + random steps, "
             "the step's cost, the bench image's flash and static RAM. The period load: the product's worst "
             "step (max over both tables) plus a period's interrupts (docs/firmware.md). ≈: not traced (over "
             "the trace's limit), QEMU's SysTick count, within 42 instructions.", ""]
    for target, by_example in results.items():
        heads = [h for h, _ in COUNTS[target]]
        lines += [f"## {TARGETS[target]}", "",
                  "| example | variant | form | steps | " + " | ".join(heads) + " | flash bytes | static RAM bytes |",
                  "|---|---|---|---|" + "---:|" * (len(heads) + 2)]
        for example, summary in by_example.items():
            lines += (variant_rows(example, target, summary) if isinstance(summary, dict)
                      else [f"| {example} | | {summary} |" + " |" * (len(heads) + 3)])
        model = " worst step (model) | period load (model) |" if target == "stm32f1" else ""
        lines += ["", "| example | protocol image flash bytes | static RAM + stack bytes | ts | worst step "
                      f"| interrupts a period | period load |{model}",
                  "|---|" + "---:|" * (6 + 2 * bool(model))]
        lines += [product_row(example, target, s) for example, s in by_example.items() if isinstance(s, dict)]
        lines.append("")
    return "\n".join(lines)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "bench_table",
                        help="where each run's bench.json is kept (default out/bench_table)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "bench_table.md")
    parser.add_argument("--fresh", action="store_true", help="run every bench again, cached or not")
    parser.add_argument("--target", action="append", choices=tuple(TARGETS), help="default: both")
    parser.add_argument("--example", action="append", help="an examples/NAME.toml (default: all)")
    args = parser.parse_args(argv)
    paths = sorted((ROOT / "examples").glob("*.toml"))
    if args.example:
        unknown = sorted(set(args.example) - {p.stem for p in paths})
        if unknown:
            parser.error(f"--example: no examples/{unknown[0]}.toml")
        paths = [p for p in paths if p.stem in args.example]
    targets = args.target or list(TARGETS)
    results: dict[str, dict] = {t: {} for t in targets}
    failed = 0
    for k, (target, path) in enumerate(((t, p) for t in targets for p in paths), 1):
        print(f"[{k}/{len(targets) * len(paths)}] {path.stem} on {target} ...", file=sys.stderr, flush=True)
        summary, how = run_one(path, target, args.work, args.fresh)
        print(f"[{k}/{len(targets) * len(paths)}] {path.stem} on {target}: {how}", file=sys.stderr, flush=True)
        results[target][path.stem] = summary if summary is not None else how
        failed += summary is None
    args.out.write_text(markdown(results) + "\n")
    print(f"wrote {args.out}" + (f"; {failed} runs failed" if failed else ""), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
