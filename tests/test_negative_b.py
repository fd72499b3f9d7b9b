"""Input gains of known negative sign: config, the float reference's mirror symmetry, the C against it.

The plant is a Duffing oscillator ``x'' = -0.2 x' - x - x^3 + k u`` (an
equations plant). With ``k = -2`` and a controller with ``b = -2`` (or an
fls_b box on the negative side) the closed loop is the mirror image of
``k = 2``, ``b = 2``: the same trajectory with ``u`` negated, step by step and
exactly in floating point, because every law is odd in (b, b̂, θb, u)
(docs/design.md, "Sign of b").
"""

import json

import numpy as np
import pytest

from codegen import pipeline
from codegen.cli import main
from codegen.config import load_config
from codegen.errors import ConfigError
from codegen.pipeline import CodegenOptions
from codegen.simulate import build_scenario, run
from codegen.verify import TOLERANCES

DUFFING = """\
ts = 0.001
duration = 2.0

[plant]
model = "equations"
states = ["x", "v"]
inputs = ["u"]
outputs = { y = "x" }
params = { k = -2.0 }
rhs = ["v", "-0.2*v - x - x**3 + k*u"]
initial_state = [0.3, 0.0]

[[channel]]
name = "y"
output = "y"
input = "u"
controller_poles = [-5, -5]
observer_poles = [-20, -20]
b = -2.0
u_limit = 50.0

[channel.reference]
kind = "sine"
amplitude = 0.2
frequency = 1.0

[channel.fls_a]
inputs = [{ state = 0, scale = 0.5 }, { state = 1, scale = 0.5 }]
sets = 3

[channel.adaptation]
gamma_theta_a = 10.0
gamma_Ja = 0.1
gamma_delta = 0.1
"""
POSITIVE = {"k = -2.0": "k = 2.0", "b = -2.0": "b = 2.0"}


def fls_b(box: str | None, theta0: str = "") -> dict:
    """Replacements of DUFFING: b estimated by an fls_b with theta_range ``box`` (None: not given)."""
    box_line = "" if box is None else f"theta_range = {box}"
    return {"b = -2.0\n": "b_min = 0.3\n", "[channel.adaptation]\n": f"""[channel.fls_b]
inputs = [{{ state = 0, scale = 0.5 }}]
sets = 3
{theta0}
{box_line}

[channel.adaptation]
gamma_theta_b = 50.0
gamma_Jb = 5.0
"""}


def write(write_config, *replacements: dict, name: str = "duffing.toml"):
    text = DUFFING
    for replace in replacements:
        for old, new in replace.items():
            assert old in text, f"test bug: {old!r} not in config"
            text = text.replace(old, new)
    return write_config(text, name=name)


# ---------------------------------------------------------------- config


@pytest.mark.parametrize("replace, key, message", [
    ({"b = -2.0": "b = 0"}, "channel[0].b", "b = 0: the input does not act on the output"),
    ({"b = -2.0": "b = 0.0"}, "channel[0].b", "b = 0: the input does not act on the output"),
    (fls_b("[-2.0, 3.0]"), "channel[0].fls_b.theta_range", "the sign of b must be known: give a range on one side of 0"),
    (fls_b("4.0"), "channel[0].fls_b.theta_range", "the sign of b must be known"),    # [-4, 4]
    (fls_b("[-5.0, -0.5]", "theta0 = 1.0"), "channel[0].fls_b.theta0", "outside [-5, -0.5]"),
    (fls_b("[-0.2, 0.0]"), "channel[0].fls_b.theta_range", "no part beyond b_min = 0.3"),
    (fls_b(None, "theta0 = 0.0"), "channel[0].fls_b.theta0", "no sign of b"),
], ids=["b0", "b0.0", "straddle", "symmetric", "theta0-side", "within-b_min", "theta0-zero"])
def test_sign_errors_name_the_key(write_config, capsys, replace, key, message):
    path = write(write_config, replace)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == key and message in info.value.message
    assert main(["check", str(path)]) == 2                      # one line naming the file and the key
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and key in err[0]


@pytest.mark.parametrize("replace, sign, box, theta0", [
    ({}, -1, None, None),
    (POSITIVE, 1, None, None),
    (fls_b("[-5.0, -0.5]"), -1, (-5.0, -0.5), -1.0),          # theta0: -1 is in the box
    (fls_b("[-5.0, -2.0]"), -1, (-5.0, -2.0), -2.0),          # the box's value nearest -1
    (fls_b("[-0.8, 0.0]"), -1, (-0.8, -0.3), -0.8),           # cut at -b_min, nearest -1
    (fls_b(None, "theta0 = -0.7"), -1, (-1e3, -0.3), -0.7),   # a negative theta0 alone: the negative box
    ({**fls_b("[0.0, 4.0]"), "k = -2.0": "k = 2.0"}, 1, (0.3, 4.0), 1.0),    # cut at b_min
    ({**fls_b("[2.0, 4.0]"), "k = -2.0": "k = 2.0"}, 1, (2.0, 4.0), 2.0),    # the box's value nearest 1
], ids=["known-", "known+", "box-", "box-nearest", "box-cut", "theta0-", "box+cut", "box+nearest"])
def test_the_sign_and_box_of_b(write_config, replace, sign, box, theta0):
    ch = load_config(write(write_config, replace)).channels[0]
    assert ch.b_sign == sign
    if box is not None:
        assert ch.fls_b.theta_range == box and ch.fls_b.theta0 == theta0


