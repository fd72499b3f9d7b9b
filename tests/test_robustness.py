"""``it3gen sweep --classes``: the scenarios built from a config, the verdicts, the class table, the command.

The full class table of the examples is a sweep out of CI (the closing note of issue 10 gives its
command); here the classes of MINIMAL_CONFIG run at 0.5 s on one local worker.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from codegen import robustness as rb
from codegen.cli import main
from codegen.config import load_config
from codegen.design import design
from codegen.sweep import Run, point_config, result_row

from conftest import EXAMPLES

NOMINAL = rb.Nominal(y_range=[0.4], y_mean=[0.0], u_rms=[2.0], mean_frequency=[1.0], peak_rn=[0.2])


def _config(path, overrides=()):
    return point_config(path.read_text(), str(path), tuple(overrides), ())


def test_mismatch_scales_each_uncertain_parameter_one_at_a_time():
    """Every model parameter but the constants (gravity, the pendulums' anchors) at x0.5 and x1.5."""
    cfg = load_config(EXAMPLES / "inverted_pendulums.toml")
    cases = rb.scenarios(cfg, rb.Nominal([1.0] * 2, [0.0] * 2, [1.0] * 2, [1.0] * 2, [1.0] * 2), ("mismatch",))
    scaled = {case.overrides[0][0].split(".")[-1] for case in cases}
    assert scaled == {"M", "m", "l", "c", "k"}
    assert all(len(case.overrides) == 1 for case in cases) and len(cases) == 10
    m_cases = {case.label: float(case.overrides[0][1]) for case in cases if case.label.startswith("m ")}
    assert m_cases == {"m x0.5": pytest.approx(0.49), "m x1.5": pytest.approx(1.47)}
    held = rb.scenarios(cfg, rb.Nominal([1.0] * 2, [0.0] * 2, [1.0] * 2, [1.0] * 2, [1.0] * 2), ("mismatch",),
                        hold=("k",))
    assert len(held) == 8


def test_every_scenario_is_a_valid_config_of_its_class(write_config):
    """Each scenario's overrides parse into the config they say: noise, disturbance, poles, sines."""
    path = write_config()
    cfg = load_config(path)
    cases = {case.cls: case for case in rb.scenarios(cfg, NOMINAL)}
    assert set(cases) == set(rb.CLASSES)
    noisy = _config(path, [f"{k}={v}" for k, v in cases["noise"].overrides])
    assert noisy.plant.noise.std_of("position") == pytest.approx(rb.NOISE_SHARE * 0.4)
    disturbed = _config(path, [f"{k}={v}" for k, v in cases["disturbance"].overrides])
    assert disturbed.plant.disturbance.mean == pytest.approx(rb.DISTURBANCE_SHARE * 2.0)
    assert disturbed.plant.disturbance.variance == 0.0
    soft = _config(path, [f"{k}={v}" for k, v in cases["soft_poles"].overrides])
    assert [p.real for p in design(soft)[0].controller_poles] == pytest.approx([-5 / 3, -5 / 3])
    for factor in rb.SINE_FACTORS:
        ref = _config(path, [f"{k}={v}" for k, v in cases[f"sine{factor}"].overrides]).channels[0].reference
        assert ref.frequency == pytest.approx(factor * 1.0)
        # the amplitude is capped so that the peak of r^(n) is the nominal reference's
        assert ref.amplitude * ref.frequency ** 2 == pytest.approx(0.2)


def test_soft_poles_of_given_gains_divide_the_polynomial():
    """A channel given by Kc gets the gains of the polynomial whose roots are a third of its poles."""
    cfg = load_config(EXAMPLES / "two_link_manipulator.toml")
    (case,) = rb.scenarios(cfg, rb.Nominal([1.0] * 2, [0.0] * 2, [1.0] * 2, [1.0] * 2, [1.0] * 2), ("soft_poles",))
    path = EXAMPLES / "two_link_manipulator.toml"
    soft = _config(path, [f"{k}={v}" for k, v in case.overrides])
    for before, after in zip(design(cfg), design(soft)):
        np.testing.assert_allclose(sorted(p.real for p in after.controller_poles),
                                   sorted(p.real / 3 for p in before.controller_poles), rtol=1e-6)


def _row(case, variant, rms, status="ok"):
    run = Run(0, case.overrides, variant, 0, "", "", (), None)
    measured = {"rms_e_tail": rms, "sqrt_sum_e2": rms, "sqrt_sum_u2": rms, "diagnostics": [{"u_saturated": 0.0}],
                "lost": [{"message": "lost"} if status == "lost" else None]}
    return result_row(run, measured)


def test_verdicts_apply_each_class_criterion():
    mismatch = rb.ClassScenario("mismatch", "m x0.5", (("plant.params.m", "0.75"),))
    disturbance = rb.ClassScenario("disturbance", "d", (("plant.disturbance", "{}"),))
    lost = rb.ClassScenario("mismatch", "m x1.5", (("plant.params.m", "2.25"),))
    rows = [_row(mismatch, "type3", [1.2]), _row(mismatch, "frozen", [1.0]),
            _row(disturbance, "type3", [0.34]), _row(disturbance, "frozen", [1.0]),
            _row(lost, "type3", [0.1], "lost"), _row(lost, "frozen", [1.0])]
    table = rb.verdicts([mismatch, disturbance, lost], rows)
    assert [e["holds"] for e in table] == [True, False, False]
    assert table[0]["ratio"] == pytest.approx([1.2])
    assert table[1]["why"] == "ratio 0.34"
    assert table[2]["why"] == "adaptive run lost"
    failed = rb.verdicts([mismatch], [result_row(Run(0, mismatch.overrides, "type3", 0, "", "", (), None),
                                                 error="RuntimeError: boom")])
    assert not failed[0]["holds"] and "boom" in failed[0]["why"]


def test_sweep_classes_on_a_local_worker(write_config, tmp_path, capsys):
    """The command: the class table printed and written, classes.json with every run, exit 1 naming the
    scenarios that do not hold."""
    out = tmp_path / "out"
    code = main(["sweep", str(write_config()), "--classes", "noise,disturbance", "--duration", "0.5",
                 "--workers", "1", "--quiet", "--out", str(out)])
    captured = capsys.readouterr()
    document = json.loads((out / "classes.json").read_text())
    assert [s["class"] for s in document["scenarios"]] == ["noise", "disturbance"]
    assert len(document["runs"]) == 4 and all(r["status"] == "ok" for r in document["runs"])
    table = (out / "classes.md").read_text()
    assert table.count("\n") == 4 and table in captured.out
    failing = [s for s in document["scenarios"] if not s["holds"]]
    assert code == (1 if failing else 0)
    for s in failing:
        assert f"{s['class']} {s['scenario']}" in captured.err


def test_classes_usage_errors_are_one_line(write_config, tmp_path, capsys):
    path = str(write_config())
    for args in (["--classes", "nope"], ["--classes", "--vary", "plant.params.m=1,2"]):
        assert main(["sweep", path, *args, "--out", str(tmp_path / "out"), "--quiet"]) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_a_regulator_takes_its_sines_from_the_output_and_the_poles(write_config):
    """A reference that does not move: half the output's range, a tenth of the slowest controller pole."""
    path = write_config(replace={'kind = "sine"\namplitude = 0.2\nfrequency = 1.0': 'kind = "constant"\nvalue = 0.0',
                                 "duration = 2.0": "duration = 0.5"})
    cfg = load_config(path, ["plant.initial_state=[0.1, 0.0]"])
    nominal = rb.nominal_sizes(cfg)
    assert nominal.mean_frequency == [pytest.approx(0.5)] and nominal.peak_rn == [float("inf")]
    assert 0.1 <= nominal.y_range[0] < 0.2          # from 0.1 to 0, with the overshoot
    (case,) = rb.scenarios(cfg, nominal, ("sine3",))
    ref = _config(path, ["plant.initial_state=[0.1, 0.0]", *(f"{k}={v}" for k, v in case.overrides)]).channels[0].reference
    assert ref.amplitude == pytest.approx(nominal.y_range[0] / 2) and ref.frequency == pytest.approx(1.5)


def test_the_flexible_joint_holds_its_noise_disturbance_and_soft_pole_classes(tmp_path):
    """The fast subset of the examples' class table (the full one is a sweep out of CI): Example 2 adapting
    is within 1.25x frozen under 1 % output noise, and at least 3x better with a constant input
    disturbance or with its controller poles at a third."""
    from codegen.sweep import SweepOptions
    done = rb.run_classes(EXAMPLES / "flexible_joint.toml", tmp_path, SweepOptions(workers=2),
                          ("noise", "disturbance", "soft_poles"))
    assert [e["class"] for e in done.table] == ["noise", "disturbance", "soft_poles"]
    for entry in done.table:
        assert entry["holds"], entry
    ratios = {e["class"]: e["ratio"][0] for e in done.table}
    assert ratios["noise"] <= 1.25 and ratios["disturbance"] <= 1 / 3 and ratios["soft_poles"] <= 1 / 3


def test_soft_poles_keep_a_complex_pair_as_a_pair(write_config):
    """Controller poles given as a complex pair [re, im] go to a third as a pair, in the config's form."""
    path = write_config(replace={"controller_poles = [-5, -5]": "controller_poles = [[-6.0, 3.0]]"})
    (case,) = rb.scenarios(load_config(path), NOMINAL, ("soft_poles",))
    soft = _config(path, [f"{k}={v}" for k, v in case.overrides])
    assert sorted(design(soft)[0].controller_poles, key=lambda p: p.imag) == [pytest.approx(-2 - 1j),
                                                                              pytest.approx(-2 + 1j)]
