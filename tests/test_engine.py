"""The compiled simulation engine (``it3gen simulate --engine c``, codegen/engine.py) against the Python
engine: the same metrics within 1e-9 relative, the same trace, the same divergence, and one-line
refusals of what it does not run. Speed is measured by benchmarks/engines.py, not here."""

import csv

import numpy as np
import pytest

from codegen.config import load_config
from codegen.engine import Engine
from codegen.simulate import build_scenario, metrics, run, trace_columns
from conftest import EXAMPLES, run_cli

TIMED = {"steps_per_second"}


def assert_same_metrics(ref, other, path="metrics"):
    """Every figure of two metrics documents equal, numbers within 1e-9 relative (wall time aside)."""
    if isinstance(ref, dict):
        assert ref.keys() == other.keys(), path
        for key in ref.keys() - TIMED:
            assert_same_metrics(ref[key], other[key], f"{path}.{key}")
    elif isinstance(ref, list):
        assert len(ref) == len(other), path
        for i, (a, b) in enumerate(zip(ref, other)):
            assert_same_metrics(a, b, f"{path}[{i}]")
    elif isinstance(ref, float):
        assert other == pytest.approx(ref, rel=1e-9, abs=1e-300), path
    else:
        assert other == ref, path


def both_engines(config, duration, **kwargs):
    """(Python result, compiled result) of the same scenario."""
    python = run(build_scenario(config, duration=duration, **kwargs))
    compiled = Engine(build_scenario(config, duration=duration, **kwargs)).run()
    return python, compiled


@pytest.mark.parametrize("name, duration", [("dc_motor", 1.0), ("two_link_manipulator", 0.5),
                                            ("inverted_pendulums", 0.5)])
def test_metrics_and_trace_equal_the_python_engine(name, duration):
    python, compiled = both_engines(load_config(EXAMPLES / f"{name}.toml"), duration)
    assert compiled.diverged is None and compiled.steps == python.steps
    assert_same_metrics(metrics(python), metrics(compiled))
    names_p, rows_p = trace_columns(python)
    names_c, rows_c = trace_columns(compiled)
    assert names_c == names_p
    scale = np.maximum(np.nanmax(np.abs(rows_p), axis=0), 1.0)
    assert np.array_equal(np.isnan(rows_p), np.isnan(rows_c))
    assert np.nanmax(np.abs(rows_c - rows_p) / scale) < 1e-9


def test_disturbance_and_noise_are_the_python_engine_s(write_config):
    path = write_config(replace={'model = "stepper_robot"': 'model = "stepper_robot"\n[plant.disturbance]\n'
                                 'kind = "gaussian"\nvariance = 0.5\n[plant.noise]\nkind = "gaussian"\nstd = 0.001'})
    python, compiled = both_engines(load_config(path), 1.5, seed=7)   # 1500 periods: two noise blocks
    assert_same_metrics(metrics(python), metrics(compiled))
    assert np.max(np.abs(compiled.y - python.y)) < 1e-12


def test_divergence_is_the_python_engine_s(write_config, tmp_path):
    # a known input gain 5000 times too small: u leaves its range within 0.2 s
    path = write_config(replace={"b = 0.5": "b = 0.0001", "u_limit = 50.0": "u_limit = 1e9"})
    python, compiled = both_engines(load_config(path), None)
    assert python.diverged is not None and compiled.diverged is not None
    assert compiled.steps == python.steps < python.scenario.n_steps
    assert str(compiled.diverged) == str(python.diverged)
    assert_same_metrics(metrics(python), metrics(compiled))
    proc = run_cli("simulate", str(path), "--engine", "c", "--no-plots", "--quiet", "--out", str(tmp_path / "out"))
    assert proc.returncode == 1 and "diverged at t = " in proc.stderr and "Traceback" not in proc.stderr
    with open(tmp_path / "out" / "trace.csv") as f:
        assert len(list(csv.reader(f))) - 1 == python.steps


@pytest.mark.parametrize("option, named", [(["--literal-law"], "--literal-law"), (["--fls", "bias"], "--fls bias"),
                                           (["--controller", "linear"], "--controller linear"),
                                           (["--freeze-adaptation"], "--freeze-adaptation")])
def test_refusals_are_one_line_exit_2(write_config, tmp_path, option, named):
    proc = run_cli("simulate", str(write_config()), "--engine", "c", *option, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--engine" in lines[0] and named in lines[0] and "Traceback" not in proc.stderr
