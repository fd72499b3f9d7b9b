"""Input gains of known negative sign: config, the float reference's mirror symmetry, the C against it.

A plant ``y'' = a(x) + b u`` and its mirror ``y'' = a(x) - b u`` driven by
controllers with ``b`` and ``-b`` (and mirrored fls_b boxes) follow the same
trajectory with ``u`` negated, step by step and exactly in floating point:
every law is odd in (b, b̂, θb, u) (docs/design.md, "Sign of b").
"""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from codegen.config import load_config
from codegen.controller import Controller
from codegen.design import design
from codegen.errors import ConfigError
from codegen.fileio import write_directory
from codegen.lower import build_plan
from codegen.profile import Profile
from codegen.render import render
from codegen.verify import TOLERANCES, CLibrary, compile_shared

from conftest import MINIMAL_CONFIG

TS, STEPS = 0.001, 2000


def fls_b(box: str | None, theta0: str = "") -> dict:
    """Replacements of MINIMAL_CONFIG: b estimated by an fls_b with theta_range ``box`` (None: not given)."""
    box_line = "" if box is None else f"theta_range = {box}"
    return {"b = 0.5\n": "b_min = 0.3\n", "[channel.adaptation]\n": f"""[channel.fls_b]
inputs = [{{ state = 0, scale = 0.5 }}]
sets = 3
{theta0}
{box_line}

[channel.adaptation]
gamma_theta_b = 50.0
gamma_Jb = 5.0
"""}


# ---------------------------------------------------------------- config


@pytest.mark.parametrize("replace, key, message", [
    ({"b = 0.5": "b = 0"}, "channel[0].b", "b = 0: the input does not act on the output"),
    ({"b = 0.5": "b = 0.0"}, "channel[0].b", "b = 0: the input does not act on the output"),
    (fls_b("[-2.0, 3.0]"), "channel[0].fls_b.theta_range", "the sign of b must be known: give a range on one side of 0"),
    (fls_b("4.0"), "channel[0].fls_b.theta_range", "the sign of b must be known"),    # [-4, 4]
    (fls_b("[-5.0, -0.5]", "theta0 = 1.0"), "channel[0].fls_b.theta0", "outside [-5, -0.5]"),
    (fls_b("[-0.2, 0.0]"), "channel[0].fls_b.theta_range", "no part beyond b_min = 0.3"),
], ids=["b0", "b0.0", "straddle", "symmetric", "theta0-side", "within-b_min"])
def test_sign_errors_name_the_key(write_config, replace, key, message):
    with pytest.raises(ConfigError) as info:
        load_config(write_config(replace=replace))
    assert info.value.key == key and message in info.value.message


def test_theta0_zero_without_a_range_has_no_sign(write_config):
    with pytest.raises(ConfigError) as info:
        load_config(write_config(replace=fls_b(None, "theta0 = 0.0")))
    assert info.value.key == "channel[0].fls_b.theta0" and "no sign of b" in info.value.message


@pytest.mark.parametrize("replace, sign, box, theta0", [
    ({"b = 0.5": "b = -2.0"}, -1, None, None),
    ({"b = 0.5": "b = 2.0"}, 1, None, None),
    (fls_b("[-5.0, -0.5]"), -1, (-5.0, -0.5), -1.0),          # theta0: -1 is in the box
    (fls_b("[-5.0, -2.0]"), -1, (-5.0, -2.0), -2.0),          # the box's value nearest -1
    (fls_b("[-0.8, 0.0]"), -1, (-0.8, -0.3), -0.8),           # cut at -b_min, nearest -1
    (fls_b("[0.0, 4.0]"), 1, (0.3, 4.0), 1.0),                # cut at b_min
    (fls_b("[2.0, 4.0]"), 1, (2.0, 4.0), 2.0),                # the box's value nearest 1
])
def test_the_sign_and_box_of_b(write_config, replace, sign, box, theta0):
    ch = load_config(write_config(replace=replace)).channels[0]
    assert ch.b_sign == sign
    if box is not None:
        assert ch.fls_b.theta_range == box and ch.fls_b.theta0 == theta0


def test_a_negative_theta0_alone_gives_the_negative_box(write_config):
    ch = load_config(write_config(replace=fls_b(None, "theta0 = -0.7"))).channels[0]
    assert ch.b_sign == -1 and ch.fls_b.theta_range == (-1e3, -0.3) and ch.fls_b.theta0 == -0.7


def test_check_prints_the_sign(write_config, capsys):
    from codegen.cli import main
    assert main(["check", str(write_config(replace={"b = 0.5": "b = -2.0"}))]) == 0
    assert "b = -2 known" in capsys.readouterr().out
    assert main(["check", str(write_config(replace=fls_b("[-5.0, -0.5]")))]) == 0
    assert "b estimated, sign -" in capsys.readouterr().out


# ---------------------------------------------------------------- the float reference


def duffing_loop(ctrl, k: float, steps: int = STEPS, on_step=None):
    """The controller on x'' = -0.2 x' - x - x^3 + k u (4 Euler substeps per period), r = 0.2 sin t."""
    x = np.array([0.3, 0.0])
    state = ctrl.initial_state()
    us, states, diags, recorded = [], [], [], []
    for i in range(steps):
        t = i * TS
        refs = [np.array([0.2 * np.sin(t), 0.2 * np.cos(t), -0.2 * np.sin(t)])]
        y = np.array([x[0]])
        u, new, diag = ctrl.step(state, y, refs)
        if on_step is not None:
            on_step(i, y, refs, state, new, u, diag)
        recorded.append((y, refs))
        state = new
        us.append(u[0])
        states.append(new[0])
        diags.append(diag[0])
        for _ in range(4):
            h = TS / 4
            x = x + h * np.array([x[1], -0.2 * x[1] - x[0] - x[0] ** 3 + k * u[0]])
    return np.array(us), states, diags, recorded


