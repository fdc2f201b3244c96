"""Bridge settings, command filtering, the lock-step schedule and the trial figures (pure)."""
import math

import numpy as np
import pytest

from mt_robot.contract.paramfile import ConfigError
from mt_robot.contract.paths import config_file
from mt_sim_bridge.sim.commands import BadCommand, CommandFilter, LockstepSchedule, Throttle
from mt_sim_bridge.sim.config import SETTINGS, config_from_values, defaults, read_params_file
from mt_sim_bridge.sim.terrain import SettingError
from mt_sim_bridge.sim.trial import TrialMeter

JOINTS = ["a", "b", "c"]


def test_defaults_build_a_config_and_match_the_world_and_terrain_defaults():
    config = config_from_values({})
    assert config.pacing == "lockstep"
    assert config.world.time_step == pytest.approx(1 / 240)
    assert config.steps_per_control == 1 and config.controls_per_publish == 4
    assert config.terrain.rugosity == 0.0 and config.terrain.seed == 0
    assert set(defaults()) == {s.name for s in SETTINGS}


def test_the_stack_params_file_section_is_valid():
    n_modules, robot_config, config = read_params_file(config_file("matter_transport.yaml"))
    assert n_modules == 6 and robot_config == ""
    assert config.terrain.rugosity == 0.17
    assert config.command_rate == 100.0


@pytest.mark.parametrize("name, value, message", [
    ("pacing", "slow", "one of"),
    ("rugosity", -0.2, "rugosity = -0.2"),
    ("terrain_seed", 1.5, "an integer"),
    ("terrain_extent", [0.0, 1.0], "list of 4"),
    ("start_pad", [-9.0, 0.1, -0.2, 0.2], "inside extent"),
    ("control_rate", 100.0, "whole number of time steps"),
    ("publish_rate", 50.0, "divides control_rate"),
    ("contact_on_force", 0.05, "contact_off_force"),
    ("time_step", 0.5, "a number from"),
])
def test_invalid_values_name_the_parameter(name, value, message):
    with pytest.raises(SettingError, match=message) as info:
        config_from_values({name: value})
    assert info.value.name == name



@pytest.mark.parametrize("name, value, allowed", [
    ("time_step", 0.5, "a number from 0.0001 to 0.01 s"),
    ("terrain_seed", -1, "an integer from 0 to 2147483647"),
    ("pacing", "slow", "one of ['fast', 'realtime', 'lockstep']"),
    ("wait_for_commander", 1, "true or false"),
    ("terrain_extent", [0.0, 1.0], "a list of 4 numbers [x_min, x_max, y_min, y_max]"),
    ("rugosity", float("nan"), "a number from 0.0 to 2.0"),
    ("contact_on_force", 0.05, "a finite number > contact_off_force (0.1) N"),
])
def test_a_refusal_is_the_vocabulary_line(name, value, allowed):
    with pytest.raises(SettingError) as info:
        config_from_values({name: value})
    assert str(info.value) == f"{name} = {value!r} is not allowed; expected {allowed}"

def test_unknown_parameters_are_rejected():
    with pytest.raises(ConfigError, match="unknown parameter"):
        config_from_values({"rugosty": 0.1})


