"""Strict JSON output: every JSON file it3gen writes parses without NaN or Infinity."""

import json
import math

import numpy as np
import pytest

from codegen.config import load_config
from codegen.fileio import json_text, write_json
from codegen.simulate import build_scenario, run, write_outputs

from conftest import HiddenState


def strict_load(text: str):
    """json.loads that refuses NaN, Infinity and -Infinity."""
    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_strict_load_refuses_what_json_dump_writes_by_default():
    with pytest.raises(ValueError, match="NaN"):
        strict_load(json.dumps({"x": math.nan}))


def test_write_json_turns_non_finite_numbers_into_null(tmp_path):
    hil_like = {"closed_loop_rms_rel_diff": math.inf, "metrics": {"sqrt_sum_xtilde2": [[math.nan, 1.5]]},
                "u": np.array([1.0, -np.inf]), "n": np.int64(3), "ok": np.bool_(True), "pair": (0.5, np.float64(2.0))}
    data = strict_load(write_json(tmp_path / "hil.json", hil_like).read_text())
    assert data == {"closed_loop_rms_rel_diff": None, "metrics": {"sqrt_sum_xtilde2": [[None, 1.5]]},
                    "u": [1.0, None], "n": 3, "ok": True, "pair": [0.5, 2.0]}
    assert strict_load(json_text(hil_like, indent=None)) == data


def test_metrics_of_a_diverged_run_is_strict_json(write_config, tmp_path):
    # a known input gain 5000 times too small: u leaves its range within 0.2 s
    cfg = load_config(write_config(replace={"b = 0.5": "b = 0.0001", "u_limit = 50.0": "u_limit = 1e9"}))
    result = run(build_scenario(cfg))
    assert result.diverged is not None
    write_outputs(result, tmp_path, plots=False)
    m = strict_load((tmp_path / "metrics.json").read_text())
    assert m["diverged"]["signal"] == "u[x]" and m["steps"] == result.steps


def test_metrics_of_a_run_without_estimates_is_strict_json(write_config, tmp_path):
    """A board's run has no ê: its estimation errors are unknown, written as null, not NaN."""
    import dataclasses
    sc = build_scenario(load_config(write_config()), duration=0.2)
    result = run(dataclasses.replace(sc, controller=HiddenState(sc.controller)))
    write_outputs(result, tmp_path, plots=False)
    m = strict_load((tmp_path / "metrics.json").read_text())
    assert m["sqrt_sum_xtilde2"] == [[None, None]]
    assert m["sqrt_sum_e2"][0] > 0
