"""Closed-loop runs of the paper's examples through the CLI, and the run artefacts."""

import csv
import json

import numpy as np
import pytest

from codegen.config import load_config
from codegen.simulate import build_scenario, metrics, run

from conftest import EXAMPLES, run_cli

EXAMPLE_NAMES = ["patrol_robot", "flexible_joint", "two_link_manipulator", "inverted_pendulums"]


def simulate(path, out, *extra):
    proc = run_cli("simulate", str(path), "--out", str(out), "--quiet", *extra)
    return proc, (json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else None)


@pytest.mark.slow
@pytest.mark.parametrize("name", EXAMPLE_NAMES)
def test_example_converges_and_writes_artefacts(name, tmp_path):
    proc, m = simulate(EXAMPLES / f"{name}.toml", tmp_path)
    assert proc.returncode == 0, proc.stderr
    cfg = load_config(EXAMPLES / f"{name}.toml")
    assert m["T"] == pytest.approx(cfg.duration) and m["ts"] == cfg.ts and m["fls"] == "type3"
    for key in ("sqrt_sum_e2", "rms_e_tail", "rms_r", "sqrt_sum_u2"):
        assert len(m[key]) == len(cfg.channels)
    # convergence: tail RMS of the tracking error <= 5% of max(RMS of r, 1)
    for tail, rms_r in zip(m["rms_e_tail"], m["rms_r"]):
        assert tail <= 0.05 * max(rms_r, 1.0)
    # not lost, and no tuning trap (simulate.lost_channels, tuning_warnings)
    assert m["lost"] == [None] * len(cfg.channels)
    assert m["warnings"] == [] and "warning" not in proc.stderr
    with open(tmp_path / "trace.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "t" and len(rows) - 1 == round(cfg.duration / cfg.ts)
    for ch in cfg.channels:
        assert f"y[{ch.name}]" in rows[0] and f"u[{ch.name}]" in rows[0]
    for png in ("tracking.png", "errors.png", "control.png", "adaptation.png", "approximation.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["flexible_joint", "patrol_robot"])
def test_adaptation_earns_its_place(name, tmp_path):
    """Tail RMS with adaptation at least 2x lower than with --freeze-adaptation."""
    _, adapt = simulate(EXAMPLES / f"{name}.toml", tmp_path / "adapt", "--no-plots")
    _, frozen = simulate(EXAMPLES / f"{name}.toml", tmp_path / "frozen", "--no-plots", "--freeze-adaptation")
    assert frozen["freeze_adaptation"] and not adapt["freeze_adaptation"]
    ratio = frozen["rms_e_tail"][0] / adapt["rms_e_tail"][0]
    assert ratio >= 2.0, f"ablation ratio {ratio:.2f}"


@pytest.mark.slow
def test_divergence_stops_names_time_and_signal_keeps_trace(write_config, tmp_path):
    # an unstable inverted pendulum with a negligible control authority falls over
    path = write_config(text=(EXAMPLES / "inverted_pendulums.toml").read_text().replace(
        "u_limit = 2000.0", "u_limit = 0.001").replace("duration = 10.0", "duration = 20.0"))
    proc, m = simulate(path, tmp_path / "out", "--no-plots")
    assert proc.returncode == 1
    assert "diverged at t = " in proc.stderr and "plant state" in proc.stderr
    assert "Traceback" not in proc.stderr
    t_div = m["diverged"]["time"]
    assert 0 < t_div < 20.0
    with open(tmp_path / "out" / "trace.csv") as f:
        rows = list(csv.reader(f))
    assert float(rows[-1][0]) == pytest.approx(t_div)
    assert len(rows) - 1 < 20000


def test_seed_is_deterministic_and_matters(write_config):
    path = write_config(replace={'model = "stepper_robot"': 'model = "stepper_robot"\n[plant.disturbance]\nkind = "gaussian"\nvariance = 0.5'})
    cfg = load_config(path)
    runs = [metrics(run(build_scenario(cfg, duration=0.5, seed=s)))["sqrt_sum_e2"][0] for s in (3, 3, 4)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_fls_kind_override_and_literal_law(write_config):
    cfg = load_config(write_config())
    for kind in ("type1", "type2"):
        res = run(build_scenario(cfg, fls_kind=kind, duration=0.3))
        assert metrics(res)["fls"] == kind and res.diverged is None
    literal = run(build_scenario(cfg, duration=0.5), literal_law=True)
    surrogate = run(build_scenario(cfg, duration=0.5))
    assert literal.diverged is None
    assert not np.allclose(literal.s, surrogate.s)


def test_table1_layout(tmp_path):
    proc = run_cli("table1", str(EXAMPLES / "inverted_pendulums.toml"), "--duration", "1", "--quiet",
                   "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "T = 1 s" in proc.stdout
    header = [line for line in proc.stdout.splitlines() if line.startswith("| |")][0]
    assert "Type-1" in header and "Type-2" in header and "Type-3" in header
    assert "sqrt(sum e_x11^2)" in proc.stdout and "sqrt(sum u_x21^2)" in proc.stdout
    results = json.loads((tmp_path / "table1.json").read_text())
    assert {r["fls"] for r in results.values()} == {"type1", "type2", "type3"}
    # the three FLS kinds are really different controllers
    assert len({r["sqrt_sum_e2"][0] for r in results.values()}) == 3


@pytest.mark.parametrize("name", ["patrol_robot", "flexible_joint"])
def test_a_shorter_run_is_the_start_of_the_design_run(name):
    """--duration T' < T simulates the first T' of the design's run (the same references, the same loop)."""
    cfg = load_config(EXAMPLES / f"{name}.toml")
    full, short = build_scenario(cfg), build_scenario(cfg, duration=0.5)
    n = short.references[0].shape[0]
    for r_full, r_short in zip(full.references, short.references):
        np.testing.assert_allclose(r_short, r_full[:n], rtol=0, atol=1e-12)
    y_short = run(short).y
    y_full = run(build_scenario(cfg, duration=0.5 + cfg.ts * 10)).y
    np.testing.assert_allclose(y_short, y_full[:len(y_short)], rtol=0, atol=1e-12)
