"""Measurement noise ([plant.noise]): its draws, the controller measures y + n, everything scored is of the true y."""

import csv
import json
import math

import numpy as np
import pytest

from codegen import pipeline
from codegen import profile as profile_module
from codegen.cli import main
from codegen.config import load_config
from codegen.plants import PLANT_MODELS, Noise, make_plant, read_disturbance, read_noise
from codegen.plots import errors_figure, tracking_figure
from codegen.simulate import build_scenario, metrics, record_measurements, run, tracking_rms

from conftest import MINIMAL_CONFIG

PLANT = 'model = "stepper_robot"'
STD = 0.05
NOISY = {PLANT: PLANT + f'\n[plant.noise]\nkind = "gaussian"\nstd = {STD}\nseed = 5',
         "duration = 2.0": "duration = 1.0"}
N = 10000                     # draws per output: several blocks of periods


def manipulator(noise: dict, disturbance: dict | None = None):
    """Example 3's plant (outputs q1, q2) with this noise table (and disturbance table)."""
    model = PLANT_MODELS["two_link_manipulator"]
    outputs = [output for output, _ in model.pairs]
    return make_plant("two_link_manipulator", {}, None, 1e-3, 1,
                      read_disturbance(disturbance or {}, "disturbance", model.input_names),
                      read_noise(noise, "noise", outputs))


def draws(plant, periods=range(N)) -> np.ndarray:
    return np.array([plant.noise(k) for k in periods])


def test_draws_are_a_function_of_seed_and_period_with_the_stds_asked_for():
    spec = {"kind": "gaussian", "std": {"q1": 0.1, "q2": 0.3}, "seed": 3}
    seq = draws(manipulator(spec))
    later = manipulator(spec)
    shuffled = np.empty_like(seq)
    for k in np.random.default_rng(0).permutation(N):      # the order of the calls does not matter
        shuffled[k] = later.noise(k)
    np.testing.assert_array_equal(seq, shuffled)
    assert not np.allclose(seq, draws(manipulator({**spec, "seed": 4})))
    for column, std in enumerate((0.1, 0.3)):                # zero mean, each output its own std (5 sigma)
        assert abs(seq[:, column].mean()) < 5 * std / math.sqrt(N)
        assert abs(seq[:, column].var() - std ** 2) < 5 * std ** 2 * math.sqrt(2 / N)
    assert abs(np.corrcoef(seq[:, 0], seq[:, 1])[0, 1]) < 5 / math.sqrt(N)
    # an output left out is measured exactly, and the other's draws do not move
    only_q1 = draws(manipulator({**spec, "std": {"q1": 0.1}}))
    np.testing.assert_array_equal(only_q1[:, 0], seq[:, 0])
    assert np.all(only_q1[:, 1] == 0)
    one_number = draws(manipulator({**spec, "std": 0.3}))
    np.testing.assert_array_equal(one_number[:, 1], seq[:, 1])
    assert np.all(draws(manipulator({}), range(5)) == 0)


def test_noise_and_disturbance_of_the_same_seed_are_independent():
    plant = manipulator({"kind": "gaussian", "std": 1.0, "seed": 3}, {"kind": "gaussian", "variance": 1.0, "seed": 3})
    noise, disturbance = draws(plant), np.array([plant.disturbance(k) for k in range(N)])
    for column in range(2):
        assert abs(np.corrcoef(noise[:, column], disturbance[:, column])[0, 1]) < 5 / math.sqrt(N)


@pytest.fixture
def noisy(write_config):
    return load_config(write_config(replace=NOISY))


@pytest.fixture
def quiet(write_config):
    """The noisy design without its noise."""
    return load_config(write_config(replace={"duration = 2.0": "duration = 1.0"}, name="quiet.toml"))


def _columns(path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.reader(f))
    return {name: np.array([float(row[i]) for row in rows[1:]]) for i, name in enumerate(rows[0])}


