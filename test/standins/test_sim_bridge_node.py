"""sim_bridge_node end to end: separate processes, checked by an independent observer.

The lock-step trial runs gait_node and sim_bridge_node as the bring-up does (sim time,
bridge ends the trial at max_sim_time); a second identical run must give the same odometry.
"""
import json
import math
import re
import signal

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rclpy.duration import Duration
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from test_support.processes import NodeProcess
from test_support.ros import LATCHED, SpinningNode, wait_until

N = 6                # the smallest robot whose default stepping keeps every stance foot loaded
TRIAL = 4.0          # s of sim time
PERIOD = 1.0         # s, gait period
GAIT = ["-p", f"period:={PERIOD}", "-p", "ramp_time:=0.5"]
COMMON = ["-p", "use_sim_time:=true", "-p", f"n_modules:={N}"]


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def run_lockstep_trial() -> dict:
    """One lock-step trial; returns what an observer saw and the bridge's output."""
    observer = SpinningNode("trial_observer")
    try:
        seen = {name: observer.collect(topic, kind, 5000) for name, topic, kind in (
            ("clock", "/clock", Clock), ("states", "joint_states", JointState),
            ("commands", "joint_commands", JointState),
            ("measured", "contacts/measured", JointState),
            ("intended", "contacts/intended", JointState), ("odom", "odom", Odometry))}
        seen["settings"] = observer.collect("sim_settings", String, LATCHED)
        seen["summary"] = observer.collect("trial_summary", String, LATCHED)
        seen["description"] = observer.collect("robot_description", String, LATCHED)
        # The bridge is paused at t = 0 until the observer has matched gait_node (its latched
        # gait_parameters arrived), so the trial, which may take only a second, is seen whole.
        parameters = observer.collect("gait_parameters", String, LATCHED)
        with NodeProcess("sim_bridge_node", "--ros-args", *COMMON, "-p", "pacing:=lockstep",
                         "-p", f"max_sim_time:={TRIAL}") as bridge:
            observer.wait_for_publisher("odom")
            assert observer.call(Trigger, "/sim_bridge_node/pause", Trigger.Request()).success
            with NodeProcess("gait_node", "--ros-args", *COMMON, *GAIT) as gait:
                wait_until(lambda: parameters, 30, "gait_parameters from gait_node")
                for topic in ("joint_commands", "contacts/intended"):
                    observer.wait_for_publisher(topic)
                assert observer.call(Trigger, "/sim_bridge_node/resume",
                                     Trigger.Request()).success
                code = bridge.wait(timeout=240)   # lock-step slows down with the load
                seen["gait_output"] = gait.output()
            seen["bridge_code"], seen["bridge_output"] = code, bridge.output()
        wait_until(lambda: seen["settings"] and seen["description"] and seen["summary"]
                   and '"completed"' in seen["summary"][-1][1].data, 10, "latched topics")
        return seen
    finally:
        observer.close()


@pytest.fixture(scope="module")
def trial():
    """The lock-step trial, once for the module. It starts before the function-scoped check
    of the ``ros`` marker runs (conftest), so every test using it carries the marker."""
    return run_lockstep_trial()


@pytest.mark.ros
def test_trial_ends_at_max_sim_time_with_a_summary(trial):
    assert trial["bridge_code"] == 0, trial["bridge_output"]
    summary = re.search(r"trial completed: ([\d.]+) s sim, distance travelled ([-\d.]+) m.*= "
                        r"([-\d.]+) body lengths per cycle.*real-time factor ([\d.]+)",
                        trial["bridge_output"])
    assert summary, trial["bridge_output"]
    sim, distance, per_cycle, rtf = map(float, summary.groups())
    assert sim == pytest.approx(TRIAL)
    assert distance > 0.3 and 0.3 < per_cycle < 1.0 and rtf > 0.5
    latched = json.loads(trial["summary"][-1][1].data)
    assert latched["outcome"] == "completed" and latched["sim_time"] == pytest.approx(TRIAL)
    assert latched["distance"] == pytest.approx(distance, abs=1e-4)
    assert latched["rejected_commands"] == 0


@pytest.mark.ros
def test_clock_advances_to_the_end_of_the_trial(trial):
    times = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in trial["clock"]]
    assert times == sorted(times)
    assert times[-1] == round(TRIAL * 1e9)
    assert len(set(times)) > TRIAL * 100          # at least at every command tick
    published = {stamp_ns(m) for key in ("states", "odom", "measured")
                 for _, m in trial[key]}
    assert published <= set(times)                # every stamp is a clock value


