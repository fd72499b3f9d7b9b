"""What a run records and says about itself: the trace's columns, the tuning traps, a lost run."""

import csv
import dataclasses
import json

import numpy as np
import pytest

from codegen import cli, pipeline
from codegen.config import load_config
from codegen.simulate import (BANG_BANG_SWITCHES_PER_S, TRAP_FRACTION, build_scenario, lost_channels, metrics, run,
                              trace_columns)

from conftest import HiddenState, run_cli

# b estimated by an fls_b (θb, b̂ and b_min take part), starting at the nominal 1/m of the stepper robot
FLS_B = {"b = 0.5\n": "b_min = 0.1\n", "[channel.adaptation]": """[channel.fls_b]
inputs = [{ state = 1, scale = 0.5 }]
sets = 3
theta0 = 0.6
theta_range = [0.1, 5.0]

[channel.adaptation]"""}
# poles 4x faster than MINIMAL_CONFIG's: the loop settles within 0.5 s (lost_channels' transient)
FAST = {"controller_poles = [-5, -5]": "controller_poles = [-20, -20]",
        "observer_poles = [-20, -20]": "observer_poles = [-80, -80]"}
# a unit step the robot cannot follow: 0.01 N against 0.3 N of Coulomb friction
STUCK = {'kind = "sine"\namplitude = 0.2\nfrequency = 1.0': 'kind = "step"\namplitude = 1.0',
         "u_limit = 50.0": "u_limit = 0.01"}


def column(names, rows, name):
    return rows[:, names.index(name)]


# ---------------------------------------------------------------- trace.csv


def test_trace_has_the_adaptive_quantities_the_true_functions_and_every_plant_state(write_config):
    cfg = load_config(write_config(replace=FLS_B))
    result = run(build_scenario(cfg, duration=0.3))
    names, rows = trace_columns(result)
    for old in ("t", "r[x]", "y[x]", "xhat[x][0]", "xhat[x][1]", "x[x][0]", "x[x][1]", "u[x]", "a_hat[x]", "b_hat[x]"):
        assert old in names
    for new in ("s[x]", "u_s[x]", "Ja[x]", "Jb[x]", "delta[x]", "theta_a_max_abs[x]", "theta_b_max_abs[x]",
                "a[x]", "b[x]", "plant[position]", "plant[velocity]"):
        assert new in names
    assert rows.shape == (result.steps, len(names)) and np.isfinite(rows).all()
    # the plant columns are its state: the output is the position
    np.testing.assert_array_equal(column(names, rows, "plant[position]"), column(names, rows, "y[x]"))
    # the adaptive columns are the state after the step: the last row is the final state
    final = result.final_state[0]
    assert column(names, rows, "Ja[x]")[-1] == final.Ja and column(names, rows, "delta[x]")[-1] == final.delta
    assert column(names, rows, "theta_a_max_abs[x]")[-1] == np.max(np.abs(final.theta_a))
    assert column(names, rows, "theta_b_max_abs[x]")[-1] == np.max(np.abs(final.theta_b))
    # a, b are the plant's: y'' = a + b (u + d), here against the velocity's difference quotient (d = 0)
    accel = column(names, rows, "a[x]") + column(names, rows, "b[x]") * column(names, rows, "u[x]")
    quotient = np.diff(column(names, rows, "plant[velocity]")) / cfg.ts
    np.testing.assert_allclose(quotient, accel[:-1], rtol=0, atol=0.01 * np.max(np.abs(accel)))
    assert np.ptp(column(names, rows, "a[x]")) > 0.1 * np.max(np.abs(accel))     # a varies: friction


def test_trace_without_fls_b_has_no_theta_b_column(write_config):
    names, _ = trace_columns(run(build_scenario(load_config(write_config()), duration=0.05)))
    assert "theta_a_max_abs[x]" in names and "theta_b_max_abs[x]" not in names


