"""[robot]: the patrol robot's section of a design file (codegen/config.py, read_robot) and design_config."""

import copy
import math
from dataclasses import fields

import pytest

from codegen.cli import main
from codegen.config import (SHARP_GP2Y0A02_CURVE, RobotConfig, apply_overrides, load_config, parse_config,
                            parse_toml)
from codegen.errors import ConfigError
from codegen.robot import design_config

from conftest import EXAMPLES

EXAMPLE = EXAMPLES / "patrol_robot.toml"


def _data(robot: dict | None = None) -> dict:
    """The example's document with [robot] replaced (None: removed)."""
    data = parse_toml(EXAMPLE.read_text())
    del data["robot"]
    if robot is not None:
        data["robot"] = robot
    return data


def test_defaults():
    robot = parse_config(_data({})).robot
    assert (robot.ts, robot.measurement, robot.wheel_diameter, robot.steps_per_rev, robot.microsteps) == \
        (0.0025, "odometry", 0.07, 200, 4)
    assert (robot.max_step_rate, robot.max_acceleration, robot.telemetry_rate, robot.on_fault,
            robot.fault_periods, robot.reference_bytes) == (4400, 4.0, 50.0, "stop", 5, 2048)
    assert robot.mass == 1.5                                    # the plant's m (stepper_robot's default)
    rf = robot.rangefinder
    assert (rf.wall_distance, rf.min_distance, rf.max_distance, rf.median) == (0.8, 0.2, 1.5, 5)
    assert rf.calibration == SHARP_GP2Y0A02_CURVE
    assert robot.obstacle.distance == 0.25 and robot.lost_steps.threshold == 0.04
    imu = robot.imu
    assert (imu.dlpf, imu.accel_range_g, imu.gyro_range_dps, imu.axis, imu.sign) == (3, 2, 250, "x", 1)
    assert (robot.fused.crossover, robot.fused.damping) == (2.0, 0.7)
    v = robot.virtual
    assert (v.holding_torque, v.rotor_inertia, v.pull_out_speed, v.motor_damping, v.slope) == \
        (0.45, 5.7e-6, 60.0, 0.002, 0.0)
    assert (v.range_noise, v.imu_accel_noise, v.imu_accel_bias, v.imu_gyro_noise) == (0.01, 0.05, 0.1, 0.01)
    assert v.seed == 7                                          # the disturbance's seed
    assert robot.telemetry_every == 8 and math.isclose(robot.metres_per_microstep, math.pi * 0.07 / 800)


def test_no_robot_section_is_none():
    assert parse_config(_data()).robot is None


def test_the_example_parses_and_spells_out_the_defaults():
    robot = load_config(EXAMPLE).robot
    assert isinstance(robot, RobotConfig) and robot.ts == 0.0025 and robot.measurement == "odometry"
    assert robot == parse_config(_data({})).robot


def test_mass_and_seed_follow_the_plant():
    data = apply_overrides(_data({}), ["plant.params.m=2.5", "plant.disturbance.seed=11"])
    robot = parse_config(data).robot
    assert robot.mass == 2.5 and robot.virtual.seed == 11
    data = apply_overrides(_data({"mass": 3.0, "virtual": {"seed": 4}}), ["plant.params.m=2.5"])
    robot = parse_config(data).robot
    assert robot.mass == 3.0 and robot.virtual.seed == 4


def test_mass_is_required_without_a_plant_parameter_m():
    data = _data({})
    data["plant"] = {"model": "equations", "states": ["p", "v"], "inputs": ["force"], "outputs": {"position": "p"},
                     "rhs": ["v", "force / 2"]}
    data["channel"][0].pop("fls_b")
    data["channel"][0]["b"] = 0.5
    data["channel"][0].pop("adaptation")
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert err.value.key == "robot.mass" and "required" in err.value.message
    data["robot"]["mass"] = 2.0
    assert parse_config(data).robot.mass == 2.0


