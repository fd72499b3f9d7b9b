"""Config validation: every error is one line naming the file and key, exit 2."""

import numpy as np
import pytest

from codegen import pipeline
from codegen.cli import main
from codegen.config import load_config
from codegen.errors import ConfigError, config_file, counted
from codegen.plants import Disturbance
from codegen.reference import SineReference, StepReference

from conftest import EXAMPLES, run_cli


def check(path, capsys):
    code = main(["check", str(path)])
    captured = capsys.readouterr()
    return code, captured.err


def test_minimal_config_is_valid(write_config, capsys):
    code, err = check(write_config(), capsys)
    assert code == 0, err
    cfg = load_config(write_config())
    assert cfg.channels[0].fls_a.kind == "type3"
    assert cfg.ts == 0.001


CASES = [
    # (replacements, key path expected in the message)
    ({"ts = 0.001": "ts = 0.0"}, "ts"),
    ({"ts = 0.001": "ts = -1e-3"}, "ts"),
    ({"duration = 2.0": "duration = 2.0\ncolour = 3"}, "colour"),
    ({"order = 2": "order = 2\ngain = 1"}, "channel[0].gain"),
    ({"sets = 3": "sets = 3\nshape = 'bell'"}, "channel[0].fls_a.shape"),
    ({"controller_poles = [-5, -5]": "controller_poles = [-5]"}, "channel[0].controller_poles"),
    ({"controller_poles = [-5, -5]": "controller_poles = [-5, 5]"}, "channel[0].controller_poles"),
    ({"controller_poles = [-5, -5]": "Kc = [25, -10]"}, "channel[0].Kc"),
    ({"controller_poles = [-5, -5]": "Kc = [25, 10, 1]"}, "channel[0].Kc"),
    ({"observer_poles = [-20, -20]": "Lo = [-40, 400]"}, "channel[0].Lo"),
    ({"upper_width = 0.8": "upper_width = 0.45"}, "channel[0].fls_a"),
    ({"lower_width = 0.4": "lower_width = 0.0"}, "channel[0].fls_a.lower_width"),
    ({"upper_width = 0.8": "upper_width = -0.8"}, "channel[0].fls_a.upper_width"),
    ({"sigma = [[0.2, 0.4], [0.6, 0.8]]": "sigma = [[0.0, 0.4]]"}, "channel[0].fls_a.sigma"),
    ({"sigma = [[0.2, 0.4], [0.6, 0.8]]": "sigma = [[0.2, 1.4]]"}, "channel[0].fls_a.sigma"),
    ({"sigma = [[0.2, 0.4], [0.6, 0.8]]": "sigma = [[0.2, 0.4, 0.6]]"}, "channel[0].fls_a.sigma"),
    ({'kind = "type3"': 'kind = "type4"'}, "channel[0].fls_a.kind"),
    ({"{ state = 1, scale = 0.5 }": "{ state = 2, scale = 0.5 }"}, "channel[0].fls_a.inputs[1].state"),
    ({"{ state = 1, scale = 0.5 }": "{ state = 1, scale = 0 }"}, "channel[0].fls_a.inputs[1].scale"),
    ({'model = "stepper_robot"': 'model = "hovercraft"'}, "plant.model"),
    ({'model = "stepper_robot"': 'model = "stepper_robot"\nparams = { mass_typo = 1 }'}, "plant.params.mass_typo"),
    ({'output = "position"': 'output = "angle"'}, "channel[0].output"),
    ({"order = 2": "order = 3", "controller_poles = [-5, -5]": "controller_poles = [-5, -5, -5]",
      "observer_poles = [-20, -20]": "observer_poles = [-20, -20, -20]"}, "channel[0].order"),
    ({'kind = "sine"': 'kind = "square"'}, "channel[0].reference.kind"),
    ({"b = 0.5": "b = 0"}, "channel[0].b"),
    ({"gamma_theta_a = 10.0": "gamma_theta_a = 'fast'"}, "channel[0].adaptation.gamma_theta_a"),
    ({"u_limit = 50.0": "u_limit = [5.0, -5.0]"}, "channel[0].u_limit"),
]


@pytest.mark.parametrize("replace, key", CASES, ids=[c[1] + f"#{i}" for i, c in enumerate(CASES)])
def test_config_error_names_file_and_key(write_config, capsys, replace, key):
    path = write_config(replace=replace)
    code, err = check(path, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0]
    assert f"{key}" in lines[0], lines[0]
    assert "Traceback" not in err