@pytest.mark.ros
def test_latched_description_and_settings(trial):
    assert f"<robot name=\"matter_transport_{N}\"" in trial["description"][0][1].data
    assert '"pacing": "lockstep"' in trial["settings"][0][1].data


@pytest.mark.ros
def test_joint_states_track_the_commands(trial):
    commands = sorted((stamp_ns(m), np.array(m.position)) for _, m in trial["commands"])
    stamps = np.array([s for s, _ in commands])
    # The observer discovers gait_node while the trial runs: it may miss the first ones.
    assert len(commands) > 0.5 * TRIAL * 100, len(commands)
    clock = {m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in trial["clock"]}
    assert set(stamps.tolist()) <= clock      # stamped with the bridge's clock values
    from mt_robot.contract.description import load_robot
    robot = load_robot(N)
    # the actuated joints, then the passive knees (for robot_state_publisher)
    assert list(trial["states"][-1][1].name) == robot.joint_names + robot.knee_joint_names
    actuated = len(robot.joint_names)
    knees = np.array([m.position[actuated:] for _, m in trial["states"]])
    # within the knee limits [0, compliance_upper], up to pybullet's soft limit (0.06 rad seen)
    assert knees.min() >= -0.1 and knees.max() <= robot.leg.compliance_upper + 0.1
    assert knees.max() > 0.01                     # the feet fold back while walking
    errors = []
    for _, state in trial["states"]:
        t = stamp_ns(state)
        k = np.searchsorted(stamps, t, side="right") - 1
        if t > 1e9 and k >= 0:     # after the gait's start ramp
            errors.append(np.abs(np.array(state.position[:actuated]) - commands[k][1]).max())
    assert len(errors) > 100, len(errors)
    assert max(errors) < 0.1, max(errors)


@pytest.mark.ros
def test_each_leg_contact_alternates_in_step_with_the_intended_one(trial):
    """Every leg lifts off and touches down each cycle, its measured contact agrees with
    the intended one most of the time, and the two signals line up: their correlation
    peaks within 0.15 period of zero lag."""
    intended = sorted((stamp_ns(m), np.array(m.position)) for _, m in trial["intended"])
    stamps = np.array([s for s, _ in intended])
    measured, wanted, times = [], [], []
    for _, msg in trial["measured"]:
        t = stamp_ns(msg)
        k = np.searchsorted(stamps, t, side="right") - 1
        if t > 1e9 and k >= 0:      # after the gait's start ramp
            measured.append(np.array(msg.position))
            wanted.append(intended[k][1])
            times.append(t * 1e-9)
    measured, wanted = np.array(measured), np.array(wanted)
    assert measured.shape[1] == 2 * N
    sample = np.median(np.diff(times))
    max_lag = round(0.15 * PERIOD / sample)
    for leg in range(2 * N):
        m, w = measured[:, leg], wanted[:, leg]
        cycles = (times[-1] - times[0]) / PERIOD
        assert np.count_nonzero(np.diff(m)) >= 2 * math.floor(cycles), leg
        assert np.mean(m == w) > 0.6, (leg, np.mean(m == w))
        a, b = w - w.mean(), m - m.mean()
        lags = np.arange(-round(0.5 * PERIOD / sample), round(0.5 * PERIOD / sample) + 1)
        correlation = [np.dot(a[max(0, -lag):len(a) - max(0, lag)],
                              b[max(0, lag):len(b) - max(0, -lag)]) for lag in lags]
        best = lags[int(np.argmax(correlation))]
        assert abs(best) <= max_lag, (leg, best * sample)
        assert np.corrcoef(a, b)[0, 1] > 0.3, leg


@pytest.mark.ros
def test_lockstep_runs_are_reproducible(trial):
    again = run_lockstep_trial()
    assert again["bridge_code"] == 0, again["bridge_output"]

    def poses(seen):
        return {stamp_ns(m): np.array([m.pose.pose.position.x, m.pose.pose.position.y,
                                       m.pose.pose.position.z, m.pose.pose.orientation.z,
                                       m.twist.twist.linear.x]) for _, m in seen["odom"]}
    first, second = poses(trial), poses(again)
    common = sorted(set(first) & set(second))
    assert len(common) > 0.9 * TRIAL * 60
    assert common[-1] == round(TRIAL * 1e9)
    worst = max(np.abs(first[t] - second[t]).max() for t in common)
    assert worst <= 1e-9, worst
    x, y = first[common[-1]][:2]
    assert x > 0.3 and abs(y) < x / 2                      # it walked forward


