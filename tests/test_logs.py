"""Firmware without a plant model: logs (``--profile-from``), ranges in the config, and where each range came from."""

import json
from pathlib import Path

import numpy as np
import pytest

from codegen import pipeline
from codegen.cli import build_parser
from codegen.config import load_config
from codegen.errors import ConfigError
from codegen.logs import read_log
from codegen.pipeline import CodegenOptions
from codegen.profile import profile, profile_log, signal_names
from codegen.simulate import build_scenario, run, write_outputs
from hil import protocol as P

from conftest import EXAMPLES, MINIMAL_CONFIG, run_cli

PLANT_TABLE = '[plant]\nmodel = "stepper_robot"\n\n'
NO_PLANT = {PLANT_TABLE: ""}


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """0.5 s of the minimal design's float closed loop: its scenario and its trace.csv."""
    tmp = tmp_path_factory.mktemp("trace")
    path = tmp / "design.toml"
    path.write_text(MINIMAL_CONFIG)
    scenario = build_scenario(load_config(path), duration=0.5)
    write_outputs(run(scenario), tmp, plots=False)
    return scenario, tmp / "trace.csv"


def _log_text(rows: list[str], header: str = "t,y[x]") -> str:
    return "\n".join([header, *rows]) + "\n"


# ---------------------------------------------------------------- reading


def test_a_trace_is_a_log_and_r_is_differentiated(trace):
    scenario, path = trace
    log = read_log(path, scenario.config)
    exact = scenario.references[0][:log.rows]
    assert log.rows == scenario.n_steps
    assert np.allclose(log.t, np.arange(log.rows) * scenario.config.ts)
    assert np.allclose(log.refs[0][:, 0], exact[:, 0], rtol=0, atol=1e-9)
    # r' and r'' of the sine from the Savitzky-Golay differentiator
    err = np.max(np.abs(log.refs[0] - exact), axis=0) / np.max(np.abs(exact), axis=0)
    assert err[1] < 1e-6 and err[2] < 1e-3


def test_without_r_the_config_reference_is_used(tmp_path, write_config):
    cfg = load_config(write_config())
    path = tmp_path / "log.csv"
    path.write_text(_log_text([f"{k * 0.001:.3f},{0.01 * k}" for k in range(50)]))
    log = read_log(path, cfg)
    expected = build_scenario(cfg, duration=0.049).references[0]
    assert np.array_equal(log.refs[0], expected) and np.allclose(log.y[:, 0], 0.01 * np.arange(50))


@pytest.mark.parametrize("text, where", [
    ("", "is empty"),
    (_log_text([]), "too short: 0 data rows"),
    (_log_text(["0,0"]), "too short: 1 data row,"),
    (_log_text(["0,0", "0.001,0"], header="t,y[z]"), "line 1: no column y[x]; the header has t, y[z]"),
    (_log_text(["0,0,0", "0.001,0,0"], header="t,y[x],y[x]"), "line 1: column y[x] appears 2 times"),
    (_log_text(["0,0", "0.001,abc"]), "line 3, column y[x]: 'abc' is not a number"),
    (_log_text(["0,0", "0.001,"]), "line 3, column y[x]: '' is not a number"),
    (_log_text(["0,0", "0.001,nan"]), "line 3, column y[x]: 'nan' is not a finite number"),
    (_log_text(["0,0", "0.001,0", "0.002"]), "line 4: the header has 2 columns, this line 1"),
    (_log_text(["0,0", "0.001,0", "0.003,0"]), "line 4, column t: t = 0.003 is 0.002 s after the row before"),
    (_log_text(["0,0,0", "0.001,0,0"], header="t,y[x],r[x]"), "column r[x]: too short to differentiate: 2 rows"),
])
def test_bad_logs_name_the_file_line_and_column(tmp_path, write_config, text, where):
    cfg = load_config(write_config())
    path = tmp_path / "log.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        read_log(path, cfg)
    assert str(err.value).startswith(f"{path}: ") and where in str(err.value)


def test_a_bad_log_is_one_line_exit_2_and_keeps_the_output(tmp_path, write_config):
    config = write_config(MINIMAL_CONFIG.replace(PLANT_TABLE, ""))
    log = tmp_path / "log.csv"
    log.write_text(_log_text(["0,0", "0.001,x"]))
    out = tmp_path / "gen"
    out.mkdir()
    (out / "kept.txt").write_text("mine")
    proc = run_cli("generate", str(config), "--profile-from", str(log), "--out", str(out), "--quiet", "--force")
    assert proc.returncode == 2
    assert proc.stderr == f"it3gen: error: {log}: line 3, column y[x]: 'x' is not a number\n"
    assert {p.name: p.read_text() for p in out.iterdir()} == {"kept.txt": "mine"}     # no marker left either


