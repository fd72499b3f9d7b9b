"""The two examples that are not the paper's, written as equations, through the whole chain:
check, simulate, generate, verify and HIL on the emulated STM32F1."""

import json

import pytest

from conftest import EXAMPLES, run_cli

OWN = ["dc_motor", "duffing"]
ORDERS = {"dc_motor": 3, "duffing": 2}
MODEL_B = {"dc_motor": 10.0, "duffing": -2.0}          # K / (J L); k of the inverting amplifier


@pytest.mark.parametrize("name", OWN)
def test_check_derives_the_order_and_prints_the_model_gain(name, capsys):
    from codegen.cli import main
    assert main(["check", str(EXAMPLES / f"{name}.toml")]) == 0
    text = capsys.readouterr().out
    assert f"order {ORDERS[name]}, output" in text and f"b(x0) = {MODEL_B[name]:g}," in text
    assert main(["check", str(EXAMPLES / f"{name}.toml"), "--json"]) == 0
    design = json.loads(capsys.readouterr().out)
    assert design["plant"]["relative_degree"] == {design["channels"][0]["output"]: ORDERS[name]}
    assert design["channels"][0]["model_b_x0"] == pytest.approx(MODEL_B[name])


@pytest.mark.slow
@pytest.mark.parametrize("name", OWN)
def test_simulate_tracks(name, tmp_path):
    """The full design run: the tail error is a small fraction of the reference."""
    proc = run_cli("simulate", str(EXAMPLES / f"{name}.toml"), "--out", str(tmp_path), "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["converged"] == [True] and m["lost"] == [None]
    assert m["warnings"] == []                      # no tuning trap: the examples are ones to learn from
    assert m["rms_e_tail"][0] < 0.02 * m["rms_r"][0]
    header = (tmp_path / "trace.csv").read_text().splitlines()[0].split(",")
    channel = m["outputs"][0]
    assert [f"x[{channel}][{j}]" for j in range(ORDERS[name])] == [h for h in header if h.startswith(f"x[{channel}]")]


@pytest.mark.slow
@pytest.mark.parametrize("name", OWN)
def test_generate_and_verify(name, tmp_path):
    proc = run_cli("generate", str(EXAMPLES / f"{name}.toml"), "--out", str(tmp_path / "gen"), "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "gen" / "ctl_controller.c").exists()
    proc = run_cli("verify", str(EXAMPLES / f"{name}.toml"), "--duration", "2", "--out", str(tmp_path / "v"),
                   "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert summary["passed"] and summary["u_max_err_rel"] <= 1e-3 and summary["overflow_count"] == 0
    assert summary["closed_loop_rms_rel_diff"] <= 0.02


@pytest.mark.slow
@pytest.mark.emulator
@pytest.mark.parametrize("name", OWN)
def test_hil_on_the_emulated_stm32f1(name, tmp_path):
    proc = run_cli("hil", str(EXAMPLES / f"{name}.toml"), "--target", "qemu-stm32f1", "--duration", "2",
                   "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    hil = json.loads((tmp_path / "hil.json").read_text())
    assert hil["frames"] >= 2000 and hil["crc_errors"] == 0 and hil["timeouts"] == 0
    assert hil["overflow_count"] == 0
    assert hil["closed_loop_rms_rel_diff"] <= 0.02