def set_parameters(observer, **values):
    def value(v):
        if isinstance(v, list):
            return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                  double_array_value=v)
        if isinstance(v, float):
            return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
        if isinstance(v, str):
            return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    request = SetParameters.Request(parameters=[
        Parameter(name=name, value=value(v)) for name, v in values.items()])
    return observer.call(SetParameters, "/sim_bridge_node/set_parameters", request,
                         idempotent=True).results


@pytest.mark.ros
def test_bad_commands_services_and_live_parameters(ros_node):
    clock = ros_node.collect("/clock", Clock, 10)
    states = ros_node.collect("joint_states", JointState, 10)
    settings = ros_node.collect("sim_settings", String, LATCHED)
    summary = ros_node.collect("trial_summary", String, LATCHED)
    odom = ros_node.collect("odom", Odometry, 10)
    publisher = ros_node.node.create_publisher(JointState, "joint_commands", 10)
    names = ["leg_0_left_lift", "leg_0_right_lift", "body_0_yaw", "leg_1_left_lift",
             "leg_1_right_lift", "body_1_yaw", "leg_2_left_lift", "leg_2_right_lift"]

    def now():
        message = clock[-1][1].clock
        return message.sec * 1_000_000_000 + message.nanosec

    with NodeProcess("sim_bridge_node", "--ros-args", "-p", f"n_modules:={N}",
                     "-p", "pacing:=realtime") as bridge:
        ros_node.wait_for_publisher("joint_states")
        wait_until(lambda: publisher.get_subscription_count() > 0, 20, "the bridge")
        wait_until(lambda: len(clock) > 5, 20, "/clock")
        for bad in (JointState(name=["nope"], position=[0.0]),
                    JointState(name=names[:2], position=[0.1]),
                    JointState(name=names[:1], position=[math.nan])):
            publisher.publish(bad)
        # acknowledged by the bridge's (reliable) subscription: none is lost under load
        assert publisher.wait_for_all_acked(Duration(seconds=10))
        wait_until(lambda: "rejected joint command" in bridge.output(), 10, "the warning")
        wait_until(lambda: summary and json.loads(summary[-1][1].data)["rejected_commands"]
                   == 3, 10, "the whole burst counted in trial_summary")
        # the NaN, sent last
        assert json.loads(summary[-1][1].data)["last_rejection"] == \
            "position of leg_0_left_lift = nan is not allowed; expected a finite number"
        assert now() <= 12_500_000      # wait_for_commander: held at the first command tick
        target = [0.3 if "lift" in name else 0.0 for name in names]
        publisher.publish(JointState(name=names, position=target))
        wait_until(lambda: states and abs(states[-1][1].position[0] - 0.3) < 0.02, 10,
                   "the good command after the bad ones")
        assert bridge.process.poll() is None
        assert bridge.output().count("rejected joint command") == 1   # throttled

        assert ros_node.call(Trigger, "/sim_bridge_node/pause", Trigger.Request()).success
        wait_until(lambda: len(clock) > 2 and clock[-1][1] == clock[-2][1], 5, "a paused clock")
        paused_at = now()
        seen = len(clock)
        wait_until(lambda: len(clock) > seen + 5, 5, "clock repeats while paused")
        assert now() == paused_at
        assert ros_node.call(Trigger, "/sim_bridge_node/resume", Trigger.Request()).success
        wait_until(lambda: now() > paused_at + 100_000_000, 10, "the clock after resume")

        refused = set_parameters(ros_node, friction=-1.0)
        assert not refused[0].successful and "friction" in refused[0].reason
        assert all(r.successful for r in set_parameters(ros_node, rugosity=0.32,
                                                        terrain_seed=5))
        [short] = set_parameters(ros_node, terrain_extent=[-1.0, 5.0, -1.0])
        assert not short.successful and short.reason.startswith(
            "refused: terrain_extent = [-1.0, 5.0, -1.0] is not allowed")   # not array('d', ...)
        assert all(r.successful for r in set_parameters(   # rclpy hands it as array('d')
            ros_node, terrain_extent=[-1.3, 3.0, -0.8, 0.8]))
        before = now()
        response = ros_node.call(Trigger, "/sim_bridge_node/reset", Trigger.Request())
        assert response.success and "R_g = 0.32" in response.message
        wait_until(lambda: '"rugosity": 0.32' in settings[-1][1].data, 5, "new sim_settings")
        assert '"extent": [-1.3, 3.0, -0.8, 0.8]' in settings[-1][1].data
        assert now() >= before                                  # sim time is monotonic
        wait_until(lambda: stamp_ns(odom[-1][1]) > before, 5, "odometry after the reset")
        assert abs(odom[-1][1].pose.pose.position.x) < 0.01
        assert bridge.stop(signal.SIGINT) == 0