def test_command_filter_merges_subsets_in_any_order():
    commands = CommandFilter(JOINTS)
    first = commands.accept(["c", "a"], [3.0, 1.0], [], 10)
    np.testing.assert_array_equal(first.positions, [1.0, 0.0, 3.0])
    np.testing.assert_array_equal(first.velocities, [0.0, 0.0, 0.0])
    second = commands.accept(["b"], [2.0], [0.5], 20)
    np.testing.assert_array_equal(second.positions, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(second.velocities, [0.0, 0.5, 0.0])
    assert second.stamp_ns == 20 and commands.rejected == 0


@pytest.mark.parametrize("names, positions, velocities, reason", [
    (["a", "x"], [0.0, 0.0], [], "unknown joint"),
    (["a", "a"], [0.0, 0.0], [], "named twice"),
    (["a", "b"], [0.0], [], "1 positions for 2 names"),
    (["a", "b"], [0.0, 0.0], [1.0], "1 velocities"),
    (["a"], [math.nan], [], r"^position of a = nan is not allowed; expected a finite number$"),
    (["b", "a"], [0.0, 1.0], [0.0, math.inf],
     r"^velocity of a = inf is not allowed; expected a finite number$"),
    ([], [], [], "no joint names"),
])
def test_bad_commands_are_counted_and_change_nothing(names, positions, velocities, reason):
    commands = CommandFilter(JOINTS)
    good = commands.accept(JOINTS, [1.0, 2.0, 3.0], [], 5)
    with pytest.raises(BadCommand, match=reason):
        commands.accept(names, positions, velocities, 6)
    assert commands.rejected == 1 and commands.command is good


def test_lockstep_schedule_matches_the_gait_ticker_grid():
    """A 100 Hz timer on a 240 Hz clock fires at the first step at or after each 10 ms."""
    schedule = LockstepSchedule(100.0)
    steps = [round(k * 1e9 / 240) for k in range(25)]
    fired = [now for prev, now in zip(steps, steps[1:]) if schedule.due(prev, now)]
    assert fired == [12500000, 20833333, 33333333, 41666667, 50000000, 62500000, 70833333,
                     83333333, 91666667, 100000000]
    assert LockstepSchedule(240.0).period_ns == 4166667    # round(1e9 / 240)


def test_throttle():
    now = [0.0]
    throttle = Throttle(2.0, clock=lambda: now[0])
    seen = []
    for t in (0.0, 1.0, 2.5, 3.0, 4.6):
        now[0] = t
        seen.append(throttle.ready())
    assert seen == [True, False, True, False, True]


def test_trial_meter_measures_the_steady_part():
    meter = TrialMeter(body_length=0.3, start_time=0.0, x0=0.0, y0=0.0)
    meter.set_steady_from(1.0)
    for k in range(1, 401):
        t = k * 0.01
        x = 0.0 if t <= 1.0 else 0.06 * (t - 1.0)   # still during the ramp, then 6 cm/s
        meter.sample(t, x, 0.001 * t)
        meter.add_time(0.001, 0.0005)
    summary = meter.summary(period=2.0, outcome="completed")
    assert summary.distance == pytest.approx(0.18)
    assert summary.speed == pytest.approx(0.06)
    assert summary.bl_per_cycle == pytest.approx(0.06 * 2.0 / 0.3)
    assert summary.real_time_factor == pytest.approx(10.0)
    assert summary.cpu_factor == pytest.approx(20.0)
    assert "0.4000 body lengths per cycle" in summary.line()
    unperiodic = meter.summary(period=None, outcome="running")
    assert unperiodic.bl_per_cycle is None
    assert "m/s (body lengths per cycle unknown: no gait period) (from t" in unperiodic.line()


def test_serialized_commands_are_decoded_checked_and_merged():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    commands = CommandFilter(JOINTS)
    msg = JointState(name=["c", "a"], position=[3.0, 1.0], velocity=[0.3, 0.1])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 2, 5
    command = commands.accept_serialized(serialize_message(msg))
    np.testing.assert_array_equal(command.positions, [1.0, 0.0, 3.0])
    np.testing.assert_array_equal(command.velocities, [0.1, 0.0, 0.3])
    assert command.stamp_ns == 2_000_000_005
    msg.position = [4.0, math.nan]   # same names, a bad value: rejected, counted
    with pytest.raises(BadCommand, match="^position of a = nan is not allowed; expected a "
                                         "finite number$"):
        commands.accept_serialized(serialize_message(msg))
    with pytest.raises(BadCommand, match="malformed message: truncated"):
        commands.accept_serialized(serialize_message(msg)[:60])
    assert commands.rejected == 2 and commands.command is command


def test_a_command_stamped_on_another_clock_is_rejected():
    """A commander with use_sim_time off stamps the wall clock (1.8e9 s): lock-step took
    each such command as the one due at every step and ran free, saying nothing."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    commands = CommandFilter(JOINTS)
    msg = JointState(name=["a"], position=[1.0])
    msg.header.stamp.sec = 1_798_171_990
    with pytest.raises(BadCommand, match=r"^stamped t = 1798171990\.000 s, 1798171980\.000 s "
                                         r"after the sim clock \(t = 10\.000 s\): is its "
                                         r"commander on use_sim_time\?$"):
        commands.accept_serialized(serialize_message(msg), 10_000_000_000)
    assert commands.rejected == 1 and commands.command.stamp_ns == -1
    msg.header.stamp.sec, msg.header.stamp.nanosec = 10, 900_000_000   # within 1 s: taken
    assert commands.accept_serialized(serialize_message(msg), 10_000_000_000).stamp_ns == \
        10_900_000_000


def test_a_repeated_name_list_is_checked_once_but_a_changed_one_again():
    commands = CommandFilter(JOINTS)
    commands.accept(("a", "b"), [1.0, 2.0], [], 1)
    commands.accept(("a", "b"), [3.0, 4.0], [], 2)
    np.testing.assert_array_equal(commands.command.positions, [3.0, 4.0, 0.0])
    with pytest.raises(BadCommand, match="named twice"):
        commands.accept(("b", "b"), [1.0, 2.0], [], 3)
    with pytest.raises(BadCommand, match="not a number"):
        commands.accept(("a",), ["x"], [], 4)
    assert commands.rejected == 2 and commands.command.stamp_ns == 2


def test_array_parameters_as_rclpy_hands_them_live():
    """A live change of a double-array parameter arrives as array('d'), not a list."""
    from array import array
    config = config_from_values({**defaults(), "terrain_extent": array("d", [-1.3, 3.0, -0.8,
                                                                             0.8]),
                                 "start_pad": array("d", [-1.3, 0.2, -0.3, 0.3])})
    assert config.terrain.extent == (-1.3, 3.0, -0.8, 0.8)
    with pytest.raises(SettingError, match="terrain_extent"):
        config_from_values({**defaults(), "terrain_extent": "-1, 3, -1, 1"})


def test_a_trial_that_ends_before_its_steady_part_has_no_speed():
    """A 5 s trial whose gait ramp ends at 5 s: no steady speed, said so (it used to report
    'speed 0.00000 m/s (from t = 5.000 s)')."""
    meter = TrialMeter(body_length=0.3, start_time=0.0, x0=0.0, y0=0.0)
    meter.set_steady_from(5.0)
    for k in range(1, 501):
        meter.sample(k * 0.01, 0.01 * k * 0.01, 0.0)
    summary = meter.summary(period=2.0, outcome="completed")
    assert summary.speed is None and summary.bl_per_cycle is None
    assert "no steady speed (the trial ended before the gait's start ramp did, at t = " \
        "5.000 s)" in summary.line()
    assert summary.as_dict()["speed"] is None