def test_check_prints_the_sign(write_config, capsys):
    assert main(["check", str(write(write_config))]) == 0
    assert "b = -2 known" in capsys.readouterr().out
    assert main(["check", str(write(write_config, fls_b("[-5.0, -0.5]")))]) == 0
    assert "b estimated, sign -" in capsys.readouterr().out
    assert main(["check", str(write(write_config, POSITIVE))]) == 0
    assert "b = 2 known" in capsys.readouterr().out


# ---------------------------------------------------------------- the float reference


@pytest.mark.parametrize("case", ["known", "fls_b"])
def test_negative_b_is_the_mirror_image_of_positive_b(write_config, case):
    """b = -2 on the plant with k = -2 gives u = -(u of b = 2 on k = 2), step by step, exactly."""
    if case == "known":
        pos, neg = POSITIVE, {}
    else:
        pos, neg = {**fls_b("[0.5, 5.0]"), "k = -2.0": "k = 2.0"}, fls_b("[-5.0, -0.5]")
    res_p = run(build_scenario(load_config(write(write_config, pos, name="pos.toml"))))
    res_n = run(build_scenario(load_config(write(write_config, neg, name="neg.toml"))))
    assert res_p.diverged is None and res_n.diverged is None and res_n.steps == res_p.steps == 2000
    np.testing.assert_array_equal(res_n.u, -res_p.u)
    np.testing.assert_array_equal(res_n.y, res_p.y)
    np.testing.assert_array_equal(res_n.b_hat, -res_p.b_hat)
    np.testing.assert_array_equal(res_n.u_s, res_p.u_s)
    st_p, st_n = res_p.final_state[0], res_n.final_state[0]
    np.testing.assert_array_equal(st_n.theta_a, st_p.theta_a)
    assert (st_n.Ja, st_n.Jb, st_n.delta) == (st_p.Ja, st_p.Jb, st_p.delta) and st_p.Ja > 0
    u = res_p.u[:, 0]
    assert np.max(np.abs(u)) > 0.5 and np.min(u) < 0 < np.max(u)      # a real transient, both signs of u
    if case == "fls_b":
        np.testing.assert_array_equal(st_n.theta_b, -st_p.theta_b)
        assert st_p.Jb > 0 and np.ptp(res_p.b_hat) > 0.01                 # b̂ adapted
        assert np.all(res_n.b_hat <= -0.3)
    # and the loop tracks: the last second's error is small against the amplitude 0.2
    e = (res_n.y - res_n.r)[-1000:, 0]
    assert np.sqrt(np.mean(e ** 2)) < 0.02


# ---------------------------------------------------------------- the C against the float reference


@pytest.mark.parametrize("numeric, fls_eval", [("fixed", "sparse"), ("float", "sparse"),
                                               pytest.param("fixed", "dense", marks=pytest.mark.slow),
                                               pytest.param("float", "dense", marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", ["known", "fls_b"])
def test_verify_with_negative_b(write_config, tmp_path, case, numeric, fls_eval):
    """it3gen verify (2 s): the C within the fixed tolerances, open and closed loop, no overflow."""
    config = load_config(write(write_config, {} if case == "known" else fls_b("[-5.0, -0.5]")))
    summary = pipeline.verify(config, tmp_path / "out", CodegenOptions(numeric=numeric, fls_eval=fls_eval))
    tol = TOLERANCES[numeric]
    assert summary["passed"]
    assert summary["u_max_err_rel"] <= tol["u_max_err_rel"] and summary["overflow_count"] == 0
    assert summary["closed_loop_rms_rel_diff"] <= tol["closed_loop_rms_rel_diff"]
    assert summary["open_loop"]["u_ref_max"][0] > 0.5
    signals = {s["signal"]: s for s in json.loads((tmp_path / "out" / "generated" / "plan.json").read_text())["signals"]}
    c_code = (tmp_path / "out" / "generated" / "ctl_controller.c").read_text()
    if case == "known":
        assert "u = (..) / (b - eps), b = -2 known" in c_code
        assert ("1/(b - epsilon) = -0.499750125" if numeric == "fixed" else "- 4.997501249e-01f * v_c0_numerator") in c_code
        return
    # b̂ in [-5, -b_min]; |b̂| + eps in [b_min + eps, 5 + eps]: the reciprocal of a positive number
    eps = config.channels[0].epsilon
    assert signals["c0_b_hat"]["range"] == 5.0 and signals["c0_b_hat_abs"]["range"] == 5.0
    assert signals["c0_b_den"]["range"] == 5.0 + eps and signals["c0_b_den_inv"]["range"] == 1.0 / (0.3 + eps)
    assert summary["open_loop"]["state_max_err_rel"]["c0_theta_b"] <= tol["u_max_err_rel"]
