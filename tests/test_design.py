"""Gain design: poles to gains, (34), the paper's Pc/Po, discretisation."""

import json

import numpy as np
import pytest
import scipy.linalg

from codegen import pipeline
from codegen.cli import main
from codegen.design import companion, dc_gains, gains_from_poles, lyapunov, polynomial_roots, zoh

from conftest import EXAMPLES, run_cli


def _closed_loops(kc, lo):
    xi, pi, psi = companion(len(kc))
    return xi - np.outer(pi, kc), xi - np.outer(lo, psi)


@pytest.mark.parametrize("kc, lo, pc, po", [
    # Example 3, (61)
    ([169, 26], [80, 1600], [[3.3462, 0.0030], [0.0030, 0.0193]], [[10.0062, -0.5], [-0.5, 0.0313]]),
    # Example 4, (64)
    ([10000, 200], [1100, 302500], [[25.01, 0], [0, 0.0025]], [[137.5, -0.5], [-0.5, 0.0023]]),
])
def test_paper_lyapunov_matrices(kc, lo, pc, po):
    xi_c, xi_o = _closed_loops(np.array(kc, float), np.array(lo, float))
    got_pc, got_po = lyapunov(xi_c, np.eye(2)), lyapunov(xi_o, np.eye(2))
    # to the printed digits (4 decimals, or 4 significant digits for the small entries)
    np.testing.assert_allclose(got_pc, pc, atol=5e-4, rtol=5e-3)
    np.testing.assert_allclose(got_po, po, atol=5e-4, rtol=5e-3)
    # and they solve (34)
    np.testing.assert_allclose(xi_c.T @ got_pc + got_pc @ xi_c, -np.eye(2), atol=1e-9)


def test_poles_to_companion_gains():
    kc, lo = gains_from_poles([-13, -13])
    np.testing.assert_allclose(kc, [169, 26])      # k_c1 on e_1
    kc, lo = gains_from_poles([-40, -40])
    np.testing.assert_allclose(lo, [80, 1600])     # l_o1 on e_1
    kc, lo = gains_from_poles([-1, -2, -3])
    xi_c, xi_o = _closed_loops(kc, lo)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(xi_c).real), [-3, -2, -1])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(xi_o).real), [-3, -2, -1])


def test_example2_computed_not_printed():
    # errata: poles -10 / -20 with Q = 1e-3 I give Pc[0][0] = 3.1581, Po[0][0] = 104.28
    kc, _ = gains_from_poles([-10] * 4)
    _, lo = gains_from_poles([-20] * 4)
    xi_c, xi_o = _closed_loops(kc, lo)
    assert lyapunov(xi_c, 1e-3 * np.eye(4))[0, 0] == pytest.approx(3.1581, abs=1e-4)
    assert lyapunov(xi_o, 1e-3 * np.eye(4))[0, 0] == pytest.approx(104.28, abs=1e-2)


def test_zoh_matches_matrix_exponential_and_integral():
    a = np.array([[0.0, 1.0], [-4.0, -0.5]])
    b = np.array([0.0, 1.0])
    ad, bd = zoh(a, b, 0.01)
    np.testing.assert_allclose(ad, scipy.linalg.expm(0.01 * a), rtol=1e-12)
    # Bd = A^-1 (Ad - I) b for invertible A
    np.testing.assert_allclose(bd, np.linalg.solve(a, (ad - np.eye(2)) @ b), rtol=1e-9)


def test_dc_surrogate_gain_matches_steady_state():
    _, lo = gains_from_poles([-40, -40])
    _, xi_o = _closed_loops(np.array([169.0, 26.0]), lo)
    po = lyapunov(xi_o, np.eye(2))
    hp0, h10 = dc_gains(xi_o, po)
    kappa = hp0 / h10
    # steady state of e~' = Xi_o e~ + Pi w for constant w: kappa e~_1 == e~^T Po Pi == H_p(0) w
    w = 3.7
    e_tilde = np.linalg.solve(-xi_o, np.array([0.0, w]))
    assert kappa > 0
    assert kappa * e_tilde[0] == pytest.approx(e_tilde @ po[:, -1], rel=1e-12)
    assert hp0 * w == pytest.approx(e_tilde @ po[:, -1], rel=1e-12)
    assert h10 == pytest.approx(1 / lo[-1], rel=1e-12)


