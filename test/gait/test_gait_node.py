"""gait_node as a separate process, checked over DDS by an independent subscriber."""
import json
import signal
import time

import numpy as np
import pytest
import rclpy.parameter
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_gait.gait import GaitParams, GaitRunner
from mt_robot.contract.description import load_robot
from test_support.processes import NodeProcess
from test_support.ros import LATCHED, node_in_process, wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


N = 4
RATE = 50.0


@pytest.fixture
def gait(request):
    extra = getattr(request, "param", [])
    with NodeProcess("gait_node", "--ros-args", "-p", f"n_modules:={N}", "-p",
                     f"rate_hz:={RATE}", *extra) as process:
        yield process


def latest_parameters(messages):
    return json.loads(messages[-1][1].data)


def test_topics_names_and_rate(gait, ros_node):
    commands = ros_node.collect("joint_commands", JointState)
    contacts = ros_node.collect("contacts/intended", JointState)
    description = ros_node.collect("robot_description", String, LATCHED)
    wait_until(lambda: len(commands) > RATE * 3, 30, "3 s of joint_commands")
    types = dict(ros_node.node.get_topic_names_and_types())
    assert types["/joint_commands"] == ["sensor_msgs/msg/JointState"]
    assert types["/contacts/intended"] == ["sensor_msgs/msg/JointState"]
    assert types["/robot_description"] == ["std_msgs/msg/String"]
    robot = load_robot(N)
    msg = commands[-1][1]
    assert list(msg.name) == robot.joint_names and len(msg.name) == 4 * N - 2
    assert len(msg.position) == len(msg.velocity) == 4 * N - 2
    assert list(contacts[-1][1].name) == robot.leg_names
    assert set(contacts[-1][1].position) <= {0.0, 1.0}
    wait_until(lambda: description, 10, "the latched robot_description")
    assert description[0][1].data == robot.to_urdf()
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                       for _, m in commands[-int(RATE * 2):]])
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert abs(rate - RATE) / RATE < 0.10, f"{rate:.1f} Hz published, {RATE} Hz asked"


def test_phase_continuity_after_a_delayed_tick(gait, ros_node):
    commands = ros_node.collect("joint_commands", JointState)
    params = ros_node.collect("gait_parameters", String, LATCHED)
    wait_until(lambda: len(commands) > RATE, 30, "joint_commands")
    wait_until(lambda: params and latest_parameters(params)["start_time"], 10,
               "gait_parameters with the start time")
    gait.process.send_signal(signal.SIGSTOP)  # the next ticks come 0.3 s late
    time.sleep(0.3)
    gait.process.send_signal(signal.SIGCONT)
    paused = len(commands)
    wait_until(lambda: len(commands) > paused + RATE, 30, "joint_commands after the pause")
    document = latest_parameters(params)
    runner = GaitRunner(load_robot(N), GaitParams(**{
        k: document[k] for k in GaitParams.__dataclass_fields__}))
    runner.start(document["start_time"])
    # the node's own arithmetic: integer nanoseconds of its clock, times 1e-9
    stamps = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) * 1e-9 for _, m in commands]
    assert max(np.diff(stamps)) > 0.25  # the delay really happened
    for stamp, (_, msg) in zip(stamps, commands):
        np.testing.assert_allclose(msg.position, runner.sample(stamp).positions, atol=1e-9)


@pytest.mark.parametrize("gait", [["-p", "autostart:=false", "-p", "ramp_time:=0.3"]],
                         indirect=True)
def test_start_and_stop_services(gait, ros_node):
    commands = ros_node.collect("joint_commands", JointState)
    contacts = ros_node.collect("contacts/intended", JointState)
    wait_until(lambda: len(commands) > 5, 30, "joint_commands")
    assert not np.any(commands[-1][1].position) and all(contacts[-1][1].position)
    response = ros_node.call(Trigger, "/gait_node/start", Trigger.Request())
    assert response.success, response.message
    assert not ros_node.call(Trigger, "/gait_node/start", Trigger.Request()).success
    wait_until(lambda: np.any(np.abs(commands[-1][1].position) > 0.05), 10, "the gait moving")
    assert ros_node.call(Trigger, "/gait_node/stop", Trigger.Request()).success
    wait_until(lambda: not np.any(commands[-1][1].position), 10, "the neutral pose")
    assert all(contacts[-1][1].position)
    assert not ros_node.call(Trigger, "/gait_node/stop", Trigger.Request()).success