def test_the_controller_measures_y_plus_n_and_the_plant_follows_u_alone(noisy, quiet, tmp_path):
    """Adaptation frozen, b known: trace.csv's y[x] is y_true[x] + n(k) and y_true[x] the output of the plant
    replayed with the trace's u; the measurements the controller was given are y_true + n exactly."""
    options = pipeline.SimulateOptions(duration=0.3, freeze_adaptation=True)
    result = pipeline.simulate(noisy, tmp_path, options, plots=False)
    trace = _columns(tmp_path / "trace.csv")
    plant = build_scenario(noisy).plant
    steps = len(trace["t"])
    noise = draws(plant, range(steps))[:, 0]
    assert steps == result.steps == 300 and np.std(noise) > 0.5 * STD
    np.testing.assert_allclose(trace["y[x]"] - trace["y_true[x]"], noise, rtol=0, atol=1e-8)
    x = plant.x0.copy()
    for k in range(steps):
        assert trace["y_true[x]"][k] == pytest.approx(plant.outputs(x, k * plant.ts)[0], abs=1e-8)
        x = plant.step(x, np.array([trace["u[x]"][k]]), k)
    np.testing.assert_array_equal(result.y[:steps, 0], result.y_true[:steps, 0] + noise)
    _, measured = record_measurements(build_scenario(noisy, duration=0.3, freeze_adaptation=True))
    np.testing.assert_array_equal([y[0] for y, _ in measured], result.y[:steps, 0])
    # the noise reaches the plant only through the controller: u differs from the noiseless run's
    clean = run(build_scenario(quiet, duration=0.3, freeze_adaptation=True))
    assert np.array_equal(clean.y, clean.y_true) and not np.allclose(clean.u, result.u)