@pytest.mark.parametrize("override, message", [
    ("rugosity:=-1.0", "parameter rugosity = -1.0 is not allowed"),
    ("control_rate:=100.0", "parameter control_rate = 100.0 is not allowed"),
    ("terrain_file:=/nonexistent/terrain.json", "terrain_file: cannot read"),
])
@pytest.mark.ros
def test_bad_start_up_parameters_exit_with_one_line(override, message):
    with NodeProcess("sim_bridge_node", "--ros-args", "-p", override) as bridge:
        assert bridge.wait(timeout=30) == 2
        lines = [line for line in bridge.output().splitlines()
                 if line.startswith("sim_bridge_node:")]
    assert len(lines) == 1 and message in lines[0], bridge.output()


@pytest.mark.ros
def test_a_signal_while_the_physics_loop_publishes_is_a_clean_stop(ros_node):
    """Ctrl-C lands while the loop publishes (realtime, no commander to wait for): the
    bridge exits 0 every time, not with "publisher's context is invalid" (it did in 9 of 13
    runs of 4-6 s; the old code here failed 1 run in 4)."""
    clock = ros_node.collect("/clock", Clock, 10)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGINT):
        clock.clear()
        with NodeProcess("sim_bridge_node", "--ros-args", "-p", "pacing:=realtime",
                         "-p", "wait_for_commander:=false") as bridge:
            wait_until(lambda: len(clock) > 300, 30, "2 s of the running clock")
            code = bridge.stop(sig)
            assert code == 0, bridge.output()
            assert "Traceback" not in bridge.output(), bridge.output()


@pytest.mark.ros
def test_a_gait_node_outlives_a_restarted_bridge(ros_node):
    """Kill the bridge mid-trial and start a new one: its sim time starts at 0 again. The
    surviving gait_node notices the clock jumping back, restarts its gait and its tick grid,
    and the new lock-step trial runs to its end (it used to wait forever for the command
    stamped 0.0125 s)."""
    clock = ros_node.collect("/clock", Clock, 10)
    sim = ["--ros-args", *COMMON, "-p", "pacing:=lockstep"]
    with NodeProcess("gait_node", "--ros-args", *COMMON, *GAIT) as gait:
        with NodeProcess("sim_bridge_node", *sim) as first:
            wait_until(lambda: clock and clock[-1][1].clock.sec >= 1, 120,
                       "a second of the first trial")
            first.stop(signal.SIGKILL)
        with NodeProcess("sim_bridge_node", *sim, "-p", "max_sim_time:=1.5") as second:
            assert second.wait(timeout=120) == 0, second.output()
            assert "trial completed: 1.500 s sim" in second.output()
        assert "clock jumped back" in gait.output(), gait.output()
        assert gait.output().count("gait started") == 2, gait.output()


