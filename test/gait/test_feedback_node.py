"""gait_node's contact feedback end to end: separate processes over DDS.

* with the bridge (lock-step sim time, N = 6): A_v rises on R_g = 0.32 and stays near its
  open-loop value on flat ground;
* alone, with contacts published by the test (both sources): A_v goes to its bound without
  contact, is held when the data stops and returns to the open-loop value after the timeout;
* feedback off (and on without data): the commands are bit for bit the open-loop gait's.
"""
import json
from dataclasses import replace

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_gait.feedback import MODE_CODES, TIMED_OUT
from mt_gait.gait import GaitParams, GaitRunner
from mt_gait.gait_node import STATE_NAMES
from mt_robot.contract.description import load_robot
from test_support.processes import NodeProcess
from test_support.ros import LATCHED, SpinningNode, node_in_process, wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


N = 6
TRIAL = 16.0  # s of sim time: 8 periods of the default gait


def state_value(msg: JointState, name: str) -> float:
    return msg.position[list(msg.name).index(name)]


def run_trial(rugosity: float) -> list[JointState]:
    """A lock-step trial with feedback on; the ``feedback/state`` messages seen."""
    common = ["-p", "use_sim_time:=true", "-p", f"n_modules:={N}"]
    observer = SpinningNode("feedback_observer")
    try:
        states = observer.collect("feedback/state", JointState)
        parameters = observer.collect("gait_parameters", String, LATCHED)
        with NodeProcess("sim_bridge_node", "--ros-args", *common, "-p",
                         f"rugosity:={rugosity}", "-p", "terrain_seed:=1", "-p",
                         f"max_sim_time:={TRIAL}") as bridge:
            observer.wait_for_publisher("odom")
            assert observer.call(Trigger, "/sim_bridge_node/pause", Trigger.Request()).success
            with NodeProcess("gait_node", "--ros-args", *common, "-p",
                             "feedback:=true") as gait:
                wait_until(lambda: parameters, 30, "gait_parameters from gait_node")
                observer.wait_for_publisher("feedback/state")
                assert observer.call(Trigger, "/sim_bridge_node/resume",
                                     Trigger.Request()).success
                assert bridge.wait(timeout=240) == 0, bridge.output()
                wait_until(lambda: len(states) >= TRIAL / 2 - 2, 10, "feedback/state")
                assert "Traceback" not in gait.output(), gait.output()
        return [msg for _, msg in states]
    finally:
        observer.close()


def test_amplitude_rises_on_rugose_ground():
    states = run_trial(0.32)
    legs = load_robot(N).leg_names
    assert list(states[-1].name) == [*legs, *STATE_NAMES]
    last = states[-1]
    assert state_value(last, "mode") == MODE_CODES["active"]
    assert state_value(last, "mean_ratio") < 0.75          # flat ground: 0.90
    assert state_value(last, "deviation") > 0.1
    assert state_value(last, "vertical_amplitude") > 0.1, [
        state_value(m, "vertical_amplitude") for m in states]


def test_amplitude_stays_near_open_loop_on_flat_ground():
    states = run_trial(0.0)
    amplitudes = [state_value(m, "vertical_amplitude") for m in states]
    assert state_value(states[-1], "mode") == MODE_CODES["active"]
    assert state_value(states[-1], "mean_ratio") > 0.85
    assert max(amplitudes) < 0.05, amplitudes


def contact_message(source: str, robot, stamp) -> JointState:
    """Every leg out of contact: contacts/measured 0.0, or zero lift effort."""
    if source == "contacts":
        names, values = robot.leg_names, {"position": [0.0] * len(robot.leg_names)}
    else:
        names = [f"{leg}_lift" for leg in robot.leg_names]
        values = {field: [0.0] * len(names) for field in ("position", "velocity", "effort")}
    msg = JointState(name=names, **values)
    msg.header.stamp = stamp
    return msg


