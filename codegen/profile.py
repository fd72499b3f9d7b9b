"""Profiling: the range of every signal of the step, over the design's closed loop or a log.

The planner sizes a signal that has no declared range (no projection box,
no control limit) by the largest |value| the float reference takes, times a
headroom (:mod:`codegen.ranges`): in the config's own scenario against its
plant (:func:`profile`: full duration, its seeds, the measurements with
their noise, as the controller sees them), or with the measurements
of a log, open loop (:func:`profile_log`). The closed loop is the slow part
of code generation, so its result is cached on disk under a key of
everything it depends on: the config's contents, a Python plant file's
contents and it3gen's own source. ``IT3GEN_CACHE_DIR`` sets the cache
directory (default ``~/.cache/it3gen``); a cache that cannot be read or
written is skipped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from functools import lru_cache
from pathlib import Path

from .errors import ConfigError
from .fileio import write_json
from .progress import Progress


class Profile:
    """Running max |value| of every signal of the step; ``on_step`` observer of simulate.run.

    Per channel ``c``, the keys are ``c<c>_<name>`` with the names the planner
    uses: ``y``, ``r<j>`` (r^(j)), ``ehat<j>``, ``xhat<j>`` and every field of
    :class:`codegen.controller.ChannelDiagnostics`.
    """

    def __init__(self):
        self.max: dict[str, float] = {}

    def _see(self, name: str, value: float) -> None:
        v = abs(float(value))
        if math.isfinite(v) and v >= self.max.get(name, 0.0):
            self.max[name] = v

    def __call__(self, k, y, refs, before, after, u, diags) -> None:
        for c, (st, st_new, ref, d) in enumerate(zip(before, after, refs, diags)):
            p = f"c{c}_"
            self._see(p + "y", y[c])
            for j, rj in enumerate(ref):
                self._see(f"{p}r{j}", rj)
            for j in range(len(st.ehat)):
                self._see(f"{p}ehat{j}", st.ehat[j])
                self._see(f"{p}ehat{j}", st_new.ehat[j])
                self._see(f"{p}xhat{j}", st.ehat[j] + ref[j])
            for field in dataclasses.fields(d):
                self._see(p + field.name, getattr(d, field.name))


def signal_names(order: int) -> list[str]:
    """The names of a channel's signals in a :class:`Profile` (its keys without ``c<c>_``)."""
    from .controller import ChannelDiagnostics   # here: controller imports config, which reads ranges by these
    return (["y"] + [f"r{j}" for j in range(order + 1)] + [f"ehat{j}" for j in range(order)]
            + [f"xhat{j}" for j in range(order)] + [f.name for f in dataclasses.fields(ChannelDiagnostics)])


def profile(scenario, progress: bool = False) -> dict[str, float]:
    """Max |value| of each signal over the scenario (float reference), from the cache when it has them."""
    path = _cache_path(scenario)
    cached = _read(path)
    if cached is not None:
        return cached
    from .simulate import run
    prof = Profile()
    result = run(scenario, progress=progress, on_step=prof, label="profile")
    if result.diverged:
        raise ConfigError("", f"the profiling run diverged: {result.diverged}")
    _write(path, prof.max)
    return prof.max


def profile_log(controller, log, progress: bool = False) -> dict[str, float]:
    """Max |value| of each signal with the measurements of a log (:class:`codegen.logs.Log`) through
    the float ``controller``, open loop: its controls drive nothing, its observer follows the log's y."""
    prof = Profile()
    state = controller.initial_state()
    bar = Progress(log.rows, f"profile {Path(log.path).name}", enabled=progress)
    for k, (y, refs) in enumerate(log.measurements()):
        u, new_state, diags = controller.step(state, y, refs)
        prof(k, y, refs, state, new_state, u, diags)
        state = new_state
        if k % 200 == 0:
            bar.update(k)
    bar.update(log.rows)
    bar.close()
    return prof.max


def cache_dir() -> Path:
    return Path(os.environ.get("IT3GEN_CACHE_DIR") or Path.home() / ".cache" / "it3gen")


@lru_cache(maxsize=1)
def _source_fingerprint() -> str:
    """SHA-256 of it3gen's Python source: a change of the code invalidates every cached profile."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _cache_path(scenario) -> Path:
    plant = scenario.config.plant
    key = json.dumps({"config": scenario.config.raw, "plant_file": plant.fingerprint if plant else "",
                      "steps": scenario.n_steps, "fls": scenario.fls_kind,
                      "seed": scenario.seed, "noise_seed": scenario.plant.noise_config.seed,
                      "frozen": scenario.controller.freeze_adaptation,
                      "code": _source_fingerprint()}, sort_keys=True, default=str)
    return cache_dir() / "profiles" / f"{hashlib.sha256(key.encode()).hexdigest()}.json"


def _read(path: Path) -> dict[str, float] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not all(isinstance(v, float) for v in data.values()):
        return None
    return data


def _write(path: Path, values: dict[str, float]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, values, indent=None)
    except OSError:
        pass
