"""The float reference controller: equations, bounds, sparsity, freezing."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from codegen.config import load_config
from codegen.controller import Controller
from codegen.design import design

from conftest import MINIMAL_CONFIG

WITH_B_FLS = {
    "b = 0.5\n": "b_min = 0.3\n",
    "[channel.adaptation]\n": """[channel.fls_b]
inputs = [{ state = 1, scale = 0.5 }]
sets = 3
theta0 = 0.5
theta_range = [0.1, 2.0]

[channel.adaptation]
gamma_theta_b = 50.0
gamma_Jb = 5.0
J_max = 2.0
delta_max = 1.5
""",
}


def make_controller(path, freeze=False):
    cfg = load_config(path)
    return cfg, Controller(cfg, design(cfg), freeze_adaptation=freeze)


def test_control_law_and_compensator_by_hand(write_config):
    cfg, ctrl = make_controller(write_config())
    des, ch = ctrl.designs[0], cfg.channels[0]
    state = ctrl.initial_state()
    state[0].ehat = np.array([0.01, -0.02])
    state[0].theta_a[:] = 0.3
    state[0].Ja, state[0].delta, state[0].u = 0.2, 0.1, 1.5
    ref = np.array([0.1, 0.05, -0.2])
    y = np.array([0.13])
    u, new, diag = ctrl.step(state, y, [ref])
    e1 = y[0] - ref[0]
    et1 = e1 - 0.01
    s = des.surrogate_gain * et1
    cross = float(np.array([0.01, -0.02]) @ des.PcLo) * et1 / (abs(s) + ch.compensator.epsilon)
    u_s = -math.tanh(s / ch.compensator.width) * (0.2 + 0.1 + ch.epsilon * 1.5 + cross)     # (56)
    a_hat = 0.3                                                                         # sum(zeta) = 1
    expected = (-a_hat + ref[2] - des.Kc @ np.array([0.01, -0.02]) + u_s) / (ch.b + ch.epsilon)  # (23)
    assert u[0] == expected
    assert diag[0].u_s == u_s
    np.testing.assert_allclose(new[0].ehat, des.Ad @ np.array([0.01, -0.02]) + des.Bd * e1)    # (27)
    # the input state is not modified (explicit state in, new state out)
    np.testing.assert_array_equal(state[0].ehat, [0.01, -0.02])


def test_only_firing_consequents_adapt(write_config):
    cfg, ctrl = make_controller(write_config())
    state = ctrl.initial_state()
    state[0].ehat = np.array([0.3, 0.2])
    _, new, _ = ctrl.step(state, np.array([0.5]), [np.array([0.0, 0.0, 0.0])])
    changed = np.flatnonzero(new[0].theta_a != state[0].theta_a)
    fls = ctrl.fls_a[0].fls
    idx, _, _ = fls.active_basis(ctrl.fls_a[0].normalized_inputs([state[0].ehat], np.zeros(1)))
    assert 0 < len(changed) <= 2 * 2 ** fls.n_inputs
    assert set(changed) <= set(idx) | set(idx + fls.n_rules)


def test_freeze_keeps_every_adaptive_quantity(write_config):
    cfg, ctrl = make_controller(write_config(replace=WITH_B_FLS), freeze=True)
    state = init = ctrl.initial_state()
    rng = np.random.default_rng(0)
    for _ in range(50):
        _, state, _ = ctrl.step(state, rng.normal(size=1), [rng.normal(size=3)])
    np.testing.assert_array_equal(state[0].theta_a, init[0].theta_a)
    np.testing.assert_array_equal(state[0].theta_b, init[0].theta_b)
    assert (state[0].Ja, state[0].Jb, state[0].delta) == (init[0].Ja, init[0].Jb, init[0].delta)
    assert not np.array_equal(state[0].ehat, init[0].ehat)     # the observer still runs


@pytest.fixture(scope="module")
def b_fls_controller(tmp_path_factory):
    text = MINIMAL_CONFIG
    for old, new in WITH_B_FLS.items():
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("cfg") / "b.toml"
    path.write_text(text)
    return make_controller(path)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.floats(-5, 5), min_size=40, max_size=40), st.floats(-2, 2))
def test_projection_keeps_everything_in_its_box(b_fls_controller, ys, r0):
    cfg, ctrl = b_fls_controller
    ch = cfg.channels[0]
    state = ctrl.initial_state()
    for y in [3.0] + ys:          # start off the reference so every law is excited
        u, state, diag = ctrl.step(state, np.array([y]), [np.array([r0, 0.0, 0.0])])
        assert diag[0].b_hat >= ch.b_min
        assert ch.u_range[0] <= u[0] <= ch.u_range[1]
        lo, hi = ch.fls_a.theta_range
        assert np.all((state[0].theta_a >= lo) & (state[0].theta_a <= hi))
        lo, hi = ch.fls_b.theta_range
        assert np.all((state[0].theta_b >= lo) & (state[0].theta_b <= hi))
        assert 0 <= state[0].Ja <= ch.adaptation.J_max and 0 <= state[0].Jb <= ch.adaptation.J_max
        assert 0 <= state[0].delta <= ch.adaptation.delta_max
    assert state[0].Jb > 0          # the box was exercised, not just the initial values


def test_leakage_bounds_a_persistent_excitation(write_config):
    cfg, ctrl = make_controller(write_config(replace={
        "gamma_theta_a = 10.0": "gamma_theta_a = 10.0\ngamma_Ja = 0.1\nbound = \"leakage\"\nleakage = 5.0"}))
    state = ctrl.initial_state()
    history = []
    for k in range(4000):
        state[0].ehat[:] = 0.0                          # hold a constant e~_1 = 0.2
        _, state, _ = ctrl.step(state, np.array([0.2]), [np.zeros(3)])
        history.append(state[0].Ja)
    # sigma-modification: Ja -> Ja0 + gamma |s| / leakage, not unbounded growth
    s = ctrl.designs[0].surrogate_gain * 0.2
    limit = ctrl.designs[0].rates.gamma_Ja * s / 5.0
    assert abs(history[-1] - limit) < 0.01 * limit
    assert abs(history[-1] - history[-500]) < 1e-3 * limit


def test_the_config_fls_is_used_and_another_kind_rebuilt(write_config):
    """The FLS validated when the config was read drives the controller; --fls rebuilds its memberships."""
    cfg = load_config(write_config())
    fls_cfg = cfg.channels[0].fls_a
    assert Controller(cfg, design(cfg)).fls_a[0].fls is fls_cfg.fls
    type1 = Controller(cfg, design(cfg), fls_kind="type1").fls_a[0].fls
    assert type1.kind == "type1" and type1.spec == fls_cfg.spec("type1")
    np.testing.assert_allclose(type1.upper_width[0], [0.6, 0.6, 0.6], rtol=1e-15)    # (0.4 + 0.8) / 2