BAD = [   # (override, the key the error names)
    ("robot.ts=0", "robot.ts"),
    ("robot.ts=0.0020005", "robot.ts"),                         # not a whole number of microseconds
    ("robot.ts=2.0", "robot.ts"),
    ('robot.ts="fast"', "robot.ts"),
    ('robot.measurement="gps"', "robot.measurement"),
    ("robot.wheel_diameter=-0.07", "robot.wheel_diameter"),
    ("robot.wheel_diameter=10000.0", "robot.wheel_diameter"),   # microsteps beyond 65536 um
    ("robot.steps_per_rev=0", "robot.steps_per_rev"),
    ("robot.steps_per_rev=200.5", "robot.steps_per_rev"),
    ("robot.microsteps=3", "robot.microsteps"),
    ("robot.microsteps=true", "robot.microsteps"),
    ("robot.mass=0", "robot.mass"),
    ("robot.mass=1e-9", "robot.mass"),                          # microsteps/s^2 per N beyond Q16
    ("robot.max_step_rate=65536", "robot.max_step_rate"),
    ("robot.max_step_rate=0", "robot.max_step_rate"),
    ("robot.max_acceleration=-1.0", "robot.max_acceleration"),
    ("robot.max_acceleration=1e9", "robot.max_acceleration"),   # microsteps/s^2 beyond int32
    ("robot.telemetry_rate=0", "robot.telemetry_rate"),
    ("robot.telemetry_rate=300.0", "robot.telemetry_rate"),     # 1.67 periods between frames
    ("robot.telemetry_rate=1000.0", "robot.telemetry_rate"),    # half a period
    ('robot.on_fault="explode"', "robot.on_fault"),
    ("robot.fault_periods=0", "robot.fault_periods"),
    ("robot.fault_periods=256", "robot.fault_periods"),
    ("robot.reference_bytes=10", "robot.reference_bytes"),
    ("robot.reference_bytes=100000", "robot.reference_bytes"),
    ("robot.reference_tolerance=0", "robot.reference_tolerance"),
    ("robot.reference_tolerance=1.5", "robot.reference_tolerance"),
    ('robot.colour="red"', "robot.colour"),
    ("robot.rangefinder.wall_distance=0.1", "robot.rangefinder.wall_distance"),   # outside the window
    ("robot.rangefinder.min_distance=0.1", "robot.rangefinder.min_distance"),     # off the curve
    ("robot.rangefinder.max_distance=0.15", "robot.rangefinder.max_distance"),    # below min_distance
    ("robot.rangefinder.max_distance=2.0", "robot.rangefinder.max_distance"),     # off the curve
    ("robot.rangefinder.median=4", "robot.rangefinder.median"),
    ("robot.rangefinder.median=9", "robot.rangefinder.median"),
    ("robot.rangefinder.calibration=[[1.0, 0.2]]", "robot.rangefinder.calibration"),
    ('robot.rangefinder.calibration="curve"', "robot.rangefinder.calibration"),
    ("robot.rangefinder.calibration=[[2.0, 0.1], [2.5, 1.6]]", "robot.rangefinder.calibration[1]"),  # volts rise
    ("robot.rangefinder.calibration=[[2.0, 0.1], [1.0, 0.1]]", "robot.rangefinder.calibration[1]"),  # metres stay
    ("robot.rangefinder.calibration=[[6.0, 0.1], [1.0, 1.6]]", "robot.rangefinder.calibration[0]"),  # > 5 V
    ("robot.rangefinder.calibration=[[2.0, 0.1], [1.0]]", "robot.rangefinder.calibration[1]"),
    ("robot.rangefinder.extra=1", "robot.rangefinder.extra"),
    ("robot.obstacle.distance=-0.1", "robot.obstacle.distance"),
    ("robot.obstacle.distance=3.0", "robot.obstacle.distance"),                   # off the curve
    ("robot.lost_steps.threshold=0", "robot.lost_steps.threshold"),
    ("robot.imu.dlpf=7", "robot.imu.dlpf"),
    ("robot.imu.accel_range_g=3", "robot.imu.accel_range_g"),
    ("robot.imu.accel_range_g=2.0", "robot.imu.accel_range_g"),
    ("robot.imu.gyro_range_dps=300", "robot.imu.gyro_range_dps"),
    ('robot.imu.axis="w"', "robot.imu.axis"),
    ("robot.imu.sign=0", "robot.imu.sign"),
    ("robot.imu.sign=true", "robot.imu.sign"),
    ("robot.fused.crossover=0", "robot.fused.crossover"),
    ("robot.fused.crossover=100.0", "robot.fused.crossover"),   # K2 = w^2 ts = 20
    ("robot.fused.damping=0", "robot.fused.damping"),
    ("robot.fused.damping=0.0001", "robot.fused.damping"),      # K1 below 2^-16
    ("robot.virtual.holding_torque=0", "robot.virtual.holding_torque"),
    ("robot.virtual.rotor_inertia=-1.0", "robot.virtual.rotor_inertia"),
    ("robot.virtual.pull_out_speed=0", "robot.virtual.pull_out_speed"),
    ("robot.virtual.motor_damping=-1.0", "robot.virtual.motor_damping"),
    ("robot.virtual.slope=95.0", "robot.virtual.slope"),
    ("robot.virtual.range_noise=-0.1", "robot.virtual.range_noise"),
    ("robot.virtual.imu_accel_noise=-1.0", "robot.virtual.imu_accel_noise"),
    ('robot.virtual.imu_accel_bias="x"', "robot.virtual.imu_accel_bias"),
    ("robot.virtual.imu_gyro_noise=-1.0", "robot.virtual.imu_gyro_noise"),
    ("robot.virtual.seed=-1", "robot.virtual.seed"),
    ("robot.virtual.wind=1.0", "robot.virtual.wind"),
    ("robot.imu=3", "robot.imu"),
]