@pytest.mark.ros
def test_a_saved_terrain_and_another_friction_through_reset(ros_node, tmp_path):
    """A terrain saved by ``sim terrain`` replaces the terrain parameters at ``~/reset``
    (its rugosity, seed, block size and heights, whatever is set live beside it), a live
    friction applies with it; cleared again, a live block size of 0.2 m gives blocks whose
    measured rugosity is R_g (heights drawn with sigma = R_g L for that L: 0.305 here)."""
    from mt_sim_bridge.sim.terrain import Terrain
    saved = tmp_path / "terrain.json"
    made = NodeProcess("matter-transport", "sim", "terrain", "--output", str(saved),
                       "--rugosity", "0.32", "--seed", "4")
    assert made.wait(timeout=60) == 0, made.output()
    made.stop()
    replay = Terrain.load(saved)
    settings = ros_node.collect("sim_settings", String, LATCHED)

    def reset_to(**values) -> dict:
        assert all(r.successful for r in set_parameters(ros_node, **values))
        seen = len(settings)
        response = ros_node.call(Trigger, "/sim_bridge_node/reset", Trigger.Request())
        assert response.success, response.message
        wait_until(lambda: len(settings) > seen, 10, "sim_settings after the reset")
        return json.loads(settings[-1][1].data)

    with NodeProcess("sim_bridge_node", "--ros-args", "-p", "n_modules:=3",
                     "-p", "pacing:=realtime", "-p", "wait_for_commander:=false") as bridge:
        wait_until(lambda: settings, 30, "the first sim_settings")
        assert json.loads(settings[-1][1].data)["world"]["friction"] == 1.0
        replayed = reset_to(terrain_file=str(saved), friction=0.4, rugosity=0.1,
                            terrain_seed=9, block_size=0.2)
        assert replayed["terrain_file"] == str(saved)
        assert {key: replayed["terrain"][key] for key in ("rugosity", "seed", "block_size")} \
            == {"rugosity": 0.32, "seed": 4, "block_size": 0.1}
        assert replayed["terrain_measured_rugosity"] == replay.measured_rugosity()
        assert replayed["world"]["friction"] == 0.4
        generated = reset_to(terrain_file="", rugosity=0.32)
        assert {key: generated["terrain"][key] for key in ("rugosity", "seed", "block_size")} \
            == {"rugosity": 0.32, "seed": 9, "block_size": 0.2}
        assert generated["terrain_measured_rugosity"] == pytest.approx(0.32, rel=0.1)
        assert generated["world"]["friction"] == 0.4
        assert bridge.stop(signal.SIGINT) == 0, bridge.output()


def clock_ns(entry) -> int:
    """Sim time (ns) of a ``(received, Clock)`` entry of an observer's list."""
    return entry[1].clock.sec * 1_000_000_000 + entry[1].clock.nanosec


def sim_per_wall_second(clock: list, window: float) -> float:
    """Sim seconds the clock advanced per wall second over the last ``window`` s."""
    wait_until(lambda: clock and clock[-1][0] - clock[0][0] > window, 30,
               f"{window} s of /clock")
    end = clock[-1]
    start = next(entry for entry in reversed(clock) if end[0] - entry[0] >= window)
    return (clock_ns(end) - clock_ns(start)) * 1e-9 / (end[0] - start[0])


FIRST_TICK = 12_500_000  # ns: the control step at or after gait_node's first tick (0.01 s)


@pytest.mark.ros
def test_fast_pacing_holds_the_first_command_tick_for_a_commander(ros_node):
    """pacing fast, wait_for_commander true: with a joint_commands publisher and no command
    the clock stays at the first command tick; one command and it runs faster than the wall
    clock, not waiting for more (measured: 3-6 sim s per wall s for N = 3 on the loaded VM)."""
    from mt_robot.contract.description import load_robot
    names = load_robot(3).joint_names
    clock = ros_node.collect("/clock", Clock, 1000)
    publisher = ros_node.node.create_publisher(JointState, "joint_commands", 10)
    with NodeProcess("sim_bridge_node", "--ros-args", "-p", "n_modules:=3",
                     "-p", "pacing:=fast") as bridge:
        wait_until(lambda: publisher.get_subscription_count() > 0, 20, "the bridge")
        wait_until(lambda: clock and clock[-1][0] - clock[0][0] > 1.5, 20,
                   "1.5 s of the held clock")
        assert {clock_ns(entry) for entry in clock[-20:]} <= {FIRST_TICK}, clock[-1]
        publisher.publish(JointState(name=names, position=[0.0] * len(names)))
        wait_until(lambda: clock_ns(clock[-1]) > 2_000_000_000, 20, "2 s of sim time")
        clock.clear()
        assert sim_per_wall_second(clock, 1.0) > 1.5
        assert bridge.stop(signal.SIGINT) == 0, bridge.output()


@pytest.mark.ros
def test_fast_pacing_runs_without_a_commander_when_told_not_to_wait(ros_node):
    """pacing fast, wait_for_commander false: no joint_commands publisher anywhere, and the
    clock runs faster than the wall clock from the start."""
    clock = ros_node.collect("/clock", Clock, 1000)
    with NodeProcess("sim_bridge_node", "--ros-args", "-p", "n_modules:=3",
                     "-p", "pacing:=fast", "-p", "wait_for_commander:=false") as bridge:
        wait_until(lambda: clock and clock_ns(clock[-1]) > 2_000_000_000, 30, "2 s of sim time")
        assert ros_node.node.count_publishers("joint_commands") == 0
        assert sim_per_wall_second(clock, 1.0) > 1.5
        assert bridge.stop(signal.SIGINT) == 0, bridge.output()
