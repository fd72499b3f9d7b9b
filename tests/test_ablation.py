"""The ablation: bias approximators, the linear controller, ``it3gen ablate`` and the paper's Table 1 beside ours."""

import json
import math
import re

import numpy as np
import pytest

from codegen import pipeline
from codegen.cli import main
from codegen.config import load_config
from codegen.controller import Controller, LinearController
from codegen.design import design
from codegen.errors import ConfigError
from codegen.lower import build_plan
from codegen.paper_table1 import EXAMPLES, PAPER
from codegen.simulate import build_scenario, run

from conftest import EXAMPLES as EXAMPLE_DIR, ROOT
from test_controller import WITH_B_FLS
from test_diagnostics import FAST, STUCK

VARIANT_NAMES = ["type3", "type2", "type1", "bias", "frozen", "linear"]


def _strict_json(path):
    """The file parsed as strict JSON: NaN or Infinity is an error."""
    def refuse(token):
        raise ValueError(f"{path}: not strict JSON: {token}")
    return json.loads(path.read_text(), parse_constant=refuse)


def test_bias_is_one_adaptive_constant_per_fls(write_config):
    """â = θ with a single consequent, moved by law (36) inside theta_range; b̂ = θb floored at b_min."""
    cfg = load_config(write_config(replace=WITH_B_FLS))
    ch, ad = cfg.channels[0], cfg.channels[0].adaptation
    ctrl = Controller(cfg, design(cfg), "bias")
    state = ctrl.initial_state()
    assert state[0].theta_a.shape == (1,) and state[0].theta_b.shape == (1,)
    assert state[0].theta_b[0] == ch.fls_b.theta0
    state[0].theta_a[:], state[0].theta_b[:] = 0.7, 1.0
    ref = np.array([0.1, 0.05, -0.2])
    u, new, diag = ctrl.step(state, np.array([0.13]), [ref])
    assert diag[0].a_hat == 0.7 and diag[0].b_hat == 1.0
    s = diag[0].s
    assert s != 0
    assert new[0].theta_a[0] == pytest.approx(0.7 + cfg.ts * ad.gamma_theta_a * s, rel=1e-12)       # (36)
    assert new[0].theta_b[0] == pytest.approx(1.0 + cfg.ts * ad.gamma_theta_b * s * u[0], rel=1e-12)
    # below the floor b̂ is held at b_min; the projection box theta_range holds θa as it holds the consequents
    low, high = ch.fls_a.theta_range
    state[0].theta_a[:], state[0].theta_b[:] = (high if s > 0 else low), ch.b_min / 2
    _, new, diag = ctrl.step(state, np.array([0.13]), [ref])
    assert diag[0].b_hat == ch.b_min
    assert new[0].theta_a[0] == state[0].theta_a[0]

    # in the loop: θ moves, and each period's â is the θ the period before left
    result = run(build_scenario(cfg, fls_kind="bias", duration=0.3))
    a_hat, theta = result.valid(result.a_hat)[:, 0], result.valid(result.theta_a_max_abs)[:, 0]
    np.testing.assert_allclose(np.abs(a_hat[1:]), theta[:-1], rtol=1e-12)
    assert np.ptp(theta) > 1e-3


def test_bias_is_refused_by_the_c_generator(write_config):
    """The bias and linear ablations are float reference only: a codegen path names the option."""
    cfg = load_config(write_config())
    for ctrl, key in ((Controller(cfg, design(cfg), "bias"), "--fls"), (LinearController(cfg, design(cfg)),
                                                                        "--controller")):
        with pytest.raises(ConfigError) as err:
            build_plan(ctrl, None, "ctl")
        assert err.value.key == key and "float reference only" in err.value.message