def controller(path):
    cfg = load_config(path)
    return cfg, Controller(cfg, design(cfg))


@pytest.mark.parametrize("case", ["known", "fls_b"])
def test_negative_b_is_the_mirror_image_of_positive_b(write_config, case):
    """b = -2 on the plant with -2 gives u = -(u of b = +2 on +2), step by step, exactly."""
    if case == "known":
        pos, neg = {"b = 0.5": "b = 2.0"}, {"b = 0.5": "b = -2.0"}
    else:
        pos, neg = fls_b("[0.5, 5.0]"), fls_b("[-5.0, -0.5]")
    _, ctrl_p = controller(write_config(replace=pos, name="pos.toml"))
    _, ctrl_n = controller(write_config(replace=neg, name="neg.toml"))
    u_p, st_p, d_p, _ = duffing_loop(ctrl_p, 2.0)
    u_n, st_n, d_n, _ = duffing_loop(ctrl_n, -2.0)
    np.testing.assert_array_equal(u_n, -u_p)
    for a, b, da, db in zip(st_p, st_n, d_p, d_n):
        np.testing.assert_array_equal(a.ehat, b.ehat)
        np.testing.assert_array_equal(a.theta_a, b.theta_a)
        assert (a.Ja, a.Jb, a.delta) == (b.Ja, b.Jb, b.delta)
        assert db.b_hat == -da.b_hat and db.u_s == da.u_s
        if case == "fls_b":
            np.testing.assert_array_equal(b.theta_b, -a.theta_b)
            assert db.b_hat <= -0.3
    assert np.max(np.abs(u_p)) > 0.5 and np.min(u_p) < 0 < np.max(u_p)      # a real transient, both signs of u
    assert st_p[-1].Ja > 0
    if case == "fls_b":
        assert st_p[-1].Jb > 0 and np.ptp([d.b_hat for d in d_p]) > 0.01      # b̂ adapted
    # and the loop tracks: the tail error is small against the reference amplitude 0.2
    e_tail = [d.e1 for d in d_n[-500:]]
    assert np.sqrt(np.mean(np.square(e_tail))) < 0.02


# ---------------------------------------------------------------- the C against the float reference


@pytest.fixture(scope="module")
def negative_designs(tmp_path_factory):
    """Known b = -2 and an fls_b box [-5, -0.5]: controller, recorded float closed loop, profiled ranges."""
    out = {}
    for case, replace in (("known", {"b = 0.5": "b = -2.0"}), ("fls_b", fls_b("[-5.0, -0.5]"))):
        text = MINIMAL_CONFIG
        for old, new in replace.items():
            text = text.replace(old, new)
        path = tmp_path_factory.mktemp(case) / "neg.toml"
        path.write_text(text)
        cfg, ctrl = controller(path)
        prof = Profile()
        u, _, _, recorded = duffing_loop(ctrl, -2.0, on_step=prof)
        out[case] = cfg, ctrl, recorded, prof.max
    return out


@pytest.mark.parametrize("numeric, fls_eval", [("fixed", "sparse"), ("fixed", "dense"), ("float", "sparse"),
                                               ("float", "dense")])
@pytest.mark.parametrize("case", ["known", "fls_b"])
def test_c_matches_the_reference_with_negative_b(negative_designs, tmp_path, case, numeric, fls_eval):
    """Open loop: the float loop's measurements through the reference and the C, u within verify's tolerance."""
    cfg, ctrl, recorded, profiled = negative_designs[case]
    scenario = SimpleNamespace(config=cfg, designs=ctrl.designs, controller=ctrl)
    plan = build_plan(scenario, "nb", numeric, profiled=profiled, fls_eval=fls_eval)
    files = render(plan)
    write_directory(files, tmp_path / "gen")
    layout = json.loads(files["layout.json"])
    clib = CLibrary(compile_shared(tmp_path / "gen", tmp_path, "nb"), layout)
    signals = plan.channels[0].signals
    if case == "fls_b":            # b̂ in [-5, -0.5], its magnitude plus eps in [0.3 + eps, 5 + eps]
        assert signals["b_hat"].range == 5.0 and signals["b_hat_abs"].range == 5.0
        assert signals["b_den"].range == 5.0 + cfg.channels[0].epsilon
        assert signals["b_den_inv"].range == 1.0 / (0.3 + cfg.channels[0].epsilon)
    ref_state, state = ctrl.initial_state(), clib.new_state()
    u_ref, u_c = [], []
    theta_b = layout["channels"][0]["accs"].get("theta_b")
    for y, refs in recorded:
        y_q, refs_q = clib.quantize(y, refs)
        u, ref_state, _ = ctrl.step(ref_state, y_q, refs_q)
        u_ref.append(u[0])
        u_c.append(clib.step(state, y_q, refs_q)[0])
        if theta_b is not None:
            assert np.all(clib.acc_values(state, theta_b) <= -0.3 + 1e-9)
    u_ref, u_c = np.array(u_ref), np.array(u_c)
    assert np.max(np.abs(u_ref)) > 0.5
    assert np.max(np.abs(u_c - u_ref)) / np.max(np.abs(u_ref)) <= TOLERANCES[numeric]["u_max_err_rel"]
    assert clib.overflow_count(state) == 0