@pytest.mark.parametrize("source", ["contacts", "effort"])
def test_no_contact_raises_then_stale_data_holds_and_times_out(source, ros_node):
    robot = load_robot(N)
    states = ros_node.collect("feedback/state", JointState)
    topic = "contacts/measured" if source == "contacts" else "joint_states"
    publisher = ros_node.node.create_publisher(JointState, topic, 10)
    timer = ros_node.node.create_timer(0.02, lambda: publisher.publish(contact_message(
        source, robot, ros_node.node.get_clock().now().to_msg())))
    amplitude = lambda: state_value(states[-1][1], "vertical_amplitude")  # noqa: E731
    with NodeProcess("gait_node", "--ros-args", "-p", f"n_modules:={N}", "-p", "period:=0.5",
                     "-p", "ramp_time:=0.2", "-p", "feedback:=true", "-p",
                     f"feedback_source:={source}", "-p", "feedback_rate_limit:=0.5", "-p",
                     "feedback_window:=2", "-p", "feedback_timeout:=1.5") as gait:
        wait_until(lambda: states and amplitude() == 0.3, 60, "A_v at its bound, 0.3 rad")
        timer.cancel()
        wait_until(lambda: "no fresh" in gait.output(), 30, "the stale-data warning")
        assert "holding" in gait.output(), gait.output()
        wait_until(lambda: state_value(states[-1][1], "mode") == MODE_CODES[TIMED_OUT]
                   and amplitude() == 0.0, 30, "A_v back to the open-loop 0")
        held = [state_value(m, "vertical_amplitude") for _, m in states
                if state_value(m, "mode") == MODE_CODES["holding"]]
        assert held and set(held) == {0.3}
        assert gait.process.poll() is None  # the gait never stops for it


@pytest.mark.parametrize("feedback", ["false", "true"])
def test_commands_are_the_open_loop_gait_bit_for_bit(feedback, ros_node):
    """Feedback off, or on without any contact data: exactly today's gait."""
    commands = ros_node.collect("joint_commands", JointState, 1000)
    parameters = ros_node.collect("gait_parameters", String, LATCHED)
    with NodeProcess("gait_node", "--ros-args", "-p", f"n_modules:={N}", "-p",
                     "vertical_amplitude:=0.1", "-p", f"feedback:={feedback}") as gait:
        wait_until(lambda: len(commands) > 300, 60, "3 s of joint_commands")
        wait_until(lambda: parameters and json.loads(parameters[-1][1].data)["start_time"],
                   10, "gait_parameters with the start time")
        if feedback == "true":
            assert "no fresh contacts/measured" in gait.output(), gait.output()
    document = json.loads(parameters[-1][1].data)
    runner = GaitRunner(load_robot(N), GaitParams(**{
        k: document[k] for k in GaitParams.__dataclass_fields__}))
    runner.start(document["start_time"])
    for _, msg in commands:
        stamp = (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) * 1e-9
        sample = runner.sample(stamp)
        np.testing.assert_array_equal(msg.position, sample.positions)
        np.testing.assert_array_equal(msg.velocity, sample.velocities)


@pytest.fixture
def feedback_node():
    """gait_node with feedback on, in this process."""
    from mt_gait.gait_node import GaitNode
    with node_in_process(GaitNode, use_sim_time=True, feedback=True,
                         vertical_amplitude=0.1) as node:
        yield node


def test_a_clock_jump_restarts_from_the_gaits_own_amplitude(feedback_node):
    """The A_v the feedback set is not the gait's: after a restarted simulator the runner
    and the controller start again from the vertical_amplitude parameter."""
    node = feedback_node
    with node._lock:   # what a control update does
        node.runner.set_params(0.0, replace(node.runner.params, vertical_amplitude=0.25))
    node._on_time_jump(5_000_000_000, 1_000_000_000)
    controller = node._feedback.loop.controller
    assert node.runner.params.vertical_amplitude == 0.1
    assert controller.open_loop_amplitude == controller.amplitude == 0.1


def test_a_live_amplitude_beyond_the_feedbacks_bound_is_refused(feedback_node):
    from rclpy.parameter import Parameter
    node = feedback_node
    result = node.set_parameters([Parameter("vertical_amplitude", value=0.5)])[0]
    assert not result.successful
    assert "vertical_amplitude: 0.5 rad exceeds feedback_max_amplitude 0.3 rad" in result.reason
    assert node.get_parameter("vertical_amplitude").value == 0.1
    assert node.runner.params.vertical_amplitude == 0.1
    assert node.set_parameters([Parameter("vertical_amplitude", value=0.3)])[0].successful
    assert node.runner.params.vertical_amplitude == 0.3