@pytest.mark.parametrize("name", ["two_link_manipulator", "inverted_pendulums"])
def test_check_json_reproduces_paper(name):
    proc = run_cli("check", str(EXAMPLES / f"{name}.toml"), "--json")
    assert proc.returncode == 0, proc.stderr
    design = json.loads(proc.stdout)
    expected = {"two_link_manipulator": ([[3.3462, 0.0030], [0.0030, 0.0193]], [[10.0062, -0.5], [-0.5, 0.0313]]),
                "inverted_pendulums": ([[25.01, 0], [0, 0.0025]], [[137.5, -0.5], [-0.5, 0.0023]])}[name]
    assert len(design["channels"]) == 2
    for ch in design["channels"]:
        for key in ("Kc", "Lo", "Pc", "Po"):
            assert key in ch
        np.testing.assert_allclose(ch["Pc"], expected[0], atol=5e-4, rtol=5e-3)
        np.testing.assert_allclose(ch["Po"], expected[1], atol=5e-4, rtol=5e-3)


def test_check_text_lists_design():
    proc = run_cli("check", str(EXAMPLES / "flexible_joint.toml"))
    assert proc.returncode == 0, proc.stderr
    for word in ("Kc", "Lo", "Pc", "Po", "observer poles", "rules"):
        assert word in proc.stdout


def test_polynomial_roots_keep_repeated_roots_and_separate_close_ones():
    """A root of multiplicity m leaves np.roots as a cluster of spread ~eps^(1/m): it comes back as the root."""
    for roots in ([-2.0] * 3, [-20.0] * 4, [-1.0, -1000.0, -1000.0], [-40.0] * 8):
        raw = np.roots(np.poly(roots))
        assert np.max(np.abs(raw.imag)) > 1e-9 or np.ptp(raw.real) > 1e-9   # the noise this removes
        got = polynomial_roots(np.poly(roots))
        assert all(r.imag == 0 for r in got)
        np.testing.assert_allclose([r.real for r in got], sorted(roots), rtol=1e-12)
    pair = polynomial_roots(np.poly([-1 + 1j, -1 - 1j] * 2))
    np.testing.assert_allclose(pair, [-1 - 1j, -1 - 1j, -1 + 1j, -1 + 1j], rtol=1e-12)
    close = polynomial_roots(np.poly([-10.0, -10.05]))        # distinct: not averaged
    np.testing.assert_allclose([r.real for r in close], [-10.05, -10.0], rtol=1e-12)
    assert [float(f"{r.real:.10g}") for r in polynomial_roots([1.0, 6.0, 12.0, 8.0])] == [-2.0] * 3   # (s + 2)^3


FJ_POLES = "controller_poles = [-10, -10, -10, -10]   # (55), step 1\nobserver_poles = [-20, -20, -20, -20]\n"


@pytest.mark.parametrize("gains, controller, observer", [
    ("controller_poles = [-20, -20, -20, -20]\nobserver_poles = [-20, -20, -20, -20]\n",
     [-20.0] * 4, [-20.0] * 4),
    ("controller_poles = [[-3, 2], -5, -5]\nobserver_poles = [-30, [-20, 4], -30]\n",
     [[-3.0, 2.0], -5.0, -5.0], [-30.0, [-20.0, 4.0], -30.0]),
    ("Kc = [16, 32, 24, 8]\nLo = [80, 2400, 32000, 160000]\n",      # (s + 2)^4, (s + 20)^4
     [-2.0] * 4, [-20.0] * 4),
], ids=["repeated", "pairs", "gains"])
def test_check_prints_repeated_poles_as_reals(write_config, capsys, gains, controller, observer):
    """Poles as the config gives them; of gains, the roots with a repeated root as its value."""
    path = write_config((EXAMPLES / "flexible_joint.toml").read_text(), replace={FJ_POLES: gains})
    channel = pipeline.describe(pipeline.load(path))["channels"][0]
    assert channel["controller_poles"] == controller
    assert channel["observer_poles"] == observer
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"controller poles {controller}" in out and f"observer poles {observer}" in out


def test_check_text_prints_the_discrete_observer(capsys):
    """docs/design.md: check prints Ad and Bd, the exact ZOH of the observer (27), as --json has them."""
    assert main(["check", str(EXAMPLES / "patrol_robot.toml")]) == 0
    out = capsys.readouterr().out
    channel = pipeline.describe(pipeline.load(EXAMPLES / "patrol_robot.toml"))["channels"][0]
    with np.printoptions(precision=5, suppress=True, linewidth=100):      # the CLI's
        ad = str(np.array(channel["observer_Ad"])).replace("\n", "\n       ")
        bd = str(np.array(channel["observer_Bd"]))
    assert f"  Ad = {ad}\n" in out and f"  Bd = {bd}   observer" in out
    assert out.index("Po = ") < out.index("Ad = ") < out.index("Bd = ") < out.index("surrogate")