def test_a_controller_that_hides_its_state_gets_no_adaptive_columns(write_config):
    """A board shows neither θ nor the bounds: those columns are left out, the plant's stay."""
    sc = build_scenario(load_config(write_config()), duration=0.05)
    result = run(dataclasses.replace(sc, controller=HiddenState(sc.controller)))
    names, rows = trace_columns(result)
    assert not result.reports_adaptation
    for absent in ("s[x]", "u_s[x]", "Ja[x]", "Jb[x]", "delta[x]", "theta_a_max_abs[x]"):
        assert absent not in names
    assert {"u[x]", "a[x]", "b[x]", "plant[position]"} <= set(names)
    assert np.isfinite(column(names, rows, "a[x]")).all()
    d = metrics(result)["diagnostics"][0]
    assert d["theta_a_at_box"] is None and d["Ja_at_J_max"] is None and d["u_saturated"] == 0.0


# ---------------------------------------------------------------- tuning traps


def _run(write_config, replace, duration=1.0):
    result = run(build_scenario(load_config(write_config(replace=replace)), duration=duration))
    assert result.diverged is None
    m = metrics(result)
    return result, m["diagnostics"][0], m["warnings"]


def test_a_well_tuned_run_has_no_trap(write_config):
    _, d, warnings = _run(write_config, {})
    assert warnings == []
    assert d["u_saturated"] == d["theta_a_at_box"] == d["Ja_at_J_max"] == d["delta_at_delta_max"] == 0.0
    assert d["theta_b_at_box"] is None and d["b_hat_at_b_min"] is None      # b is known


def test_theta_a_at_its_box(write_config):
    result, d, warnings = _run(write_config, {"sets = 3\nlower_width": "sets = 3\ntheta_range = [-0.01, 0.01]\n"
                                                                      "lower_width"}, duration=2.0)
    # θ0 = 0 is inside the box: a consequent on it is one with |θ| = 0.01
    assert d["theta_a_at_box"] == pytest.approx(np.mean(result.valid(result.theta_a_max_abs)[:, 0] >= 0.01))
    assert d["theta_a_at_box"] > TRAP_FRACTION
    assert warnings == [f"channel[0].fls_a: θa of channel x at its box [-0.01, 0.01] in "
                        f"{100 * d['theta_a_at_box']:.0f}% of periods: widen channel[0].fls_a.theta_range "
                        f"or lower channel[0].adaptation.gamma_theta_a"]


def test_u_saturated(write_config):
    result, d, warnings = _run(write_config, {"u_limit = 50.0": "u_limit = 0.35"})
    assert d["u_saturated"] == pytest.approx(np.mean(np.abs(result.valid(result.u)[:, 0]) >= 0.35))
    assert d["u_saturated"] > TRAP_FRACTION and d["u_limit_switches_per_s"] <= BANG_BANG_SWITCHES_PER_S
    assert len(warnings) == 1 and "u of channel x saturated in" in warnings[0]
    assert "raise channel[0].u_limit" in warnings[0] and "bang-bang" not in warnings[0]


def test_bang_bang(write_config):
    # a large fixed bound Ĵa in a thin boundary layer: u_s is ±Ĵa / b, beyond u_limit either way
    result, d, warnings = _run(write_config, {"gamma_theta_a = 10.0": "gamma_theta_a = 10.0\nJa0 = 40.0\n"
                                                                      "[channel.compensator]\nwidth = 0.0001"})
    u = result.valid(result.u)[:, 0]
    sides = np.sign(u[np.abs(u) >= 50.0])
    assert d["u_limit_switches_per_s"] == pytest.approx(np.count_nonzero(np.diff(sides)) / 1.0)
    assert d["u_limit_switches_per_s"] > BANG_BANG_SWITCHES_PER_S and d["u_saturated"] > TRAP_FRACTION
    assert len(warnings) == 1 and "(bang-bang): lower the adaptation rates" in warnings[0]


def test_Ja_at_J_max(write_config):
    result, d, warnings = _run(write_config, {"gamma_theta_a = 10.0": "gamma_theta_a = 10.0\ngamma_Ja = 10.0\n"
                                                                      "J_max = 0.001"})
    assert d["Ja_at_J_max"] == pytest.approx(np.mean(result.valid(result.Ja)[:, 0] >= 0.001))
    assert d["Ja_at_J_max"] > TRAP_FRACTION
    assert warnings == [f"channel[0].adaptation: Ĵa of channel x at J_max = 0.001 in "
                        f"{100 * d['Ja_at_J_max']:.0f}% of periods: raise channel[0].adaptation.J_max "
                        f"or lower channel[0].adaptation.gamma_Ja"]