def test_the_metrics_and_plots_are_of_the_true_output(noisy):
    result = run(build_scenario(noisy, duration=0.5))
    m = metrics(result)
    e_true, e_measured = result.y_true - result.r, result.y - result.r
    assert m["sqrt_sum_e2"][0] == pytest.approx(np.sqrt(np.sum(e_true[:, 0] ** 2)), rel=1e-12)
    assert m["sqrt_sum_e2"][0] != pytest.approx(np.sqrt(np.sum(e_measured[:, 0] ** 2)), rel=1e-3)
    tail = slice(result.steps - result.steps // 4, result.steps)
    measured_tail = float(np.sqrt(np.mean(e_measured[tail, 0] ** 2)))
    assert m["rms_e_tail"][0] == pytest.approx(np.sqrt(np.mean(e_true[tail, 0] ** 2)), rel=1e-12)
    # the measured error alone would not count as converged (5% of max(RMS r, 1)): the true one does
    assert measured_tail > 0.05 and m["converged"] == [True] and m["lost"] == [None]
    assert tracking_rms(result)[0] == pytest.approx(np.sqrt(np.mean(e_true[:, 0] ** 2)), rel=1e-12)
    assert m["noise"] == {"kind": "gaussian", "std": {"position": STD}, "seed": 5}
    import matplotlib.pyplot as plt
    fig = tracking_figure(result)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    measured, true = lines["measured y + n"], lines["true output y"]
    np.testing.assert_array_equal(measured.get_ydata(), result.y[:, 0])
    np.testing.assert_array_equal(true.get_ydata(), result.y_true[:, 0])
    assert measured.get_linewidth() < true.get_linewidth()
    plt.close(fig)
    fig = errors_figure(result)
    np.testing.assert_array_equal(fig.axes[0].get_lines()[0].get_ydata(), e_true[:, 0])
    plt.close(fig)


def test_seed_moves_both_seeds_and_the_profile_follows_the_noise(noisy, tmp_path, monkeypatch):
    """--seed N gives the disturbance and the noise the seed N; the profiling run sees the measured y,
    and a profile made with another noise seed is not taken from the cache."""
    monkeypatch.setenv("IT3GEN_CACHE_DIR", str(tmp_path / "cache"))
    moved = build_scenario(noisy, duration=0.3, seed=0)
    assert moved.plant.noise_config.seed == moved.plant.disturbance_config.seed == 0
    own = build_scenario(noisy, duration=0.3)
    assert own.plant.noise_config.seed == 5 and own.seed == moved.seed == 0
    ranges = profile_module.profile(own)
    result = run(build_scenario(noisy, duration=0.3))
    assert ranges["c0_y"] == np.max(np.abs(result.y)) > np.max(np.abs(result.y_true))
    assert profile_module.profile(moved)["c0_y"] != ranges["c0_y"]
    out = tmp_path / "sim"
    assert main(["simulate", str(noisy.source), "--seed", "7", "--duration", "0.1", "--out", str(out),
                 "--no-plots", "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["seed"] == 7 and m["noise"]["seed"] == 7


def test_check_lists_the_noise(noisy, capsys):
    assert main(["check", "--json", str(noisy.source)]) == 0
    assert json.loads(capsys.readouterr().out)["plant"]["noise"] == {"kind": "gaussian", "std": {"position": STD},
                                                                     "seed": 5}
    assert main(["check", str(noisy.source)]) == 0
    assert f"measurement noise: gaussian, std position {STD:g}, seed 5" in capsys.readouterr().out


TWO_OUTPUTS = '''model = "equations"
states = ["position", "velocity"]
inputs = ["force"]
outputs = { position = "position", speed = "velocity" }
rhs = ["velocity", "force / 1.5"]'''

ERRORS = [
    # (the [plant.noise] table, the key named)
    ('kind = "pink"', "plant.noise.kind"),
    ('kind = "gaussian"', "plant.noise.std"),
    ('kind = "gaussian"\nstd = -0.1', "plant.noise.std"),
    ('kind = "gaussian"\nstd = nan', "plant.noise.std"),
    ('kind = "gaussian"\nstd = inf', "plant.noise.std"),
    ('kind = "gaussian"\nstd = true', "plant.noise.std"),
    ('kind = "gaussian"\nstd = [0.1]', "plant.noise.std"),
    ('kind = "gaussian"\nstd = {}', "plant.noise.std"),
    ('kind = "gaussian"\nstd = { position = -1 }', "plant.noise.std.position"),
    ('kind = "gaussian"\nstd = { position = nan }', "plant.noise.std.position"),
    ('kind = "gaussian"\nstd = { angle = 0.1 }', "plant.noise.std.angle"),
    ("std = 0.1", "plant.noise.std"),
    ('kind = "gaussian"\nstd = 0.1\nseed = -1', "plant.noise.seed"),
    ('kind = "gaussian"\nstd = 0.1\nseed = 1.5', "plant.noise.seed"),
    ('kind = "gaussian"\nstd = 0.1\nsigma = 0.1', "plant.noise.sigma"),
]


@pytest.mark.parametrize("table, key", ERRORS, ids=[f"{key}#{i}" for i, (_, key) in enumerate(ERRORS)])
def test_config_errors_name_file_and_key(write_config, capsys, table, key):
    path = write_config(replace={PLANT: f"{PLANT}\n[plant.noise]\n{table}"})
    assert main(["check", str(path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"it3gen: error: {path}: {key}: "), lines


def test_noise_on_an_output_no_channel_measures_is_refused(write_config, capsys):
    path = write_config(replace={PLANT: TWO_OUTPUTS + '\n[plant.noise]\nkind = "gaussian"\nstd = { speed = 0.1 }'})
    assert main(["check", str(path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f"it3gen: error: {path}: plant.noise.std.speed: no channel measures output 'speed' "
                     f"(the channels measure position)"]
    fine = write_config(replace={PLANT: TWO_OUTPUTS + '\n[plant.noise]\nkind = "gaussian"\nstd = { position = 0.1 }'})
    assert load_config(fine).plant.noise == Noise("gaussian", {"position": 0.1})


def _noise_matters(noisy, quiet) -> float:
    """The tracking RMS of the noisy float loop over 0.5 s, which the noise moves beyond the 2% tolerance."""
    clean = tracking_rms(run(build_scenario(quiet, duration=0.5)))[0]
    loud = tracking_rms(run(build_scenario(noisy, duration=0.5)))[0]
    assert abs(loud - clean) / loud > 0.02
    return loud


def test_verify_compares_loops_with_the_same_noise(noisy, quiet, tmp_path):
    """The C on the host measures the same noisy outputs as the float loop it is compared with: within the
    tolerances, where the noiseless float loop is not."""
    loud = _noise_matters(noisy, quiet)
    summary = pipeline.verify(noisy, tmp_path, duration=0.5)
    tolerance = summary["tolerances"]["closed_loop_rms_rel_diff"]
    assert summary["passed"] and summary["closed_loop_rms_rel_diff"] <= tolerance
    assert summary["closed_loop"]["rms_e_reference"] == [loud]


def test_the_board_measures_the_noise_of_the_float_loop(noisy, quiet, tmp_path):
    """hil on the host board: its measurements are y_true + n, its loop within 2% of the noisy float loop."""
    _noise_matters(noisy, quiet)
    board = pipeline.hil(noisy, tmp_path, pipeline.HilOptions(target="host", duration=0.5))
    assert board.summary["closed_loop_rms_rel_diff"] <= 0.02
    steps = board.result.steps
    np.testing.assert_array_equal(board.result.y[:steps], board.result.y_true[:steps]
                                  + draws(board.result.scenario.plant, range(steps)))