def test_every_codegen_command_takes_profile_from():
    parser = build_parser()
    for argv in (["generate", "c.toml", "--out", "o"], ["verify", "c.toml"], ["build", "c.toml", "--target", "host",
                 "--out", "o"], ["hil", "c.toml", "--target", "host"], ["bench", "c.toml", "--target", "stm32f1"]):
        assert parser.parse_args([*argv, "--profile-from", "run/trace.csv"]).profile_from == Path("run/trace.csv")


# ---------------------------------------------------------------- ranges


def test_the_replayed_log_has_the_ranges_of_the_closed_loop(trace):
    """Open loop on the trace of a closed loop: the same controller states, so the same ranges."""
    scenario, path = trace
    replayed = profile_log(scenario.controller, read_log(path, scenario.config))
    profiled = profile(scenario)
    assert replayed.keys() == profiled.keys()
    for name, value in profiled.items():
        assert replayed[name] == pytest.approx(value, rel=1e-3, abs=1e-12), name


def test_without_a_plant_the_c_comes_from_the_log_alone(trace, tmp_path):
    """The plant does not enter the plan when a log is given: the same C with and without [plant]."""
    _, log = trace
    files = {}
    for name, text in (("with", MINIMAL_CONFIG), ("without", MINIMAL_CONFIG.replace(PLANT_TABLE, ""))):
        (tmp_path / name).mkdir()
        (tmp_path / name / "design.toml").write_text(text)
        generated = pipeline.generate(load_config(tmp_path / name / "design.toml"), tmp_path / name / "gen",
                                      CodegenOptions(profile_from=log))
        files[name] = {f: (generated.out / f).read_bytes() for f in generated.files}
        plan = json.loads(files[name]["plan.json"])
        assert plan["log"] == str(log)
        assert {row["origin"] for row in plan["signals"]} == {"log", "declared", "unit"}
    assert files["with"] == files["without"]


def _missing_ranges(config, out: Path) -> list[str]:
    """The signals the error of a plan without ranges names."""
    with pytest.raises(ConfigError) as err:
        pipeline.generate(config, out)
    message = str(err.value)
    assert message.startswith("channel[0].ranges: no [plant] to profile the signals and no range given for ")
    assert message.endswith("; give a log of the robot (--profile-from LOG.csv) or the [low, high] of each in "
                            "[channel.ranges] (docs/fixed-point.md)")
    assert not out.exists()
    return message[message.index(" given for ") + 11:message.index("; give")].split(", ")


def test_without_plant_or_log_the_missing_ranges_are_named(write_config, tmp_path):
    config = load_config(write_config(MINIMAL_CONFIG.replace(PLANT_TABLE, "")))
    assert set(_missing_ranges(config, tmp_path / "gen")) == {
        "y", "r0", "r1", "r2", "ehat0", "ehat1", "e1", "etilde1", "xhat0", "xhat1", "s", "PcLo_ehat", "cross_num",
        "cross", "brace", "u_s", "numerator"}


def _ranges_table(values: dict[str, float]) -> str:
    return "\n[channel.ranges]\n" + "".join(f"{name} = [{-v!r}, {v!r}]\n" for name, v in values.items())


def test_ranges_in_the_config_size_the_signals(trace, write_config, tmp_path):
    scenario, _ = trace
    measured = {key[len("c0_"):]: v for key, v in profile(scenario).items()}
    no_plant = MINIMAL_CONFIG.replace(PLANT_TABLE, "")
    needed = _missing_ranges(load_config(write_config(no_plant)), tmp_path / "none")
    *first, last = needed
    partial = load_config(write_config(no_plant + _ranges_table({n: measured[n] for n in first})))
    assert _missing_ranges(partial, tmp_path / "partial") == [last]
    given = {n: 2 * measured[n] for n in needed} | {"s": 7.0}
    plan = pipeline.generate(load_config(write_config(no_plant + _ranges_table(given))), tmp_path / "gen").plan
    signals = plan.channels[0].signals
    assert signals["s"].origin == "config" and signals["s"].range == 7.0 * plan.headroom
    assert signals["y"].range == max(given["y"], 1.0) * plan.headroom        # inputs keep a range of at least 1
    assert {s.origin for s in signals.values()} == {"config", "declared", "unit"}


def test_ranges_in_the_config_override_the_log(trace, write_config, tmp_path):
    _, log = trace
    config = load_config(write_config(MINIMAL_CONFIG + _ranges_table({"u_s": 3.0})))
    signals = pipeline.generate(config, tmp_path / "gen", CodegenOptions(profile_from=log)).plan.channels[0].signals
    assert signals["u_s"].origin == "config" and signals["u_s"].range == 3.0 * 4
    assert signals["e1"].origin == "log"


def test_a_range_of_an_unknown_signal_lists_the_known_ones(write_config):
    with pytest.raises(ConfigError) as err:
        load_config(write_config(MINIMAL_CONFIG + "\n[channel.ranges]\nspeed = [-1, 1]\n"))
    assert str(err.value).endswith("channel[0].ranges.speed: unknown signal; the signals are "
                                   + ", ".join(signal_names(2)))
    with pytest.raises(ConfigError, match=r"channel\[0\].ranges.y: expected \[low, high\] with low < high"):
        load_config(write_config(MINIMAL_CONFIG + "\n[channel.ranges]\ny = [1, -1]\n"))


