"""Steps per second of the Python and the compiled simulation engine, side by side, on every example.

    python benchmarks/engines.py [--duration S] [--repeats N] [--out engines.md]

Per example of examples/: the same scenario (the config's duration, or --duration if shorter) run
once by the Python engine and --repeats times by the compiled one (its best; the library is built
and cached before timing), the steps per second of each (SimResult.wall_time: the loop, and for the
compiled engine its inputs and trace too) and their ratio, and the largest relative difference of
any figure of metrics.json (steps_per_second aside). Prints a markdown table, also written to --out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen.config import load_config  # noqa: E402
from codegen.engine import Engine  # noqa: E402
from codegen.simulate import build_scenario, metrics, run  # noqa: E402

TIMED = {"steps_per_second"}        # wall-time figures, not compared


def max_rel_diff(a, b) -> float:
    """The largest |a - b| / |a| over the numbers of two metrics documents (0 where both are 0);
    inf where they differ in anything else."""
    if isinstance(a, dict):
        if a.keys() != b.keys():
            return float("inf")
        return max([max_rel_diff(a[k], b[k]) for k in a if k not in TIMED] or [0.0])
    if isinstance(a, list):
        if len(a) != len(b):
            return float("inf")
        return max([max_rel_diff(x, y) for x, y in zip(a, b)] or [0.0])
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return 0.0 if a == b else abs(a - b) / abs(a) if a != 0 else float("inf")
    return 0.0 if a == b else float("inf")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, help="simulated seconds per example (default the config's)")
    parser.add_argument("--repeats", type=int, default=5, help="runs of the compiled engine (its best counts)")
    parser.add_argument("--out", type=Path, help="also write the table to this markdown file")
    args = parser.parse_args(argv)
    lines = ["| example | steps | Python steps/s | C steps/s | C / Python | max rel. metric diff |",
             "|---|---:|---:|---:|---:|---:|"]
    for path in sorted((ROOT / "examples").glob("*.toml")):
        config = load_config(path)
        duration = config.duration if args.duration is None else min(args.duration, config.duration)
        python = run(build_scenario(config, duration=duration))
        engine = Engine(build_scenario(config, duration=duration))
        compiled = min((engine.run() for _ in range(args.repeats)), key=lambda r: r.wall_time)
        py_rate, c_rate = python.steps / python.wall_time, compiled.steps / compiled.wall_time
        diff = max_rel_diff(metrics(python), metrics(compiled))
        lines.append(f"| {path.stem} | {python.steps} | {py_rate:,.0f} | {c_rate:,.0f} | {c_rate / py_rate:.0f}x "
                     f"| {diff:.1e} |")
        print(lines[-1], file=sys.stderr, flush=True)
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