def test_uncovered_umf_names_input_and_point(write_config, capsys):
    code, err = check(write_config(replace={"upper_width = 0.8": "upper_width = 0.45"}), capsys)
    assert code == 2
    assert "uncovered" in err and "input" in err


def test_wrong_shape_of_width_list(write_config, capsys):
    code, err = check(write_config(replace={"upper_width = 0.8": "upper_width = [0.8, 0.8, 0.8]"}), capsys)
    assert code == 2 and "channel[0].fls_a.upper_width" in err


DEFAULT_WIDTHS = {"lower_width = 0.4\nupper_width = 0.8\n": ""}


def test_sets_one_count_or_one_per_input(write_config, capsys):
    """sets = 4 (every input) or [2, 4] (one per input); the default widths follow each input's spacing."""
    fls = load_config(write_config(replace={"sets = 3": "sets = 4", **DEFAULT_WIDTHS})).channels[0].fls_a.fls
    assert fls.n_sets == (4, 4)
    path = write_config(replace={"sets = 3": "sets = [2, 4]", **DEFAULT_WIDTHS})
    fls = load_config(path).channels[0].fls_a.fls
    assert fls.n_sets == (2, 4) and fls.n_rules == 8
    np.testing.assert_allclose(fls.centers[0], [-1.0, 1.0])
    np.testing.assert_allclose(fls.centers[1], [-1.0, -1.0 / 3.0, 1.0 / 3.0, 1.0])
    for i, spacing in enumerate((2.0, 2.0 / 3.0)):
        np.testing.assert_allclose(fls.upper_width[i], 0.8 * spacing)
        np.testing.assert_allclose(fls.lower_width[i], 0.4 * spacing)
    assert main(["check", str(path)]) == 0
    assert "2 inputs, sets [2, 4], 8 rules" in capsys.readouterr().out


def test_table1_states_each_count_of_sets(write_config):
    """Table 1's "No. of MFs per input" row with the counts of sets = [2, 4], not only the largest."""
    path = write_config(replace={"sets = 3": "sets = [2, 4]", **DEFAULT_WIDTHS})
    text, _ = pipeline.table1(pipeline.load(path), duration=0.1)
    assert "| No. of MFs per input | 2, 4 | 2, 4 | 2, 4 |" in text.splitlines()


@pytest.mark.parametrize("sets, key, message", [
    ("[2, 3, 3]", "channel[0].fls_a.sets", "expected one count per input (2), got 3"),
    ("[3]", "channel[0].fls_a.sets", "expected one count per input (2), got 1"),
    ("[3, 1]", "channel[0].fls_a.sets[1]", "must be >= 2, got 1"),
    ("[2.5, 3]", "channel[0].fls_a.sets[0]", "expected an integer, got 2.5"),
    ("1", "channel[0].fls_a.sets", "must be >= 2, got 1"),
])
def test_sets_errors_name_the_entry(write_config, capsys, sets, key, message):
    path = write_config(replace={"sets = 3": f"sets = {sets}"})
    code, err = check(path, capsys)
    assert code == 2
    assert err == f"it3gen: error: {path}: {key}: {message}\n"


def test_counts_read_in_the_singular_and_the_plural(write_config, capsys):
    assert main(["check", str(EXAMPLES / "patrol_robot.toml")]) == 0
    out = capsys.readouterr().out
    assert "type3, 2 inputs, sets [3, 3], 9 rules" in out and "type3, 1 input, sets [3], 3 rules" in out
    code, err = check(write_config(replace={"lower_width = 0.4": "lower_width = [0.4]"}), capsys)
    assert code == 2 and "lower_width: has 1 entry, expected one per input (2)" in err
    assert (counted(1, "timeout"), counted(0, "timeout"), counted(1, "deadline miss", "deadline misses"),
            counted(2, "deadline miss", "deadline misses")) == ("1 timeout", "0 timeouts", "1 deadline miss",
                                                                  "2 deadline misses")


def test_missing_file_and_bad_toml(tmp_path, capsys):
    code, err = check(tmp_path / "absent.toml", capsys)
    assert code == 2 and "absent.toml" in err
    bad = tmp_path / "bad.toml"
    bad.write_text("ts = = 1\n")
    code, err = check(bad, capsys)
    assert code == 2 and "bad.toml" in err and "TOML" in err


def test_cli_error_has_no_traceback_in_a_fresh_process(write_config):
    proc = run_cli("check", str(write_config(replace={"ts = 0.001": "ts = 0"})))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "ts" in proc.stderr


def test_usage_error_exits_2():
    proc = run_cli("simulate")
    assert proc.returncode == 2