def set_parameter(ros_node, name, value):
    request = SetParameters.Request(
        parameters=[rclpy.parameter.Parameter(name, value=value).to_parameter_msg()])
    return ros_node.call(SetParameters, "/gait_node/set_parameters", request,
                         idempotent=True).results[0]


def get_parameter(ros_node, name):
    response = ros_node.call(GetParameters, "/gait_node/get_parameters",
                             GetParameters.Request(names=[name]), idempotent=True)
    return rclpy.parameter.parameter_value_to_python(response.values[0])


@pytest.mark.parametrize("name, value, reason", [
    ("period", 50.0, "out of range"),
    ("n_modules", 6, "read-only"),
    ("lift_amplitude", 1.3, "lift_amplitude: 1.3 rad exceeds the lift joint limit"),
    ("direction", 0, "not a valid step"),
    ("duty_factor", "half", "Wrong parameter type"),
])
def test_bad_live_changes_are_refused_and_the_old_value_stays(gait, ros_node, name, value,
                                                              reason):
    before = get_parameter(ros_node, name)
    result = set_parameter(ros_node, name, value)
    assert not result.successful and reason in result.reason
    assert get_parameter(ros_node, name) == before


def test_live_changes_faster_than_their_fades_are_refused_past_a_bound():
    """Each change made before the last one's fade ended blends over it: past
    MAX_LIVE_FADES under way, a change is refused and the gait keeps the old value."""
    from mt_gait.gait_node import MAX_LIVE_FADES, GaitNode
    with node_in_process(GaitNode, ramp_time=10.0, autostart=False) as node:
        node.runner.start(node._now())
        for k in range(MAX_LIVE_FADES):
            amplitude = 0.3 + 0.001 * (k + 1)
            change = rclpy.parameter.Parameter("body_amplitude", value=amplitude)
            assert node.set_parameters([change])[0].successful, k
        refused = node.set_parameters([rclpy.parameter.Parameter("body_amplitude",
                                                                 value=0.2)])[0]
        assert not refused.successful
        assert f"{MAX_LIVE_FADES} cross-fades of earlier changes are still under way" in \
            refused.reason
        assert node.get_parameter("body_amplitude").value == amplitude
        assert node.runner.params.body_amplitude == amplitude
        node.runner.sample(node._now())   # and the chain is still sampled


def test_good_live_change_is_published(gait, ros_node):
    params = ros_node.collect("gait_parameters", String, LATCHED)
    wait_until(lambda: params, 30, "gait_parameters")
    assert set_parameter(ros_node, "period", 1.5).successful
    wait_until(lambda: latest_parameters(params)["period"] == 1.5, 10, "the new period")


@pytest.mark.parametrize("args, message", [
    (["-p", "period:=-1.0"], "parameter period = -1.0 is not allowed; expected a number "
                             "from 0.2 to 20.0 s"),
    (["-p", "n_modules:=17"], "parameter n_modules = 17 is not allowed; expected an integer "
                              "from 1 to 16"),
    (["-p", "direction:=0"], "parameter direction = 0 is not allowed; expected one of [-1, 1]"),
    (["-p", "duty_factor:=fast"], "parameter duty_factor = 'fast' is not allowed"),
    (["-p", "period:=25"], "parameter period = 25.0 is not allowed; expected a number from "
                           "0.2 to 20.0 s"),
    (["-p", "lift_amplitude:=1.4"], "lift_amplitude: 1.4 rad exceeds the lift joint limit"),
    (["-p", "robot_config:=/nonexistent.yaml"], "cannot read /nonexistent.yaml"),
    # at 1000 Hz the first tick came before the refusal often (6 runs of 10): "gait started"
    (["-p", "rate_hz:=1000.0", "-p", "perod:=2.0"],
     "parameter 'perod' (did you mean 'period'?) is not a parameter of gait_node"),
])
def test_bad_startup_parameters_exit_with_one_line(args, message):
    process = NodeProcess("gait_node", "--ros-args", *args)
    assert process.wait(timeout=30) == 2
    lines = [line for line in process.output().splitlines() if line.strip()]
    assert lines == [f"gait_node: {lines[0].split(': ', 1)[1]}"] and message in lines[0]
    process.stop()


