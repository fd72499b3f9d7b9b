"""Plants from equations and from Python: parsing, relative degree, channel checks, error messages."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from codegen.config import load_config, parse_config
from codegen.errors import ConfigError
from codegen.simulate import build_scenario

ROOT = Path(__file__).resolve().parent.parent

MOTOR = '''
ts = 0.001
duration = 1.0
[plant]
model = "equations"
states = ["theta", "omega", "i"]
inputs = ["volt"]
outputs = { theta = "theta" }
params = { J = 0.01, c = 0.1, K = 0.05, R = 1.0, L = 0.5, Fc = 0.02 }
rhs = ["omega", "(K*i - c*omega - Fc*tanh(omega/0.01))/J", "(volt - R*i - K*omega)/L"]
[[channel]]
name = "angle"
output = "theta"
input = "volt"
controller_poles = [-15, -15, -15]
observer_poles = [-60, -60, -60]
b = 10.0
[channel.fls_a]
inputs = [{ state = 1, scale = 2.0 }, { state = 2, scale = 4.0 }]
'''


def config_error(text: str, source: str = "<config>") -> ConfigError:
    import tomllib
    with pytest.raises(ConfigError) as info:
        parse_config(tomllib.loads(text), source)
    assert "\n" not in info.value.message
    return info.value


def parse(text: str):
    import tomllib
    return parse_config(tomllib.loads(text))


def test_motor_order_and_channel_state_from_the_model():
    cfg = parse(MOTOR)
    assert cfg.channels[0].order == 3                   # relative degree, not given
    plant = build_scenario(cfg).plant
    p = cfg.plant.params
    rng = np.random.default_rng(2)
    for _ in range(10):
        theta, omega, i = rng.uniform(-1, 1, 3)
        x = np.array([theta, omega, i])
        z = plant.channel_state(x, "theta", 0.0)
        omega_dot = (p["K"] * i - p["c"] * omega - p["Fc"] * np.tanh(omega / 0.01)) / p["J"]
        np.testing.assert_allclose(z, [theta, omega, omega_dot], rtol=1e-12, atol=1e-12)
        a, b = plant.true_functions(x, 0.0)["theta"]
        assert b == pytest.approx(p["K"] / (p["J"] * p["L"]))
        i_dot_free = (-p["R"] * i - p["K"] * omega) / p["L"]        # i' without the input
        sech2 = 1.0 / np.cosh(omega / 0.01) ** 2
        a_expected = (p["K"] * i_dot_free - p["c"] * omega_dot - p["Fc"] * sech2 / 0.01 * omega_dot) / p["J"]
        assert a == pytest.approx(a_expected, rel=1e-10, abs=1e-9)


def test_the_examples_as_equations_simulate():
    for name, order in (("dc_motor", 3), ("duffing", 2)):
        cfg = load_config(ROOT / "examples" / f"{name}.toml")
        assert cfg.plant.model == "equations" and cfg.channels[0].order == order


@pytest.mark.parametrize("rhs1, token", [
    ('"(K*i - c*omegaa)/J"', "'omegaa' is an unknown name"),
    ('"floor(omega)"', "'floor' is not a known function"),
    ('"omega.real"', "'omega.real' is not allowed"),
    ('"(lambda q: q)(omega)"', "'lambda q: q' is not a known function"),
    ('"lambda: 1"', "'lambda: 1' is not allowed"),
    ('"__import__(\'os\').system(\'true\')"', "\"__import__('os').system\" is not a known function"),
    ('"omega > 1"', "'omega > 1' is not allowed"),
    ('"omega[0]"', "'omega[0]' is not allowed"),
    ('"(K*i"', "not an expression"),
    ('"atan2(omega)"', "atan2 takes 2 arguments"),
    ('"min(omega, i, c=1)"', "only positional arguments"),
    ('"\'volt\'"', "\"'volt'\" is not a finite real number"),
    ('"True"', "'True' is not a finite real number"),
    ('"sin"', "'sin' is a function, called without arguments"),
    ("3", "expected an expression (a string)"),
])
def test_bad_expressions_name_key_and_token(rhs1, token):
    text = MOTOR.replace('"(K*i - c*omega - Fc*tanh(omega/0.01))/J"', rhs1)
    err = config_error(text)
    assert err.key == "plant.rhs[1]"
    assert token in err.message


def test_every_listed_function_parses():
    funcs = "sin(i)+cos(i)+tan(i)+asin(i/9)+acos(i/9)+atan(i)+atan2(i, 2)+sinh(i)+cosh(i)+tanh(i)" \
            "+exp(i)+log(2+i*i)+sqrt(4+i*i)+abs(i)+sign(i)+min(i, 1, 2)+max(i, -1)+2**i-+i"
    cfg = parse(MOTOR.replace('"(volt - R*i - K*omega)/L"', f'"volt/L + 0*({funcs})"'))
    assert cfg.channels[0].order == 3


def test_wrong_order_names_the_degree_and_the_input():
    err = config_error(MOTOR.replace('input = "volt"', 'input = "volt"\norder = 2'))
    assert err.key == "channel[0].order"
    assert err.message == ("the model gives order 3: input 'volt' first appears in derivative 3 of output 'theta' "
                           "(its relative degree); got 2 (leave order out to take the model's)")


def test_input_that_never_appears():
    text = MOTOR.replace('states = ["theta", "omega", "i"]', 'states = ["theta", "omega", "i", "z"]') \
                .replace('outputs = { theta = "theta" }', 'outputs = { theta = "theta", z = "z" }') \
                .replace('"(volt - R*i - K*omega)/L"]', '"(volt - R*i - K*omega)/L", "-z"]') \
                .replace('output = "theta"', 'output = "z"')
    err = config_error(text)
    assert err.key == "channel[0]"
    assert "input 'volt' does not appear in the first 4 derivatives of output 'z'" in err.message


def test_not_affine_in_the_input_and_output_with_feedthrough():
    err = config_error(MOTOR.replace('"(volt - R*i - K*omega)/L"', '"(volt**3 - R*i)/L"'))
    assert err.key == "channel[0]" and "not affine in input 'volt'" in err.message
    err = config_error(MOTOR.replace('outputs = { theta = "theta" }', 'outputs = { theta = "theta + volt" }'))
    assert err.key == "plant.outputs.theta" and "not of an input" in err.message


TWO_INPUTS = '''
[plant]
model = "equations"
states = ["x1", "v1", "x2", "v2"]
inputs = ["u1", "u2"]
outputs = { y1 = "x1", y2 = "x2" }
rhs = ["v1 + u2", "u1", "v2", "u2 - x1"]
[[channel]]
name = "a"
output = "y1"
input = "u1"
controller_poles = [-5, -5]
observer_poles = [-20, -20]
b = 1.0
[channel.fls_a]
inputs = [{ state = 0, scale = 1.0 }]
'''


def test_square_coupling_errors():
    err = config_error(TWO_INPUTS)
    assert err.key == "channel[0]"
    assert "input 'u2' appears in its derivative 1 before input 'u1'" in err.message
    one_channel = TWO_INPUTS.replace('"v1 + u2"', '"v1"')
    err = config_error(one_channel)
    assert err.key == "channel" and "no channel drives u2" in err.message
    second = one_channel + one_channel[one_channel.index("[[channel]]"):].replace('name = "a"', 'name = "b"')
    err = config_error(second)
    assert err.key == "channel[1].input" and "driven by two channels" in err.message


def test_more_outputs_than_inputs_unobserved_states():
    """A cart-pole: two outputs, one input; the angle channel leaves the cart unobserved."""
    text = '''
[plant]
model = "equations"
states = ["p", "v", "phi", "w"]
inputs = ["F"]
outputs = { cart = "p", angle = "phi" }
params = { g = 9.81, l = 0.5 }
rhs = ["v", "F", "w", "(g*sin(phi) - F*cos(phi))/l"]
initial_state = [0, 0, 0.1, 0]
[[channel]]
name = "pole"
output = "angle"
input = "F"
controller_poles = [-5, -5]
observer_poles = [-20, -20]
B
[channel.fls_a]
inputs = [{ state = 0, scale = 1.0 }]
'''
    err = config_error(text.replace("B\n", "") + "[channel.fls_b]\ninputs = [{ state = 0, scale = 1.0 }]\ntheta0 = 4.0\n")                            # b(x0) = -cos(0.1)/l < 0: fls_b's box is positive
    assert err.key == "channel[0].fls_b.theta_range"
    assert "the sign of b is wrong: the model's b(x0) = -1.99" in err.message
    cfg = parse(text.replace("B\n", "b = 0.5\n").replace('"(g*sin(phi) - F*cos(phi))/l"', '"(g*sin(phi) + F*cos(phi))/l"'))
    plant = build_scenario(cfg, duration=0.01).plant
    assert plant.output_names == ["angle"] and plant.unobserved_states == ["p", "v"]


def test_python_plant(tmp_path):
    (tmp_path / "robot.py").write_text(textwrap.dedent('''
        import casadi as ca
        from codegen.plant_model import PlantModel

        def make_plant(params):
            m = PlantModel(states=["x", "v"], inputs=["f"])
            m.rhs = {"x": m.x["v"], "v": (m.u["f"] - params["c"] * ca.tanh(m.x["v"])) / params["m"]}
            m.outputs = {"pos": m.x["x"]}
            m.initial_state = [0.2, 0.0]
            return m

        def broken(params):
            m = PlantModel(states=["x"], inputs=["f"])
            return undefined_name

        def wrong(params):
            return 42
    '''))
    base = MOTOR[MOTOR.index("[[channel]]"):].replace('output = "theta"', 'output = "pos"') \
        .replace('input = "volt"', 'input = "f"').replace("[-15, -15, -15]", "[-5, -5]") \
        .replace("[-60, -60, -60]", "[-20, -20]").replace("b = 10.0", "b = 0.5") \
        .replace(', { state = 2, scale = 4.0 }', '')
    config = tmp_path / "robot.toml"
    config.write_text('[plant]\nmodel = "robot.py:make_plant"\nparams = { m = 2.0, c = 0.3 }\n' + base)
    cfg = load_config(config)
    assert cfg.channels[0].order == 2 and len(cfg.plant.fingerprint) == 64
    plant = build_scenario(cfg, duration=0.01).plant
    assert plant.true_functions(np.array([0.0, 0.5]), 0.0)["pos"] == pytest.approx((-0.3 * np.tanh(0.5) / 2, 0.5))
    np.testing.assert_array_equal(plant.x0, [0.2, 0.0])

    for model, message in (("robot.py:broken", "robot.py:14: NameError: name 'undefined_name' is not defined"),
                           ("robot.py:wrong", "robot.py:wrong returned int, expected a codegen.plant_model.PlantModel"),
                           ("robot.py:nothing", "robot.py has no function 'nothing'"),
                           ("missing.py:make_plant", "cannot read the plant file missing.py: No such file or directory")):
        config.write_text(f'[plant]\nmodel = "{model}"\nparams = {{ m = 2.0, c = 0.3 }}\n' + base)
        with pytest.raises(ConfigError) as info:
            load_config(config)
        assert (info.value.key, info.value.message, info.value.source) == ("plant.model", message, str(config))
    (tmp_path / "bad.py").write_text("def make_plant(params):\n    return (\n")
    config.write_text('[plant]\nmodel = "bad.py:make_plant"\n' + base)
    with pytest.raises(ConfigError) as info:
        load_config(config)
    assert info.value.message.startswith("bad.py:2: SyntaxError")


def test_equations_table_errors():
    for old, new, key in (('states = ["theta", "omega", "i"]', 'states = ["theta", "omega", "omega"]', "plant.states"),
                          ('states = ["theta", "omega", "i"]', 'states = ["theta", "omega", "sin"]', "plant.states[2]"),
                          ('inputs = ["volt"]', 'inputs = ["i"]', "plant"),
                          ('"(volt - R*i - K*omega)/L"]', '"(volt - R*i - K*omega)/L", "0"]', "plant.rhs"),
                          ("J = 0.01,", "J = 'heavy',", "plant.params.J"),
                          ('outputs = { theta = "theta" }', "outputs = {}", "plant.outputs"),
                          ('model = "equations"', 'model = "equation"', "plant.model")):
        assert config_error(MOTOR.replace(old, new)).key == key, (old, new)


def test_set_overrides_on_the_command_line(tmp_path, capsys):
    from codegen.cli import main
    config = tmp_path / "motor.toml"
    config.write_text(MOTOR)
    assert main(["check", str(config), "--set", "plant.params.J=0.02"]) == 0
    assert "b(x0) = 5," in capsys.readouterr().out          # K / (J L) with J doubled
    for bad, message in ((["--set", "plant.params.J=heavy"], "--set: plant.params.J: 'heavy' is not a TOML value"),
                         (["--set", "plant.substeps=0"], "plant.substeps: must be >= 1"),
                         (["--set", "channel[3].b=1"], "--set: channel[3].b: channel has no element 3"),
                         (["--set", "novalue"], "--set: expected KEY=VALUE")):
        assert main(["check", str(config), *bad]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and message in err, err

CART_POLE = '''
ts = 0.001
duration = 4.0
[plant]
model = "equations"
states = ["p", "v", "phi", "w"]
inputs = ["F"]
outputs = { angle = "phi" }
params = { g = 9.81, l = 0.5 }
rhs = ["v", "F", "w", "(g*sin(phi) - F*cos(phi))/l"]
initial_state = [0, 0, 0.1, 0]
[[channel]]
name = "pole"
output = "angle"
input = "F"
controller_poles = [-5, -5]
observer_poles = [-30, -30]
b = -2.0
u_limit = 50.0
[channel.fls_a]
inputs = [{ state = 0, scale = 0.5 }, { state = 1, scale = 2.0 }]
[channel.adaptation]
gamma_theta_a = 100.0
'''


def test_simulate_names_an_unobserved_state_that_drifts(tmp_path):
    """Holding the pendulum up leaves the cart with a velocity: its position drifts, and simulate says so."""
    config = tmp_path / "cart_pole.toml"
    config.write_text(CART_POLE)
    out = subprocess.run([sys.executable, "-m", "codegen", "simulate", str(config), "--out", str(tmp_path / "o"),
                          "--quiet", "--no-plots"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    import json
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    drift = m["unobserved_states"]
    assert set(drift) == {"p", "v"}
    assert drift["p"]["drifting"] and not drift["v"]["drifting"]
    assert drift["p"]["tail_rate"] == pytest.approx(drift["v"]["final"], rel=0.05)    # p' = v, settled
    assert "state p, which no channel observes, drifts" in out.stderr
    header = (tmp_path / "o" / "trace.csv").read_text().splitlines()[0].split(",")
    assert {"plant[p]", "plant[v]", "plant[phi]", "plant[w]"} <= set(header)
