"""The robust adaptive law (the dead zone on s), the paper's law beside it, and the rates from the design."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from codegen import pipeline
from codegen.config import load_config
from codegen.controller import dead_zone
from codegen.design import DEAD_ZONE_STDS, INTEGRAL_SHARE, PHASE_LAG, design, peak_zeta_square
from codegen.errors import ConfigError
from codegen.pipeline import CodegenOptions
from codegen.simulate import build_scenario, run

from conftest import EXAMPLES
from test_controller import WITH_B_FLS
from test_negative_b import TOLERANCES

NOISE = {"[channel.reference]": '[plant.noise]\nkind = "gaussian"\nstd = 0.02\nseed = 4\n\n[channel.reference]'}
BOUNDS = {"gamma_theta_a = 10.0": "gamma_theta_a = 10.0\ngamma_Ja = 0.5\ngamma_delta = 0.5"}   # (38) adapting
AUTO = ("gamma_theta_a", "gamma_theta_b", "gamma_Ja", "gamma_Jb", "gamma_delta")


@given(st.floats(-1e6, 1e6), st.floats(0, 1e3))
def test_dead_zone_is_zero_inside_and_shifted_outside(s, width):
    out = dead_zone(s, width)
    if abs(s) <= width:
        assert out == 0.0
    else:
        assert out == pytest.approx(s - math.copysign(width, s), abs=1e-9)
        assert math.copysign(1.0, out) == math.copysign(1.0, s)
    assert abs(out) <= abs(s)


def test_dead_zone_from_the_noise_and_the_paper_law(write_config):
    """DEAD_ZONE_STDS x the output's noise std on e~1, carried by s as kappa times that; none for the
    paper's law or without noise; a given dead_zone is kept, and refused with the paper's law."""
    des = design(load_config(write_config(replace=NOISE)))[0]
    assert des.rates.dead_zone_s == pytest.approx(DEAD_ZONE_STDS * 0.02 * des.surrogate_gain, rel=1e-12)
    assert design(load_config(write_config()))[0].rates.dead_zone_s == 0.0
    paper = load_config(write_config(replace=NOISE), ["channel[0].adaptation.law='paper'"])
    assert design(paper)[0].rates.dead_zone_s == 0.0
    given_zone = design(load_config(write_config(replace=NOISE), ["channel[0].adaptation.dead_zone=0.5"]))[0]
    assert given_zone.rates.dead_zone_s == pytest.approx(0.5 * given_zone.surrogate_gain, rel=1e-12)
    with pytest.raises(ConfigError, match=r"channel\[0\]\.adaptation\.dead_zone: .*robust"):
        load_config(write_config(), ["channel[0].adaptation.law='paper'", "channel[0].adaptation.dead_zone=0.1"])
    with pytest.raises(ConfigError, match=r"channel\[0\]\.adaptation\.law"):
        load_config(write_config(), ["channel[0].adaptation.law='fast'"])


def test_a_dead_zone_wider_than_s_stops_only_the_bounds(write_config):
    """The dead zone acts on |s| in (38) alone: wider than |s| ever is, the run is the run with the rates of
    (38) at 0, bit for bit, and θa still adapts."""
    wide = load_config(write_config(replace={**NOISE, **BOUNDS}), ["channel[0].adaptation.dead_zone=1e6"])
    no_bounds = load_config(write_config(replace={**NOISE, **BOUNDS}), ["channel[0].adaptation.gamma_Ja=0.0",
                                                          "channel[0].adaptation.gamma_delta=0.0"])
    a, b = run(build_scenario(wide)), run(build_scenario(no_bounds))
    np.testing.assert_array_equal(a.valid(a.u), b.valid(b.u))
    assert np.all(a.valid(a.Ja) == 0) and np.all(a.valid(a.delta) == 0)
    assert a.valid(a.theta_a_max_abs)[-1, 0] > 0


def test_the_dead_zone_stops_the_drift_of_the_bounds_under_noise(write_config):
    """At rest (constant reference) with noise only, the paper's (38) integrates |s| of the noise: Ĵa, δ̂ grow
    in proportion to the time. The robust law's dead zone (2 std) lets through only the tails, and tracks as
    well."""
    rest = {**NOISE, **BOUNDS, 'kind = "sine"\namplitude = 0.2\nfrequency = 1.0': 'kind = "constant"\nvalue = 0.0'}
    runs = {}
    for law in ("paper", "robust"):
        cfg = load_config(write_config(replace=rest), [f"channel[0].adaptation.law='{law}'",
                                                        "channel[0].adaptation.gamma_theta_a=2000.0"])
        runs[law] = run(build_scenario(cfg, duration=6.0))
    paper, robust = runs["paper"], runs["robust"]
    n = paper.steps
    Ja = {law: r.valid(r.Ja)[:, 0] for law, r in runs.items()}
    assert Ja["paper"][-1] == pytest.approx(2 * Ja["paper"][n // 2], rel=0.1)      # drift: linear in time
    assert Ja["robust"][-1] < 0.05 * Ja["paper"][-1]
    assert robust.valid(robust.delta)[-1, 0] < 0.05 * paper.valid(paper.delta)[-1, 0]

    def tail_rms(r):
        e = r.valid(r.y_true)[n // 2:, 0] - r.valid(r.r)[n // 2:, 0]
        return float(np.sqrt(np.mean(e ** 2)))
    assert tail_rms(robust) <= 1.1 * tail_rms(paper)


def _rule(des, ch) -> float:
    """The adaptation crossover the design aims at, from the poles (design.py's docstring)."""
    w_o = min(abs(p) for p in des.observer_poles)
    w_c = min(abs(p) for p in des.controller_poles)
    return min(w_o * math.tan(PHASE_LAG / ch.order), INTEGRAL_SHARE * w_c)


@pytest.mark.parametrize("name", ["patrol_robot", "flexible_joint", "two_link_manipulator", "duffing"])
def test_auto_rates_follow_the_design(name):
    """"auto" rates: gamma_theta_a H_p(0) max zeta.zeta is the crossover of the rule, theta_b's is divided by
    u_limit^2, the bounds (38) stay at their initial values; a given rate is kept."""
    path = EXAMPLES / f"{name}.toml"
    given_cfg = load_config(path)
    n = len(given_cfg.channels)
    cfg = load_config(path, [f"channel[{i}].adaptation.{g}='auto'" for i in range(n) for g in AUTO])
    for ch, des, kept, kept_des in zip(cfg.channels, design(cfg), given_cfg.channels, design(given_cfg)):
        r, w = des.rates, _rule(des, ch)
        za = peak_zeta_square(ch.fls_a.fls)
        assert 0.4 < za <= 1.0
        assert r.crossover == pytest.approx(w, rel=1e-12)
        assert r.gamma_theta_a * des.Hp0 * za == pytest.approx(w, rel=1e-12)
        u_limit = max(abs(v) for v in ch.u_range)
        if ch.fls_b is None:
            assert r.gamma_theta_b == 0.0
        else:
            zb = peak_zeta_square(ch.fls_b.fls)
            assert r.gamma_theta_b * des.Hp0 * zb * u_limit ** 2 == pytest.approx(w, rel=1e-12)
        assert r.gamma_Ja == r.gamma_Jb == r.gamma_delta == 0.0
        # the example's own rates are the controller's
        ad = kept.adaptation
        assert (kept_des.rates.gamma_theta_a, kept_des.rates.gamma_Ja) == (ad.gamma_theta_a, ad.gamma_Ja)


@pytest.mark.parametrize("kind", ["type1", "type2", "type3"])
def test_peak_zeta_square_is_the_maximum_over_the_inputs(write_config, kind):
    """zeta.zeta at the centers, where one rule fires with its full weight; no input in the box gets more
    than the ~15 % of an uneven lower/upper split (docs/design.md)."""
    fls = load_config(write_config(), [f"channel[0].fls_a.kind='{kind}'"]).channels[0].fls_a.fls
    peak = peak_zeta_square(fls)
    _, zl, zu = fls.active_basis(np.array([0.0, 0.0]))
    assert peak == pytest.approx(zl @ zl + zu @ zu, rel=1e-12)
    rng = np.random.default_rng(2)
    sampled = max(float(zl @ zl + zu @ zu) for zl, zu in
                  (fls.active_basis(x)[1:] for x in rng.uniform(-1.0, 1.0, (2000, 2))))
    assert peak * 0.999 <= sampled <= 1.15 * peak


def test_auto_theta_b_needs_u_limit(write_config):
    text = {**WITH_B_FLS, "gamma_theta_b = 50.0\n": "", "u_limit = 50.0\n": ""}
    with pytest.raises(ConfigError, match=r"channel\[0\]\.adaptation\.gamma_theta_b: .*u_limit"):
        design(load_config(write_config(replace=text)))


def test_check_prints_the_rates(write_config):
    d = pipeline.describe(load_config(write_config(replace=NOISE)))
    ad = d["channels"][0]["adaptation"]
    assert ad["law"] == "robust" and ad["gamma_theta_a"] == 10.0 and "gamma_theta_a" not in ad["auto"]
    assert "gamma_Ja" in ad["auto"] and ad["gamma_Ja"] == 0.0 and ad["dead_zone"] == pytest.approx(DEAD_ZONE_STDS * 0.02)
    json.dumps(d, allow_nan=False)


@pytest.mark.parametrize("numeric", ["fixed", "float"])
def test_generated_c_has_the_dead_zone(write_config, tmp_path, numeric):
    """The C's dead zone is the float reference's: verify within the fixed tolerances, with the dead zone
    active (in a share of the periods |s| passes it, in a share it does not)."""
    config = load_config(write_config(replace={**NOISE, **BOUNDS}), ["channel[0].adaptation.gamma_theta_a=200.0"])
    summary = pipeline.verify(config, tmp_path / "out", CodegenOptions(numeric=numeric))
    tol = TOLERANCES[numeric]
    assert summary["passed"] and summary["overflow_count"] == 0
    assert summary["u_max_err_rel"] <= tol["u_max_err_rel"]
    assert summary["closed_loop_rms_rel_diff"] <= tol["closed_loop_rms_rel_diff"]
    c_code = (tmp_path / "out" / "generated" / "ctl_controller.c").read_text()
    assert "|s| - min(|s|, dead zone), robust law (38)" in c_code
    result = run(build_scenario(config))
    s = np.abs(result.valid(result.s)[:, 0])
    inside = np.mean(s <= design(config)[0].rates.dead_zone_s)
    assert 0.01 < inside < 0.99          # 2 std: about 95 % of the noise stays inside


def test_a_rate_whose_step_leaves_the_box_is_refused_by_generate(write_config, tmp_path):
    """One period's theta update beyond the consequents' format would saturate in the C and not in the
    float reference: generate refuses it, naming the rate, and writes nothing."""
    config = load_config(write_config(), ["channel[0].adaptation.gamma_theta_a=1e9"])
    with pytest.raises(ConfigError, match=r"channel\[0\]\.adaptation\.gamma_theta_a: one period's update"):
        pipeline.generate(config, tmp_path / "gen")
    assert not (tmp_path / "gen").exists()