@pytest.mark.parametrize("override, key", BAD, ids=[b[0] for b in BAD])
def test_each_bad_key_is_one_error_naming_it(override, key):
    data = apply_overrides(parse_toml(EXAMPLE.read_text()), [override])
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert err.value.key == key, str(err.value)


def test_too_many_robot_periods_name_robot_ts():
    data = apply_overrides(parse_toml(EXAMPLE.read_text()), ["duration=300.0", "robot.ts=0.0001"])
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert err.value.key == "robot.ts"


def test_a_bad_key_on_the_command_line_is_one_line_and_exit_2(capsys):
    assert main(["check", str(EXAMPLE), "--set", "robot.rangefinder.median=4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "patrol_robot.toml" in err and "robot.rangefinder.median" in err


def test_the_stability_bound_of_the_fused_filter_is_the_one_stated():
    """The filter's update is stable iff crossover ts < 2 damping: at ts = 20 ms and damping 0.05, 4.9 rad/s
    is accepted and 5 rad/s refused, with both gains representable (K2 = w^2 ts = 0.48, 0.5)."""
    def robot(crossover):
        return _data({"ts": 0.02, "telemetry_rate": 25.0, "fused": {"crossover": crossover, "damping": 0.05}})
    assert parse_config(robot(4.9)).robot.fused.crossover == 4.9
    with pytest.raises(ConfigError) as err:
        parse_config(robot(5.0))
    assert err.value.key == "robot.fused.crossover" and "unstable" in err.value.message


def test_design_config_changes_ts_only():
    config = load_config(EXAMPLE)
    design = design_config(config)
    assert config.ts == 0.001 and design.ts == config.robot.ts == 0.0025
    assert design.robot == config.robot and design.duration == config.duration and design.source == config.source
    expected_raw = copy.deepcopy(config.raw)
    expected_raw["ts"] = 0.0025
    assert design.raw == expected_raw
    for a, b in zip(config.channels, design.channels, strict=True):
        for f in fields(a):
            if f.name not in ("fls_a", "fls_b"):
                assert getattr(a, f.name) == getattr(b, f.name), f.name
        assert a.fls_a.spec() == b.fls_a.spec() and a.fls_b.spec() == b.fls_b.spec()
    assert design.plant.params == config.plant.params and design.plant.model == config.plant.model


def test_design_config_needs_a_robot_section():
    with pytest.raises(ConfigError) as err:
        design_config(parse_config(_data()))
    assert err.value.key == "robot"