@pytest.mark.parametrize("with_b_fls", [False, True])
def test_linear_controller_is_the_exact_law(write_config, with_b_fls):
    """Every period: u = clip((r^(n) - Kc^T ê) / (b̂ + eps sgn b)), â = 0, u_s = 0, the observer (27), nothing
    adapts; b̂ the known b or fls_b.theta0."""
    replace = {"u_limit = 50.0": "u_limit = 1.0", **(WITH_B_FLS if with_b_fls else {})}
    cfg = load_config(write_config(replace=replace))
    scenario = build_scenario(cfg, duration=0.4, controller_kind="linear")
    des, ch = scenario.designs[0], cfg.channels[0]
    b_hat = ch.fls_b.theta0 if with_b_fls else ch.b
    initial = scenario.controller.initial_state()[0]
    checked = []

    def check(k, y, refs, before, after, u, diags):
        r, ehat = refs[0], before[0].ehat
        expected = min(max((r[-1] - des.Kc @ ehat) / (b_hat + ch.b_sign * ch.epsilon), -1.0), 1.0)
        assert u[0] == expected, k
        assert diags[0].a_hat == 0.0 and diags[0].u_s == 0.0 and diags[0].b_hat == b_hat
        np.testing.assert_array_equal(after[0].ehat, des.Ad @ ehat + des.Bd * (y[0] - r[0]))
        np.testing.assert_array_equal(after[0].theta_a, initial.theta_a)
        assert (after[0].Ja, after[0].Jb, after[0].delta) == (initial.Ja, initial.Jb, initial.delta)
        checked.append(abs(u[0]))

    result = run(scenario, on_step=check)
    assert result.diverged is None and len(checked) == scenario.n_steps
    assert max(checked) == 1.0 and min(checked) < 1.0          # the limits and the law both exercised


def _table_rows(stdout):
    return [line for line in stdout.splitlines() if line.startswith("| ") and not line.startswith("| variant")]