# ---------------------------------------------------------------- commands without a plant


def test_check_without_a_plant(write_config):
    proc = run_cli("check", str(write_config(MINIMAL_CONFIG.replace(PLANT_TABLE, ""))))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0].endswith("ts = 0.001 s, duration = 2 s, no plant")


def test_verify_on_a_log_without_a_plant(trace, write_config, tmp_path):
    """Open loop on the log, within its tolerance; the closed loop said to be skipped, not passed."""
    _, log = trace
    config = load_config(write_config(MINIMAL_CONFIG.replace(PLANT_TABLE, "")))
    summary = pipeline.verify(config, tmp_path / "verify", CodegenOptions(profile_from=log))
    assert summary["open_loop_on"] == f"log {log}" and summary["steps"] == 500
    assert summary["u_max_err_rel"] <= summary["tolerances"]["u_max_err_rel"]
    assert summary["overflow_count"] == 0 and summary["passed"]
    assert summary["closed_loop"] == {"skipped": "the config has no [plant]"}
    assert summary["closed_loop_rms_rel_diff"] is None
    assert json.loads((tmp_path / "verify" / "verify.json").read_text())["closed_loop"] == summary["closed_loop"]
    assert not (tmp_path / "verify" / "verify_closed_loop.png").exists()


def test_commands_that_need_the_plant_say_so(write_config, tmp_path):
    config = load_config(write_config(MINIMAL_CONFIG.replace(PLANT_TABLE, "")))
    with pytest.raises(ConfigError, match=r"plant: verify compares .* give --profile-from LOG.csv"):
        pipeline.verify(config, tmp_path / "verify")
    with pytest.raises(ConfigError, match=r"plant: a bench image replays .* give --profile-from LOG.csv"):
        pipeline.bench_measurements(config, CodegenOptions())
    with pytest.raises(ConfigError, match=r"plant: a closed loop needs a plant model"):
        pipeline.hil(config, tmp_path / "hil", pipeline.HilOptions(target="host"))


def test_a_bench_image_without_a_plant_replays_the_log(trace, write_config):
    _, log = trace
    config = load_config(write_config(MINIMAL_CONFIG.replace(PLANT_TABLE, "")))
    replayed = pipeline.bench_measurements(config, CodegenOptions(profile_from=log))
    expected = read_log(log, config).measurements()
    assert len(replayed) == 500
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1][0], b[1][0]) for a, b in zip(replayed, expected))


# ---------------------------------------------------------------- the demonstration


@pytest.mark.slow
@pytest.mark.emulator
def test_firmware_from_a_log_controls_the_plant_that_made_it(tmp_path):
    """Example 2 without its plant, its C from a 2 s trace of the plant: the same C as with the plant,
    and the image closes the loop on QEMU STM32F1 within the HIL tolerances."""
    text = (EXAMPLES / "flexible_joint.toml").read_text()
    without = text[:text.index("[plant]")] + text[text.index("[[channel]]"):]
    assert "order = 4" in without
    configs = {}
    for name, body in (("with", text), ("without", without)):
        (tmp_path / name).mkdir()
        configs[name] = tmp_path / name / "robot.toml"
        configs[name].write_text(body)
    proc = run_cli("simulate", str(configs["with"]), "--duration", "2", "--out", str(tmp_path / "sim"),
                   "--no-plots", "--quiet")
    assert proc.returncode == 0, proc.stderr
    log = tmp_path / "sim" / "trace.csv"
    for name, config in configs.items():
        proc = run_cli("generate", str(config), "--profile-from", str(log), "--out", str(tmp_path / name / "gen"),
                       "--quiet")
        assert proc.returncode == 0, proc.stderr
    for f in ("ctl_controller.c", "ctl_controller.h", "layout.json", "plan.json"):
        assert (tmp_path / "with" / "gen" / f).read_bytes() == (tmp_path / "without" / "gen" / f).read_bytes(), f
    proc = run_cli("hil", str(configs["with"]), "--target", "qemu-stm32f1", "--profile-from", str(log),
                   "--duration", "2", "--out", str(tmp_path / "hil"), "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    generated = tmp_path / "hil" / "firmware" / "gen"
    from_log = (tmp_path / "without" / "gen" / "ctl_controller.c").read_bytes()
    assert (generated / "ctl_controller.c").read_bytes() == from_log      # the image hil ran is the log's C
    hil = json.loads((tmp_path / "hil" / "hil.json").read_text())
    assert hil["T"] == pytest.approx(2.0) and hil["frames"] >= 2000
    assert hil["closed_loop_rms_rel_diff"] <= 0.02
    assert hil["crc_errors"] == 0 and hil["timeouts"] == 0 and hil["board_rx_errors"] == 0
    assert hil["overflow_count"] == 0 and hil["faults"] & ~int(P.Fault.DEADLINE_MISS) == 0