def test_b_hat_at_b_min(write_config):
    # θb starts on b_min = 0.1 and a fast rate holds it there
    result, d, warnings = _run(write_config, {**FLS_B, "theta0 = 0.6": "theta0 = 0.1",
                                              "gamma_theta_a = 10.0": "gamma_theta_a = 10.0\ngamma_theta_b = 100.0"})
    b_hat = result.valid(result.b_hat)[:, 0]
    assert d["b_hat_at_b_min"] == pytest.approx(np.mean(np.abs(b_hat) <= 0.1 * (1 + 1e-9)))
    assert d["b_hat_at_b_min"] > TRAP_FRACTION
    assert any(w.startswith("channel[0]: b̂ of channel x at b_min = 0.1 in") and "channel[0].b_min" in w
               for w in warnings)


def test_simulate_prints_the_traps_and_keeps_them_in_metrics(write_config, tmp_path):
    path = write_config(replace={"sets = 3\nlower_width": "sets = 3\ntheta_range = [-0.01, 0.01]\nlower_width"})
    proc = run_cli("simulate", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "| output | u saturated | θa at box |" in proc.stdout
    row = [line for line in proc.stdout.splitlines() if line.startswith("| x |")][-1]
    assert f"| {100 * m['diagnostics'][0]['theta_a_at_box']:.1f}% |" in row
    assert proc.stderr.splitlines() == [f"it3gen: warning: {w}" for w in m["warnings"]]
    assert "channel[0].fls_a: θa of channel x at its box [-0.01, 0.01]" in proc.stderr


# ---------------------------------------------------------------- a lost run


def test_a_lost_run_exits_1_names_the_channel_and_keeps_trace_and_metrics(write_config, tmp_path):
    path = write_config(replace={**FAST, **STUCK})
    proc = run_cli("simulate", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots")
    assert proc.returncode == 1
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    lost = m["lost"][0]
    assert lost["reason"] == "above_reference" and lost["rms_e_tail"] == m["rms_e_tail"][0]
    assert lost["rms_e_tail"] > lost["scale"] >= m["rms_r"][0]
    last = proc.stderr.splitlines()[-1]
    assert last.startswith(f"it3gen: error: {path}: channel x is lost: tail RMS error {lost['rms_e_tail']:.4g}")
    assert f"max(RMS of r, |e(0)|) = {lost['scale']:.4g}" in last and "trace and metrics kept" in last
    assert "Traceback" not in proc.stderr
    with open(tmp_path / "out" / "trace.csv") as f:
        assert len(list(csv.reader(f))) - 1 == 2000          # the whole run


def test_table1_warns_about_and_notes_every_lost_kind(write_config, tmp_path):
    """table1's result is the comparison: a lost kind is warned about and noted, the table still printed."""
    proc = run_cli("table1", str(write_config(replace={**FAST, **STUCK})), "--duration", "1", "--quiet",
                   "--out", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    results = json.loads((tmp_path / "out" / "table1.json").read_text())
    for kind in ("type1", "type2", "type3"):
        assert results[kind]["lost"][0]["reason"] == "above_reference"
        assert f"it3gen: warning: {kind}: channel x is lost: tail RMS error" in proc.stderr
        assert f"it3gen: warning: {kind}: channel[0]: u of channel x saturated" in proc.stderr
    assert "lost: type1 (x), type2 (x), type3 (x)" in proc.stdout and "| sqrt(sum e_x^2) |" in proc.stdout


def _with_error(result, error):
    """The run with the true y replaced by r + error (the criterion sees only y - r)."""
    y = result.r.copy()
    y[: result.steps, 0] += error
    return dataclasses.replace(result, y_true=y)


def test_a_growing_error_is_lost_a_settling_one_is_not(write_config):
    result = run(build_scenario(load_config(write_config(replace=FAST)), duration=2.0))
    assert lost_channels(result) == [None]
    t = result.t[: result.steps]
    scale = max(np.sqrt(np.mean(result.r[:, 0] ** 2)), 1e-3)
    # e^(3t): the last quarter's RMS is about e^1.5 = 4.5 times the quarter before's, below the scale
    growing = lost_channels(_with_error(result, 0.1 * scale * np.exp(3 * (t - 2))))[0]
    assert growing["reason"] == "growing"
    assert 2.0 < growing["rms_e_tail"] / growing["rms_e_previous_quarter"] < 5.0
    assert growing["rms_e_tail"] < growing["scale"]
    assert "channel x is lost: its error grows" in growing["message"]
    # e^(1.2t): 1.8 times the quarter before's, not lost; e^(-3t): settling, not lost
    assert lost_channels(_with_error(result, 0.1 * scale * np.exp(1.2 * (t - 2)))) == [None]
    assert lost_channels(_with_error(result, 0.5 * scale * np.exp(-3 * t))) == [None]
    # a growing error that stays tiny against the reference is not lost
    assert lost_channels(_with_error(result, 1e-3 * scale * np.exp(3 * (t - 2)))) == [None]


def test_growth_within_the_transient_is_not_judged(write_config):
    """MINIMAL_CONFIG's slowest pole is -5: 10 time constants are 2 s, so in a 2 s run the error may rise."""
    result = run(build_scenario(load_config(write_config()), duration=2.0))
    t = result.t[: result.steps]
    scale = max(np.sqrt(np.mean(result.r[:, 0] ** 2)), 1e-3)
    assert lost_channels(_with_error(result, 0.1 * scale * np.exp(3 * (t - 2)))) == [None]
    far = lost_channels(_with_error(result, 20 * scale * (t > 1.0)))[0]
    assert far["reason"] == "above_reference" and "10 times over" in far["message"]


def _hil_run(result):
    m = metrics(result)
    summary = {"target": "host", "mode": "lockstep", "frames": result.steps, "crc_errors": 0, "framing_errors": 0,
               "timeouts": 0, "max_latency_ms": 0.1, "closed_loop_rms_rel_diff": 0.0, "deadline_misses": 0,
               "watchdog_safe_outputs": 0, "stale_meas": 0, "stale_frames": 0, "board_rx_errors": 0, "metrics": m}
    return pipeline.HilRun(result, summary, result)


@pytest.mark.parametrize("stuck", [False, True])
def test_hil_exits_1_when_the_boards_run_is_lost(stuck, write_config, tmp_path, monkeypatch, capsys):
    path = write_config(replace={**FAST, **STUCK} if stuck else FAST)
    sc = build_scenario(load_config(path), duration=1.0)
    result = run(dataclasses.replace(sc, controller=HiddenState(sc.controller)))     # what a board shows
    monkeypatch.setattr(pipeline, "hil", lambda *args, **kw: _hil_run(result))
    code = cli.main(["hil", str(path), "--target", "host", "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    if stuck:
        assert code == 1
        assert err.splitlines()[-1].startswith("it3gen: error: the board's run is lost: channel x is lost: ")
        assert "u of channel x saturated" in err
    else:
        assert code == 0 and err == ""


@pytest.mark.slow
def test_hil_on_the_host_board_exits_1_when_lost_and_writes_strict_json(write_config, tmp_path):
    """The generated C on the host board, through the serial protocol (about 4 s: a build and 1000 frames)."""
    from test_fileio import strict_load
    path = write_config(replace={**FAST, **STUCK})
    proc = run_cli("hil", str(path), "--target", "host", "--duration", "1", "--out", str(tmp_path / "out"), "--quiet")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    hil = strict_load((tmp_path / "out" / "hil.json").read_text())
    lost = hil["metrics"]["lost"][0]
    assert lost["reason"] == "above_reference"
    assert proc.stderr.splitlines()[-1].startswith("it3gen: error: the board's run is lost: channel x is lost")
    # the board shows no ê: unknown, not NaN; its u sits on the limit (fixed point, within tolerance)
    assert hil["metrics"]["sqrt_sum_xtilde2"] == [[None, None]]
    assert hil["metrics"]["diagnostics"][0]["u_saturated"] > 0.9
    assert hil["metrics"]["diagnostics"][0]["theta_a_at_box"] is None