PLANT = 'model = "stepper_robot"'
TYPED_CASES = [
    # (replacements, full key, part of the message): references and disturbances, read with the config
    ({'kind = "sine"': 'kind = "step"', "frequency = 1.0": "filter_order = 1"},
     "channel[0].reference.filter_order", "must be >= the channel order 2"),
    ({"frequency = 1.0": "frequency = -1.0"}, "channel[0].reference.frequency", "must be > 0"),
    ({"frequency = 1.0": "time = 1.0"}, "channel[0].reference.time",
     "unknown key for a sine reference; known: kind, amplitude, frequency, phase, offset"),
    ({PLANT: PLANT + '\n[plant.disturbance]\nkind = "sine"\ninputs = ["torque"]'},
     "plant.disturbance.inputs", "inputs from ['force']"),
    ({PLANT: PLANT + '\n[plant.disturbance]\nkind = "gaussian"\nvariance = -1'},
     "plant.disturbance.variance", "must be >= 0"),
    ({PLANT: PLANT + '\n[plant.disturbance]\nkind = "gaussian"\namplitude = 1'},
     "plant.disturbance.amplitude", "unknown key for a gaussian disturbance"),
    ({PLANT: PLANT + "\nparams = { m = 0 }"}, "plant.params.m", "must be > 0"),
    ({PLANT: PLANT + "\nparams = { mass = 1 }"}, "plant.params.mass", "known: m, c_v, F_c, v_s"),
    ({PLANT: PLANT + "\ninitial_state = [0, 0, 0]"}, "plant.initial_state", "[position, velocity]"),
]


@pytest.mark.parametrize("replace, key, message", TYPED_CASES, ids=[c[1] for c in TYPED_CASES])
def test_reference_and_plant_errors_name_the_full_key(write_config, replace, key, message):
    path = write_config(replace=replace)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == key and message in info.value.message
    assert str(info.value) == f"{path}: {key}: {info.value.message}"


def test_references_and_disturbances_are_typed(write_config):
    cfg = load_config(write_config(replace={
        PLANT: PLANT + '\n[plant.disturbance]\nkind = "gaussian"\nvariance = 0.5\nseed = 3'}))
    assert cfg.channels[0].reference == SineReference(amplitude=0.2, frequency=1.0)
    assert cfg.plant.disturbance == Disturbance("gaussian", variance=0.5, seed=3)
    assert cfg.plant.seed == 3
    step = load_config(write_config(replace={'kind = "sine"': 'kind = "step"', "frequency = 1.0": "time = 0.5"}))
    assert step.channels[0].reference == StepReference(amplitude=0.2, time=0.5, filter_order=None)


@pytest.mark.parametrize("replace, args, key", [
    ({"ts = 0.001": "ts = 0"}, (), "ts"),                                               # reading
    ({"controller_poles = [-5, -5]": "Kc = [25, -10]"}, (), "channel[0].Kc"),          # design
    ({'output = "position"': 'output = "angle"'}, (), "channel[0].output"),           # the scenario
    ({"lower_width = 0.4": "lower_width = 0.2", "upper_width = 0.8": "upper_width = 0.6"},
     ("--fls", "type1"), "channel[0].fls_a.centers[0]"),                             # another FLS kind
], ids=["config", "design", "scenario", "fls-kind"])
def test_an_error_names_its_file_exactly_once(write_config, capsys, replace, args, key):
    path = write_config(replace=replace)
    code = main(["check", str(path), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(f"it3gen: error: {path}: {key}: ") and err.count("\n") == 1, err
    assert err.count(str(path)) == 1


def test_config_file_fills_in_a_missing_source_only():
    with pytest.raises(ConfigError) as info, config_file("outer.toml"), config_file("inner.toml"):
        raise ConfigError("channel[0].b", "must be > 0")
    assert str(info.value) == "inner.toml: channel[0].b: must be > 0"
    with pytest.raises(ConfigError) as info, config_file("design.toml"):
        raise ConfigError("--seed", "must be >= 0")           # an option, not in the file
    assert str(info.value) == "--seed: must be >= 0"


def test_sets_that_disagree_with_centers_are_refused(write_config):
    with pytest.raises(ConfigError) as info:
        load_config(write_config(replace={"sets = 3": "sets = 2\ncenters = [-1, 0, 1]"}))
    assert info.value.key == "channel[0].fls_a.sets" and "disagrees with the number of centers" in info.value.message
    agreeing = load_config(write_config(replace={"sets = 3": "sets = 3\ncenters = [-1, 0, 1]"}))
    assert list(agreeing.channels[0].fls_a.fls.n_sets) == [3, 3]
