"""Sweeps: a grid of float closed loops (``--vary`` values × seeds × variants) run on dask.distributed.

:func:`plan_sweep` expands the grid and parses every grid point's config
before anything runs (a bad value is a ConfigError, exit 2). Each run ships
to a worker as plain data, the config's TOML text and its overrides
(:class:`Run`; casadi objects do not pickle), and comes back as a small row
(:func:`run_one`); a run that raises is a row with its error, never dropped.
:func:`run_sweep` runs them on a ``LocalCluster`` of this machine's cores or
on the cluster of ``--scheduler``, writes sweep.csv and sweep.json and
summarises the tail RMS error per grid point and variant (:func:`summarize`).
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import itertools
import logging
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from .config import Config, apply_overrides, parse_config, parse_toml, toml_value
from .errors import ConfigError, RunFailed, counted
from .fileio import atomic_write, write_json
from .progress import Progress

# A variant is a set of SimulateOptions fields; adding one is one entry.
VARIANTS: dict[str, dict] = {
    "type1": {"fls": "type1"},
    "type2": {"fls": "type2"},
    "type3": {"fls": "type3"},
    "bias": {"fls": "bias"},                    # one adaptive constant per FLS (the ablation)
    "frozen": {"freeze_adaptation": True},      # the config's own FLS kinds, adaptation frozen
    "linear": {"controller": "linear"},         # Kc and the observer alone
}
DEFAULT_VARIANTS = ("type3", "frozen")
CONNECT_TIMEOUT = 10.0                          # s to reach a scheduler and see a worker
STATUSES = ("ok", "lost", "diverged", "failed")
LOCAL_HTTP = {"dashboard_address": "127.0.0.1:0"}   # the scheduler's HTTP server on a free port, not 8787


# ---------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Axis:
    """One ``--vary KEY=V1,V2,..``: a dotted config key and its values as TOML text."""
    key: str
    values: tuple[str, ...]


def split_values(text: str, key: str) -> list[str]:
    """The values of ``--vary KEY=TEXT``: ``TEXT`` split on the commas outside brackets, braces and
    quoted strings, so ``[-5, -5],[-8, -8]`` is two lists; each value stripped, none empty."""
    values, depth, quote, start, i = [], 0, None, 0, 0
    while i < len(text):
        char = text[i]
        if quote is not None:
            if char == "\\" and quote == '"':
                i += 1                              # an escaped character of a basic string
            elif char == quote:
                quote = None
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
            if depth < 0:
                raise ConfigError("--vary", f"{key}: unbalanced {char!r} in {text!r}")
        elif char == "," and depth == 0:
            values.append(text[start:i])
            start = i + 1
        i += 1
    if quote is not None or depth:
        raise ConfigError("--vary", f"{key}: unclosed {'string' if quote else 'bracket'} in {text!r}")
    values.append(text[start:])
    values = [v.strip() for v in values]
    if "" in values:
        raise ConfigError("--vary", f"{key}: empty value (value {values.index('') + 1}) in {text!r}")
    return values


def parse_vary(item: str) -> Axis:
    """``KEY=V1,V2,..`` as an Axis; every value must be TOML, none repeated."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError("--vary", f"expected KEY=V1,V2,..., got {item!r}")
    values = split_values(text, key)
    parsed = [toml_value(v, "--vary", key) for v in values]
    for i, value in enumerate(parsed):
        if value in parsed[:i]:
            raise ConfigError("--vary", f"{key}: value {values[i]} repeats")
    return Axis(key, tuple(values))


def grid_points(axes: tuple[Axis, ...]) -> list[tuple[tuple[str, str], ...]]:
    """The product of the axes' values: per grid point its (key, value text) pairs, the last axis fastest."""
    keys = [axis.key for axis in axes]
    for i, key in enumerate(keys):
        if key in keys[:i]:
            raise ConfigError("--vary", f"{key} is varied twice: give its values in one --vary")
    return [tuple(zip(keys, values)) for values in itertools.product(*(axis.values for axis in axes))]


def parse_variants(text: str) -> tuple[str, ...]:
    """``--variants type3,frozen``: names of VARIANTS, each once."""
    names = [name.strip() for name in text.split(",")]
    for i, name in enumerate(names):
        if name not in VARIANTS:
            raise ConfigError("--variants", f"{name!r} is not a variant: give some of {', '.join(VARIANTS)}")
        if name in names[:i]:
            raise ConfigError("--variants", f"{name} is given twice")
    return tuple(names)


# ---------------------------------------------------------------- runs