def test_ablate_prints_six_rows_and_writes_strict_json(write_config, tmp_path, capsys):
    assert main(["ablate", str(write_config()), "--duration", "0.4", "--quiet", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    rows = _table_rows(out)
    assert [row.split("|")[1].strip() for row in rows] == VARIANT_NAMES
    summary = _strict_json(tmp_path / "out" / "ablate.json")
    assert list(summary["variants"]) == VARIANT_NAMES
    for row, (name, entry) in zip(rows, summary["variants"].items()):
        cells = [c.strip() for c in row.split("|")[1:-1]]
        assert entry["status"] == "ok" and cells[-1] == "ok"
        assert cells[1] == f"{entry['rms_e_tail'][0]:.4g}" and cells[3] == f"{entry['sqrt_sum_u2'][0]:.5g}"
        assert entry["metrics"]["T"] == entry["T"] == pytest.approx(0.4)
    variants = summary["variants"]
    assert variants["linear"]["a_error_ratio"] == [1.0]                 # â = 0
    assert variants["linear"]["metrics"]["controller"] == "linear"
    assert variants["frozen"]["metrics"]["freeze_adaptation"] and variants["frozen"]["metrics"]["fls"] == "type3"
    assert len({v["sqrt_sum_e2"][0] for v in variants.values()}) == 6  # six different controllers
    assert (tmp_path / "out" / "ablate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ablate_reports_a_variant_that_cannot_run_and_exits_1(write_config, tmp_path, capsys):
    """type-1 averages the widths: (0.1 + 0.9) / 2 leaves -0.5 and 0.5 uncovered, the rest still runs."""
    path = write_config(replace={"lower_width = 0.4": "lower_width = 0.1", "upper_width = 0.8": "upper_width = 0.9"})
    assert main(["ablate", str(path), "--duration", "0.2", "--quiet", "--out", str(tmp_path / "out")]) == 1
    captured = capsys.readouterr()
    summary = _strict_json(tmp_path / "out" / "ablate.json")
    statuses = {name: entry["status"] for name, entry in summary["variants"].items()}
    assert statuses == {**dict.fromkeys(VARIANT_NAMES, "ok"), "type1": "failed"}
    assert summary["variants"]["type1"]["message"].startswith("channel[0].fls_a")
    type1_row = [row for row in _table_rows(captured.out) if row.startswith("| type1 |")][0]
    assert "| - | - |" in type1_row and "failed: channel[0].fls_a" in type1_row
    assert captured.err.splitlines()[-1].startswith("it3gen: error: type1: channel[0].fls_a")


def test_ablate_lost_variants_are_rows_not_failures(write_config, tmp_path, capsys):
    path = write_config(replace={**FAST, **STUCK})
    assert main(["ablate", str(path), "--duration", "1", "--quiet", "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    summary = _strict_json(tmp_path / "out" / "ablate.json")
    for name, entry in summary["variants"].items():
        assert entry["status"] == "lost" and entry["message"].startswith("channel x is lost")
        assert f"it3gen: warning: {name}: channel x is lost" in captured.err
        assert entry["u_saturated"][0] == entry["metrics"]["diagnostics"][0]["u_saturated"] > 0.5
    assert all(row.endswith("| lost: x (above_reference) |") for row in _table_rows(captured.out))


def test_simulate_options_refuse_what_the_linear_controller_has_not():
    for kwargs, key in (({"fls": "bias"}, "--fls"), ({"literal_law": True}, "--literal-law")):
        with pytest.raises(ConfigError) as err:
            pipeline.SimulateOptions(controller="linear", **kwargs)
        assert err.value.key == key


def test_table1_prints_the_papers_values_beside_ours():
    text, results = pipeline.table1(load_config(EXAMPLE_DIR / "inverted_pendulums.toml"), duration=0.05)
    lines = text.splitlines()
    header = [line for line in lines if line.startswith("| |")][0]
    assert header.endswith("| paper Type-1 | paper Type-2 | paper Type-3 |")
    row = [line for line in lines if line.startswith("| sqrt(sum e_x11^2) |")][0]
    ours = [f"{results[k]['sqrt_sum_e2'][0]:.5g}" for k in ("type1", "type2", "type3")]
    assert row == "| sqrt(sum e_x11^2) | " + " | ".join(ours) + " | 3.9922 | 3.9118 | 2.0147 |"
    assert "| sqrt(sum u_x21^2) |" in text and text.count("| 18171 | 18332 | 19041 |") == 1
    assert "| No. of MFs per input | 3 | 3 | 3 | 5 | 2 | 2 |" in lines
    assert "- T: the paper gives none" in text and "here T = 0.05 s" in text
    assert "gamma_theta_a: the paper's 5 ((64), line 474); here 500000" in text
    assert "previous results of type-1/type-2" in text and "[47]" in text


def test_table1_of_a_plant_outside_the_papers_table():
    text, _ = pipeline.table1(load_config(EXAMPLE_DIR / "dc_motor.toml"), duration=0.02)
    assert "paper Type-1" not in text and "Examples 3 (two_link_manipulator) and 4" in text


@pytest.mark.skipif(not (ROOT.parent / PAPER).exists(), reason="the paper is not beside the repository")
def test_paper_table1_data_is_the_printed_table():
    """Every figure, MF count and gain of codegen.paper_table1 on the line of the paper it cites."""
    text = (ROOT.parent / PAPER).read_text().splitlines()
    columns = {3: slice(0, 3), 4: slice(3, 6)}
    assert text[497].startswith("No. of MFs")
    for example in EXAMPLES.values():
        for figures, line in example.figures.values():
            printed = re.findall(r"\t([0-9.]+)", text[line - 1])
            assert tuple(printed[columns[example.number]]) == figures, line
        assert tuple(int(v) for v in text[497].split("\t")[1:])[columns[example.number]] == example.mfs
        for paper_value, where in example.gains.values():
            first, last = re.search(r"lines? (\d+)(?:-(\d+))?", where).groups()
            cited = " ".join(text[int(first) - 1: int(last or first)])
            assert any(math.isclose(paper_value, float(v)) for v in re.findall(r"= ([0-9.]+)", cited)), where


def test_ablate_config_errors_exit_2_before_any_run(write_config, tmp_path, capsys):
    assert main(["ablate", str(write_config()), "--seed", "-1", "--quiet", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("it3gen: error: --seed:")
    assert not (tmp_path / "out" / "ablate.json").exists()
