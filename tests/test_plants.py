"""Plant models: dynamics against independent numpy ODEs, channel states, disturbance, errors."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from codegen.config import read_plant
from codegen.errors import ConfigError
from codegen.plants import PLANT_MODELS, Plant, make_plant, read_disturbance

TS = 0.001


# --- independent plain-numpy dynamics, x' = f(t, x, w), w = u + d ------------------------

def robot_f(t, x, w, p):
    pos, v = x
    return [v, (w[0] - p["c_v"] * v - p["F_c"] * np.tanh(v / p["v_s"])) / p["m"]]


def flexible_f(t, x, w, p):
    x1, x2, x3, x4 = x
    kg = p["varrho"] * p["g"] * p["aleph"] / p["I"]
    return [x2, -kg * np.sin(x1) - p["rho"] / p["I"] * (x1 - x3),
            x4, p["rho"] / p["mu"] * (x1 - x3) + w[0] / p["mu"]]


def manipulator_matrices(q2, p):
    de = np.radians(p["delta_e"])
    a1 = p["I1"] + p["m1"] * p["lc1"] ** 2 + p["Ie"] + p["me"] * p["lce"] ** 2 + p["me"] * p["l1"] ** 2
    a2 = p["Ie"] + p["me"] * p["lce"] ** 2
    a3 = p["me"] * p["l1"] * p["lce"] * np.cos(de)
    a4 = p["me"] * p["l1"] * p["lce"] * np.sin(de)
    H = np.array([[a1 + 2 * a3 * np.cos(q2) + 2 * a4 * np.sin(q2), a2 + a3 * np.cos(q2) + a4 * np.sin(q2)],
                  [a2 + a3 * np.cos(q2) + a4 * np.sin(q2), a2]])
    return H, a3 * np.sin(q2) - a4 * np.cos(q2)


def manipulator_f(t, x, w, p):
    q1, dq1, q2, dq2 = x
    H, h = manipulator_matrices(q2, p)
    rhs = np.array([w[0] + h * dq2 * dq1 + h * (dq2 + dq1) * dq2, w[1] - h * dq1 ** 2])
    ddq = np.linalg.solve(H, rhs)
    return [dq1, ddq[0], dq2, ddq[1]]


def pendulums_f(t, x, w, p):
    x11, x12, x21, x22 = x
    cl, cml2 = p["c"] * p["l"], p["c"] * p["m"] * p["l"] ** 2
    phi, xa, xb = np.sin(p["w"] * t), np.sin(p["w1"] * t), np.sin(p["w2"] * t) + p["L"]
    s = p["k"] * (phi - cl) / cml2
    a1 = p["g"] / cl * x11 - p["m"] / p["M"] * x12 ** 2 * np.sin(x11) + s * (-phi * x11 + phi * x21 - xa + xb)
    a2 = p["g"] / cl * x21 - p["m"] / p["M"] * x22 ** 2 * np.sin(x21) + s * (-phi * x21 + phi * x11 + xa - xb)
    return [x12, a1 + w[0] / cml2, x22, a2 + w[1] / cml2]


REFERENCE_ODES = {
    "stepper_robot": (robot_f, [0.1, 0.3]),
    "flexible_joint": (flexible_f, [0.3, -0.2, 0.1, 0.4]),
    "two_link_manipulator": (manipulator_f, [0.5, 0.4, -0.5, -0.3]),
    "inverted_pendulums": (pendulums_f, [0.2, 0.1, -0.2, 0.05]),
}


def plant(name, disturbance=None, seed=0, **kw):
    args = dict(params={}, initial_state=None, ts=TS, substeps=4)
    args.update(kw)
    spec = read_disturbance({"seed": seed, **(disturbance or {})}, "disturbance", PLANT_MODELS[name].input_names)
    return make_plant(name, **args, disturbance=spec)


@pytest.mark.parametrize("name", sorted(PLANT_MODELS))
@pytest.mark.parametrize("u_value", [0.0, 0.7])
def test_step_matches_solve_ivp(name, u_value):
    f, x_start = REFERENCE_ODES[name]
    pl = plant(name)
    u = np.full(len(pl.input_names), u_value)
    k0, n = 300, 200                                       # start at t = 0.3 s (time-varying models)
    x = np.array(x_start)
    for k in range(k0, k0 + n):
        x = pl.step(x, u, k)
    sol = solve_ivp(lambda t, y: f(t, y, u, pl.params), (k0 * TS, (k0 + n) * TS), x_start,
                    method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x, sol.y[:, -1], rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", sorted(PLANT_MODELS))
def test_disturbance_enters_with_the_input(name):
    pl = plant(name, disturbance={"kind": "sine", "amplitude": 0.4, "frequency": 3.0, "phase": 0.2})
    clean = plant(name)
    u = np.linspace(0.2, -0.3, len(pl.input_names))
    x = pl.x0 + 0.1
    for k in (0, 7, 1500):
        np.testing.assert_allclose(pl.step(x, u, k), clean.step(x, u + pl.disturbance(k), k), atol=1e-14)


@pytest.mark.parametrize("name", sorted(PLANT_MODELS))
def test_channel_states_and_true_functions(name):
    """Along a trajectory: d/dt z_j = z_{j+1} and d/dt z_n = a + b (u + d), by central differences."""
    pl = plant(name, disturbance={"kind": "sine", "amplitude": 0.2, "frequency": 0.0, "phase": math.pi / 2})
    u = np.linspace(0.5, -0.3, len(pl.input_names))     # constant u and d: smooth trajectory
    d = pl.disturbance(0)
    assert np.allclose(d, 0.2)
    _, x = REFERENCE_ODES[name]
    xs = [np.array(x)]
    for k in range(400):
        xs.append(pl.step(xs[-1], u, k))
    for i, out in enumerate(pl.output_names):
        n = pl.relative_degree[out]
        z = np.array([pl.channel_state(xk, out, k * TS) for k, xk in enumerate(xs)])
        assert z.shape == (len(xs), n)
        np.testing.assert_allclose(z[:, 0], [pl.outputs(xk)[i] for xk in xs], atol=1e-15)
        dz = (z[2:] - z[:-2]) / (2 * TS)
        scale = 1.0 + np.max(np.abs(dz), axis=0)
        np.testing.assert_allclose(dz[:, :-1], z[1:-1, 1:], rtol=0, atol=1e-5 * scale[:-1].max())
        ab = [pl.true_functions(xk, k * TS, u=u, d=d)[out] for k, xk in enumerate(xs[1:-1], start=1)]
        model = np.array([a + b * (u[i] + d[i]) for a, b in ab])
        np.testing.assert_allclose(dz[:, -1], model, rtol=0, atol=1e-5 * scale[-1])


def test_flexible_joint_a_matches_printed_52():
    """(52) with J = mu agrees with a(z) derived from (51), (53)."""
    pl = plant("flexible_joint", params={"mu": 1.5, "rho": 3.0})
    p = pl.params
    kg = p["varrho"] * p["g"] * p["aleph"] / p["I"]
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform(-1, 1, 4)
        z = pl.channel_state(x, "link", 0.0)
        a52 = (-(kg * np.cos(z[0]) + p["rho"] / p["I"] + p["rho"] / p["mu"]) * z[2]
               + kg * (z[1] ** 2 - p["rho"] / p["mu"]) * np.sin(z[0]))
        a, b = pl.true_functions(x, 0.0)["link"]
        assert a == pytest.approx(a52, abs=1e-12)
        assert b == pytest.approx(p["rho"] / (p["I"] * p["mu"]))
    assert plant("flexible_joint").true_functions(x, 0.0)["link"][1] == pytest.approx(1.0)   # (54)


def test_manipulator_conserves_energy_and_b_per_60():
    pl = plant("two_link_manipulator")
    p = pl.params

    def energy(x):
        H, _ = manipulator_matrices(x[2], p)
        qd = np.array([x[1], x[3]])
        return 0.5 * qd @ H @ qd

    x = np.array([0.3, 1.5, -0.4, -2.0])
    e0 = energy(x)
    for k in range(1000):
        x = pl.step(x, np.zeros(2), k)
    assert energy(x) == pytest.approx(e0, rel=1e-8)
    H, _ = manipulator_matrices(x[2], p)
    det = np.linalg.det(H)
    tf = pl.true_functions(x, 0.0)
    assert tf["q1"][1] == pytest.approx(H[1, 1] / det)
    assert tf["q2"][1] == pytest.approx(H[0, 0] / det)
    # a1 contains the coupling from tau2 + d2: -H12 (tau2 + d2) / det
    a_u = pl.true_functions(x, 0.0, u=[0.0, 0.5], d=[0.0, 0.25])["q1"][0]
    assert a_u - tf["q1"][0] == pytest.approx(-H[0, 1] * 0.75 / det)


def test_api_and_defaults():
    expected_x0 = {"stepper_robot": [0, 0], "flexible_joint": [0, 0, 0, 0],
                   "two_link_manipulator": [0.5, 0, -0.5, 0], "inverted_pendulums": [0.2, 0, -0.2, 0]}
    for name, builtin in PLANT_MODELS.items():
        pl = plant(name)
        assert isinstance(pl, Plant) and pl.name == name
        np.testing.assert_array_equal(pl.x0, expected_x0[name])
        assert pl.params == {key: p.default for key, p in builtin.param_schema.items()} and pl.ts == TS
        assert [(ch.output, ch.input) for ch in pl.channels] == list(builtin.pairs)
        assert pl.unobserved_states == []
        assert set(pl.relative_degree) == set(pl.output_names)
        assert len(pl.input_names) == len(pl.output_names)
        desc = pl.describe()
        assert desc["name"] == name and desc["state_names"] == pl.state_names
        assert desc["params"] == pl.params
        assert pl.outputs(pl.x0).shape == (len(pl.output_names),)
    assert plant("flexible_joint").relative_degree == {"link": 4}
    assert plant("stepper_robot", params={"m": 2}).params["m"] == 2.0
    assert plant("inverted_pendulums").params["k"] == 1.0


def test_disturbance_determinism_and_statistics():
    spec = {"kind": "gaussian", "variance": 0.1}
    a, b, c = (plant("two_link_manipulator", disturbance=spec, seed=s) for s in (3, 3, 4))
    seq_a = np.array([a.disturbance(k) for k in range(10000)])
    order = np.random.default_rng(0).permutation(10000)
    seq_b = np.empty_like(seq_a)
    for k in order:                                       # call history does not matter
        seq_b[k] = b.disturbance(k)
    np.testing.assert_array_equal(seq_a, seq_b)
    assert not np.allclose(seq_a, np.array([c.disturbance(k) for k in range(10000)]))
    n = seq_a.size
    assert abs(seq_a.mean()) < 5 * math.sqrt(0.1 / n)
    assert abs(seq_a.var() - 0.1) < 5 * 0.1 * math.sqrt(2 / n)
    assert abs(np.corrcoef(seq_a[:, 0], seq_a[:, 1])[0, 1]) < 5 / math.sqrt(n / 2)
    one = plant("two_link_manipulator", disturbance={**spec, "mean": 1.0, "inputs": ["tau2"]}, seed=3)
    d = np.array([one.disturbance(k) for k in range(2000)])
    assert np.all(d[:, 0] == 0) and abs(d[:, 1].mean() - 1.0) < 0.05
    sine = plant("stepper_robot", disturbance={"kind": "sine", "amplitude": 0.5, "frequency": 2.0, "phase": 0.1})
    for k in (0, 5, 3001):
        assert sine.disturbance(k)[0] == pytest.approx(0.5 * math.sin(2.0 * k * TS + 0.1))
    assert np.all(plant("stepper_robot").disturbance(12) == 0)


@pytest.mark.parametrize("kwargs, key", [
    ({"name": "segway"}, "model"),
    ({"params": {"mass": 1.0}}, "params.mass"),
    ({"params": {"m": 0.0}}, "params.m"),
    ({"params": {"m": True}}, "params.m"),
    ({"params": {"c_v": -1.0}}, "params.c_v"),
    ({"params": {"v_s": float("nan")}}, "params.v_s"),
    ({"params": [1, 2]}, "params"),
    ({"initial_state": [0.0]}, "initial_state"),
    ({"initial_state": [0.0, "a"]}, "initial_state"),
    ({"initial_state": [0.0, float("inf")]}, "initial_state"),
    ({"substeps": 0}, "substeps"),
    ({"disturbance": {"kind": "pink"}}, "disturbance.kind"),
    ({"disturbance": {"kind": "gaussian", "sigma": 1}}, "disturbance.sigma"),
    ({"disturbance": {"kind": "gaussian", "variance": -0.1}}, "disturbance.variance"),
    ({"disturbance": {"kind": "sine", "variance": 0.1}}, "disturbance.variance"),
    ({"disturbance": {"amplitude": 1.0}}, "disturbance.amplitude"),
    ({"disturbance": {"kind": "sine", "amplitude": "big"}}, "disturbance.amplitude"),
    ({"disturbance": {"kind": "sine", "inputs": ["torque"]}}, "disturbance.inputs"),
    ({"disturbance": {"kind": "sine", "inputs": []}}, "disturbance.inputs"),
    ({"seed": -1}, "disturbance.seed"),
])
def test_config_errors(kwargs, key):
    """The plant table, read as the config reads it (keys relative to the table)."""
    args = dict(name="stepper_robot", params={}, substeps=4, disturbance={}, seed=0)
    args.update(kwargs)
    table = {"model": args.pop("name"), **args}
    table["disturbance"] = {"seed": table.pop("seed"), **table["disturbance"]}
    with pytest.raises(ConfigError) as info:
        read_plant(table, "")
    assert info.value.key == key
    assert "\n" not in info.value.message


def test_seed_in_disturbance_accepted_when_consistent():
    pl = plant("stepper_robot", disturbance={"kind": "gaussian", "variance": 0.1, "seed": 7}, seed=7)
    assert pl.seed == 7


@pytest.mark.parametrize("name", sorted(PLANT_MODELS))
def test_describe_lists_the_parameter_schema(name):
    cls = PLANT_MODELS[name]
    desc = plant(name).describe()
    assert list(desc["param_schema"]) == list(desc["params"]) == list(cls.param_schema)
    for key, entry in desc["param_schema"].items():
        assert set(entry) == {"default", "rule", "unit", "meaning", "uncertain"}
        assert entry["uncertain"] is (key not in ("g", "v_s", "w", "w1", "w2", "L"))   # constants of nature or scenario
        assert entry["default"] == cls.param_schema[key].default == desc["params"][key]
        assert entry["rule"] in ("positive", "non_negative", "real") and entry["unit"] and entry["meaning"]


def test_unknown_parameter_names_the_known_ones():
    with pytest.raises(ConfigError) as info:
        read_plant({"model": "flexible_joint", "params": {"stiffness": 1.0}}, "plant")
    assert info.value.key == "plant.params.stiffness"
    assert info.value.message.endswith("known: g, varrho, rho, I, aleph, mu")