@dataclass(frozen=True)
class SweepOptions:
    """A sweep (``it3gen sweep``): the grid, the seeds and variants, where it runs."""
    vary: tuple[Axis, ...] = ()
    seeds: int | None = None                # seeds 0..seeds-1; None: the config's own seed
    variants: tuple[str, ...] = DEFAULT_VARIANTS
    duration: float | None = None           # the config's duration by default
    overrides: tuple[str, ...] = ()         # --set, under every grid point
    scheduler: str | None = None            # address of a running scheduler; None: a LocalCluster here
    workers: int | None = None              # LocalCluster processes; None: this machine's cores
    connect_timeout: float = CONNECT_TIMEOUT
    progress: bool = False

    def __post_init__(self):
        if self.seeds is not None and self.seeds < 1:
            raise ConfigError("--seeds", f"must be >= 1, got {self.seeds}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError("--workers", f"must be >= 1, got {self.workers}")
        if self.workers is not None and self.scheduler is not None:
            raise ConfigError("--workers", "the cluster of --scheduler has its own workers: give one of the two")
        if not self.variants:
            raise ConfigError("--variants", "give at least one variant")
        parse_variants(",".join(self.variants))


@dataclass(frozen=True)
class Run:
    """One closed loop of the grid as shipped to a worker: plain data, the config as text."""
    index: int
    point: tuple[tuple[str, str], ...]      # (key, TOML text) per --vary axis
    variant: str
    seed: int
    config_text: str
    source: str                             # the config's absolute path: a Python plant file is found beside it
    overrides: tuple[str, ...]              # --set, then the grid point's KEY=VALUE
    duration: float | None
    variant_options: dict = field(default_factory=dict)   # SimulateOptions fields of the variant


def point_config(text: str, source: str, overrides: tuple[str, ...], point: tuple[tuple[str, str], ...]) -> Config:
    """The config of one grid point: ``text`` with the ``--set`` overrides, then the point's values.

    A bad override is a ConfigError at ``--set`` or ``--vary``; an invalid config names the key and the point.
    """
    data = apply_overrides(parse_toml(text), list(overrides))
    try:
        data = apply_overrides(data, [f"{key}={value}" for key, value in point])
    except ConfigError as err:
        raise ConfigError("--vary", err.message) from None
    try:
        return parse_config(data, source)
    except ConfigError as err:
        if not point:
            raise
        raise ConfigError(err.key, f"{err.message} ({_point_text(point)})") from None


def _point_text(point: tuple[tuple[str, str], ...]) -> str:
    """``grid point KEY=VALUE, ..``, or ``the config`` without --vary."""
    return "grid point " + ", ".join(f"{key}={value}" for key, value in point) if point else "the config"


@dataclass
class SweepPlan:
    """Every run of a sweep, checked before any starts."""
    source: str
    options: SweepOptions
    points: list[tuple[tuple[str, str], ...]]   # the grid (grid_points)
    outputs: list[str]                      # the channel names, the same at every grid point
    runs: list[Run]
    warnings: list[str]

    @property
    def axes(self) -> tuple[Axis, ...]:
        return self.options.vary

    @property
    def variants(self) -> tuple[str, ...]:
        return self.options.variants


def read_text(path: Path) -> str:
    """The config file's text; ConfigError (exit 2) when it cannot be read or is not UTF-8."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError("", f"cannot read: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError("", "not UTF-8 text") from None


def plan_sweep(path: Path, options: SweepOptions) -> SweepPlan:
    """The runs of the grid × seeds × variants, every grid point's config parsed (ConfigError: exit 2)."""
    text = read_text(path)
    source = str(Path(path).resolve())
    points = grid_points(options.vary)
    runs, outputs, undisturbed = [], None, []
    for point in points:
        config = point_config(text, source, options.overrides, point)
        if config.plant is None:
            raise ConfigError("plant", "a sweep simulates the closed loop: the config has no [plant] table")
        names = [ch.name for ch in config.channels]
        if outputs is not None and names != outputs:
            raise ConfigError("--vary", f"{_point_text(point)} has channels {names}, the first {outputs}: "
                                        "a sweep keeps the channels")
        outputs = names
        seeds = [config.plant.seed] if options.seeds is None else list(range(options.seeds))
        if len(seeds) > 1 and config.plant.disturbance.kind == "none":
            undisturbed.append(point)
        for variant, seed in itertools.product(options.variants, seeds):
            runs.append(Run(len(runs), point, variant, seed, text, source, options.overrides, options.duration,
                            dict(VARIANTS[variant])))
    warnings = [f"{_point_text(undisturbed[0]) if len(undisturbed) == 1 else counted(len(undisturbed), 'grid point')}"
                f" without a disturbance (plant.disturbance): the seeds give the same run"] if undisturbed else []
    return SweepPlan(str(path), options, points, outputs, runs, warnings)


def run_one(run: Run) -> dict:
    """One closed loop (on a worker): the config parsed from its text, simulated without plots; its row.

    Any exception is caught into the row's ``error``.
    """
    from .pipeline import SimulateOptions, simulate
    from .simulate import metrics
    start = time.perf_counter()
    try:
        config = point_config(run.config_text, run.source, run.overrides, run.point)
        options = SimulateOptions(**run.variant_options, duration=run.duration, seed=run.seed)
        measured = metrics(simulate(config, None, options, plots=False))
    except Exception as err:                 # a failed run is a row, never dropped
        return result_row(run, error=f"{type(err).__name__}: {err}", wall_time_s=time.perf_counter() - start)
    return result_row(run, measured, wall_time_s=time.perf_counter() - start)


def result_row(run: Run, measured: dict | None = None, error: str | None = None,
               wall_time_s: float | None = None) -> dict:
    """A run's result: its parameters, and its figures (per channel) or its error."""
    row = {"run": run.index, "point": dict(run.point), "variant": run.variant, "seed": run.seed,
           "status": "failed", "rms_e_tail": None, "sqrt_sum_e2": None, "sqrt_sum_u2": None,
           "u_saturated": None, "lost": None, "diverged": None, "wall_time_s": wall_time_s, "error": error}
    if measured is not None:
        lost = [entry is not None for entry in measured["lost"]]
        row.update(rms_e_tail=measured["rms_e_tail"], sqrt_sum_e2=measured["sqrt_sum_e2"],
                   sqrt_sum_u2=measured["sqrt_sum_u2"],
                   u_saturated=[d["u_saturated"] for d in measured["diagnostics"]], lost=lost,
                   diverged=measured.get("diverged"),
                   status="diverged" if "diverged" in measured else "lost" if any(lost) else "ok")
    return row


def _worker_ready() -> bool:
    """Run on every worker of a scheduler: it fails there when the worker cannot import it3gen."""
    return True


def _cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@contextlib.contextmanager
def _interrupt_ignored() -> Iterator[None]:
    """SIGINT ignored while the local workers start: they inherit it, and ctrl-C (sent to the whole
    process group) reaches only this process, which cancels the runs and closes the cluster."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _cluster(options: SweepOptions) -> Iterator[tuple[object, str]]:
    """A dask Client and a description of where it runs: a LocalCluster here, or the cluster of --scheduler."""
    from distributed import Client, LocalCluster
    if options.scheduler is None:
        workers = options.workers or _cores()
        try:
            with _interrupt_ignored():
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, scheduler_kwargs=LOCAL_HTTP,
                                       silence_logs=logging.ERROR)
        except Exception as err:
            raise RunFailed(f"cannot start a local cluster of {workers} workers: {err}") from None
        with cluster, Client(cluster) as client:
            yield client, f"a local cluster of {counted(workers, 'worker')} (1 thread each)"
        return
    address, timeout = options.scheduler, options.connect_timeout
    try:
        client = Client(address, timeout=timeout)
    except (ValueError, TypeError) as err:
        raise ConfigError("--scheduler", f"{address!r} is not a scheduler address ({err}): give "
                                         "tcp://host:port") from None
    except (OSError, TimeoutError) as err:
        raise ConfigError("--scheduler", f"cannot connect to {address} within {timeout:g} s: {err}") from None
    with client:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError, asyncio.TimeoutError):    # the two differ before Python 3.11
            raise ConfigError("--scheduler", f"{address} has no worker (waited {timeout:g} s)") from None
        try:
            client.run(_worker_ready)
        except Exception as err:
            raise ConfigError("--scheduler", f"a worker of {address} cannot run it3gen ({type(err).__name__}: "
                                             f"{err}): install it3gen on every worker") from None
        workers = len(client.scheduler_info()["workers"])
        yield client, f"the cluster at {address} ({counted(workers, 'worker')})"


def execute(runs: list[Run], options: SweepOptions, label: str) -> tuple[list[dict], str]:
    """Every run on the cluster, rows in run order, and where they ran. Ctrl-C cancels the runs and
    closes the cluster; a run whose task failed on the cluster (a worker lost) is a failed row."""
    from distributed import as_completed
    rows = []
    with _cluster(options) as (client, where):
        futures = client.map(run_one, runs, pure=False)
        run_of = {future.key: run for future, run in zip(futures, runs)}
        bar = Progress(len(runs), label, unit="runs", enabled=options.progress)
        bar.update(0)
        try:
            for future in as_completed(futures):
                try:
                    rows.append(future.result())
                except Exception as err:     # the task, not the run, failed: a lost worker, a cancel
                    rows.append(result_row(run_of[future.key], error=f"{type(err).__name__}: {err}"))
                bar.update(len(rows))
        except KeyboardInterrupt:
            client.cancel(futures)
            raise
        finally:
            bar.close()
    return sorted(rows, key=lambda row: row["run"]), where


# ---------------------------------------------------------------- results


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def summarize(rows: list[dict], axes: tuple[Axis, ...], variants: tuple[str, ...], n_outputs: int) -> list[dict]:
    """Per grid point and variant: the runs of each status and, per channel, the median over seeds of the
    tail RMS e of the runs that reached the end (ok or lost), with its ratio to the median of ``frozen``
    at the same point when frozen is swept."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((tuple(row["point"][axis.key] for axis in axes), row["variant"]), []).append(row)
    points = list(dict.fromkeys(key for key, _ in groups))
    summary = []
    for point in points:
        medians = {}
        for variant in variants:
            ended = [row["rms_e_tail"] for row in groups.get((point, variant), []) if row["status"] in ("ok", "lost")]
            medians[variant] = [_median([values[c] for values in ended]) for c in range(n_outputs)]
        frozen = medians.get("frozen")
        for variant in variants:
            group = groups.get((point, variant), [])
            entry = {"point": dict(zip((axis.key for axis in axes), point)), "variant": variant,
                     "runs": len(group), **{status: sum(row["status"] == status for row in group)
                                            for status in STATUSES},
                     "median_rms_e_tail": medians[variant]}
            if frozen is not None:
                entry["ratio_to_frozen"] = [None if m is None or not ref else m / ref
                                            for m, ref in zip(medians[variant], frozen)]
            summary.append(entry)
    return summary


def csv_columns(axes: tuple[Axis, ...], outputs: list[str]) -> list[str]:
    """sweep.csv's header: the run's parameters, its figures per channel, divergence, time, error."""
    per_channel = [f"{name}[{out}]" for name in ("rms_e_tail", "sqrt_sum_e2", "sqrt_sum_u2", "u_saturated", "lost")
                   for out in outputs]
    return (["run", *(axis.key for axis in axes), "variant", "seed", "status", *per_channel,
             "diverged_at", "diverged_signal", "wall_time_s", "error"])


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def csv_row(row: dict, axes: tuple[Axis, ...], outputs: list[str]) -> list[str]:
    """One row of sweep.csv, in the order of :func:`csv_columns` (empty cells where a failed run has none)."""
    cells = [row["run"], *(row["point"][axis.key] for axis in axes), row["variant"], row["seed"], row["status"]]
    for name in ("rms_e_tail", "sqrt_sum_e2", "sqrt_sum_u2", "u_saturated", "lost"):
        cells += row[name] if row[name] is not None else [None] * len(outputs)
    diverged = row["diverged"] or {}
    cells += [diverged.get("time"), diverged.get("signal"), row["wall_time_s"], row["error"]]
    return [_cell(value) for value in cells]


@dataclass
class SweepResult:
    """A finished sweep: its plan, a row per run, the summary and what was written."""
    plan: SweepPlan
    rows: list[dict]
    summary: list[dict]
    where: str                              # the cluster it ran on
    wall_time_s: float                      # the cluster's start and every run
    files: list[Path]

    def count(self, status: str) -> int:
        return sum(row["status"] == status for row in self.rows)


def run_sweep(path: Path, out: Path, options: SweepOptions = SweepOptions()) -> SweepResult:
    """Plan the sweep (every grid point checked first), run it on the cluster, write sweep.csv and
    sweep.json into ``out`` (atomically) and summarise it.

    The local cluster's workers are spawned processes: a script that calls this needs the
    ``if __name__ == "__main__":`` guard.
    """
    plan = plan_sweep(path, options)
    start = time.perf_counter()
    rows, where = execute(plan.runs, options, f"sweep {Path(path).name}")
    wall_time_s = time.perf_counter() - start
    summary = summarize(rows, plan.axes, plan.variants, len(plan.outputs))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    def write_csv(f) -> None:
        writer = csv.writer(f)
        writer.writerow(csv_columns(plan.axes, plan.outputs))
        writer.writerows(csv_row(row, plan.axes, plan.outputs) for row in rows)

    def parsed(entries: list[dict]) -> list[dict]:            # grid values as TOML values, not text
        return [{**entry, "point": {key: toml_value(text, "--vary", key) for key, text in entry["point"].items()}}
                for entry in entries]

    document = {"config": plan.source, "overrides": list(options.overrides), "scheduler": options.scheduler,
                "vary": {axis.key: [toml_value(v, "--vary", axis.key) for v in axis.values] for axis in plan.axes},
                "variants": list(plan.variants), "variant_options": {v: VARIANTS[v] for v in plan.variants},
                "seeds": options.seeds, "duration": options.duration, "outputs": plan.outputs, "cluster": where,
                "wall_time_s": wall_time_s, "counts": {status: sum(r["status"] == status for r in rows)
                                                       for status in STATUSES},
                "summary": parsed(summary), "runs": parsed(rows)}
    files = [atomic_write(out / "sweep.csv", write_csv), write_json(out / "sweep.json", document)]
    return SweepResult(plan, rows, summary, where, wall_time_s, files)