def test_an_unknown_parameter_is_refused_before_anything_publishes_or_ticks(monkeypatch):
    """The refusal of a typo comes before the node creates a publisher or its ticker: at a
    fast rate the ticker's first tick (autostart) came before run_node's refusal, and a
    refused node logged "gait started" and published joint_commands."""
    from rclpy.context import Context

    from mt_gait import gait_node
    from mt_robot.ros.node_support import StartupError
    events = []   # in order: the node's own publishers' topics, its ticker, the refusal
    publisher, ticker = gait_node.GaitNode.create_publisher, gait_node.ClockTicker

    def create_publisher(node, kind, topic, *args):
        if topic != "/parameter_events":   # rclpy's own, in every node
            events.append(topic)
        return publisher(node, kind, topic, *args)

    monkeypatch.setattr(gait_node.GaitNode, "create_publisher", create_publisher)
    monkeypatch.setattr(gait_node, "ClockTicker", lambda *args:
                        events.append("ticker") or ticker(*args))
    context = Context()
    rclpy.init(context=context)
    try:
        gait_node.GaitNode(context=context, parameter_overrides=[
            rclpy.parameter.Parameter("rate_hz", value=1000.0),
            rclpy.parameter.Parameter("perod", value=2.0)]).destroy_node()
    except StartupError as err:
        events.append(f"refused: {err}")
    finally:
        rclpy.shutdown(context=context)
    assert events == ["refused: parameter 'perod' (did you mean 'period'?) is not a "
                      "parameter of gait_node (from its params-file section, /** or -p)"]


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def yaw_amplitude(commands, yaw: int, start: float, duration: float) -> float:
    """Largest |command| of joint ``yaw`` stamped in [start, start + duration], once the
    commands cover that window (waits for them); only those of this test's robot (a
    gait_node leaked into this domain by another run may publish too)."""
    wait_until(lambda: commands and stamp_s(commands[-1][1]) > start + duration, 30,
               f"joint_commands up to {start + duration:.2f}")
    return max(abs(m.position[yaw]) for _, m in commands
               if len(m.name) == 4 * N - 2 and start <= stamp_s(m) <= start + duration)


# every publication of gait_parameters, not only the latest
EVERY_PARAMETERS = QoSProfile(depth=20, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                              reliability=ReliabilityPolicy.RELIABLE)


@pytest.mark.parametrize("gait", [["-p", "autostart:=false", "-p", "ramp_time:=0.3",
                                   "-p", "period:=1.0"]], indirect=True)
def test_gait_parameters_on_start_and_stop_and_a_live_amplitude(gait, ros_node):
    """``~/start`` and ``~/stop`` republish gait_parameters (``running``, ``start_time``);
    a live ``body_amplitude`` reaches joint_commands: the yaw wave's amplitude follows it
    after the blend (``ramp_time``)."""
    yaw = load_robot(N).joint_names.index("body_0_yaw")
    params = ros_node.collect("gait_parameters", String, EVERY_PARAMETERS)
    commands = ros_node.collect("joint_commands", JointState, 1000)
    wait_until(lambda: params and commands, 30, "gait_parameters and joint_commands")
    assert latest_parameters(params)["running"] is False
    assert ros_node.call(Trigger, "/gait_node/start", Trigger.Request()).success
    wait_until(lambda: latest_parameters(params)["running"], 10, "gait_parameters: running")
    started = latest_parameters(params)["start_time"]
    assert started is not None
    before = yaw_amplitude(commands, yaw, started + 0.3, 1.0)
    assert before == pytest.approx(0.35, abs=0.01)          # the default A_b
    assert set_parameter(ros_node, "body_amplitude", 0.6).successful
    wait_until(lambda: latest_parameters(params)["body_amplitude"] == 0.6, 10,
               "gait_parameters with the new amplitude")
    changed = time.time()     # gait_node's clock: the system time; the change is in force
    assert yaw_amplitude(commands, yaw, changed + 0.3, 1.0) == pytest.approx(0.6, abs=0.01)
    published = len(params)
    assert ros_node.call(Trigger, "/gait_node/stop", Trigger.Request()).success
    wait_until(lambda: len(params) > published and not latest_parameters(params)["running"],
               10, "gait_parameters: stopped")
    assert latest_parameters(params)["body_amplitude"] == 0.6
