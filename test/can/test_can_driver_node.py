"""can_driver_node composed in one process with the actuator emulator on python-can
``virtual``, checked through an independent rclpy node over DDS: lifecycle transitions,
joint_commands in, joint_states and diagnostics out, E-stop services, parameters."""
import time
import uuid

import can
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.duration import Duration
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from mt_robot.can.driver_node import CanDriverNode, main
from mt_sim_bridge.standins.emulator import RobotEmulator
from mt_robot.can.protocol import MitCodec, special_frame
from mt_robot.contract.description import load_robot
from test_support.composed import ComposedNodes
from test_support.ros import wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


N = 2
ROBOT = load_robot(N)
NAMES = ROBOT.joint_names
EXIT = bytes.fromhex("FFFFFFFFFFFFFFFD")
NEUTRAL = bytes.fromhex("7FFF7FF0000007FF")


class ComposedDriver:
    """The node in its own context and executor thread, the emulated robot on a virtual
    channel, and a CAN observer on the same channel."""

    def __init__(self, overrides=None, silent=()):
        self.channel = f"node-{uuid.uuid4().hex}"
        self._emulator_bus = can.Bus(interface="virtual", channel=self.channel)
        self.emulator = RobotEmulator(ROBOT.joints, {"can0": self._emulator_bus})
        for name in silent:
            self.emulator.actuator(name).faults.silent = True
        self.emulator.start()
        self.can = can.Bus(interface="virtual", channel=self.channel)
        self.ros = ComposedNodes()
        self.node = self.ros.add(CanDriverNode, {
            "n_modules": N, "buses.can0.interface": "virtual",
            "buses.can0.channel": self.channel, "diagnostics_period": 0.2,
            **(overrides or {})})
        self.ros.start()

    def frames(self) -> list[can.Message]:
        """Frames the driver sent since the last call (replies filtered out)."""
        frames = []
        while (msg := self.can.recv(timeout=0.0)) is not None:
            if msg.arbitration_id != 0 and not msg.is_error_frame:
                frames.append(msg)
        return frames

    def motor_modes(self) -> list[bool]:
        return [self.emulator.actuator(name).motor_mode for name in NAMES]

    def close(self) -> None:
        self.ros.close()
        self.emulator.stop()
        self._emulator_bus.shutdown()
        self.can.shutdown()


@pytest.fixture
def composed(request):
    driver = ComposedDriver(**getattr(request, "param", {}))
    yield driver
    driver.close()


def transition(ros_node, transition_id: int) -> bool:
    return ros_node.call(ChangeState, "/can_driver_node/change_state",
                         ChangeState.Request(transition=Transition(id=transition_id))).success


def state(ros_node) -> str:
    return ros_node.call(GetState, "/can_driver_node/get_state", GetState.Request(),
                         idempotent=True).current_state.label


def statuses(messages) -> dict:
    return {status.name: status for status in messages[-1][1].status}


def publish_commands(ros_node, position: float):
    publisher = ros_node.node.create_publisher(JointState, "joint_commands", 10)
    wait_until(lambda: publisher.get_subscription_count() > 0, 20,
               "can_driver_node subscribing joint_commands")
    command = JointState(name=NAMES, position=[position] * len(NAMES))
    return ros_node.node.create_timer(0.02, lambda: publisher.publish(command))


def test_lifecycle_topics_and_estop_over_dds(composed, ros_node):
    states = ros_node.collect("joint_states", JointState)
    diagnostics = ros_node.collect("diagnostics", DiagnosticArray)
    assert state(ros_node) == "unconfigured"
    assert transition(ros_node, Transition.TRANSITION_CONFIGURE)
    assert state(ros_node) == "inactive" and not any(composed.motor_modes())
    assert transition(ros_node, Transition.TRANSITION_ACTIVATE)
    assert all(composed.motor_modes())
    publish_commands(ros_node, 0.2)
    wait_until(lambda: states and all(abs(p - 0.2) < 3e-3 for p in states[-1][1].position),
               20, "joint_states at the commanded 0.2 rad")
    msg = states[-1][1]
    assert list(msg.name) == NAMES and len(msg.velocity) == len(msg.effort) == len(NAMES)
    assert msg.header.stamp.sec > 0
    wait_until(lambda: diagnostics and "can_driver: cycle" in statuses(diagnostics), 10,
               "diagnostics with the cycle status")
    report = statuses(diagnostics)
    assert {f"can_driver: {name}" for name in NAMES} <= set(report)
    bus = {kv.key: kv.value for kv in report["can_driver: bus can0"].values}
    assert int(bus["frames_sent"]) > 0 and int(bus["frames_received"]) > 0
    assert report["can_driver: leg_0_left_lift"].level == b"\x00"
    assert report["can_driver: leg_0_left_lift"].hardware_id == "can0/1"

    composed.frames()
    response = ros_node.call(Trigger, "/can_driver_node/estop", Trigger.Request())
    assert response.success and "E-stop latched" in response.message
    wait_until(lambda: not any(composed.motor_modes()), 5, "every actuator out of motor mode")
    frames = []
    n = len(NAMES)
    wait_until(lambda: frames.extend(composed.frames()) or len(frames) >= 12 * n, 5,
               "frames after the E-stop")
    data = [bytes(f.data) for f in frames]
    start = data.index(NEUTRAL)    # zero gains, then exit, at once, then exit only
    assert data[start:start + 2 * n] == [NEUTRAL] * n + [EXIT] * n
    assert set(data[start + 2 * n:]) == {EXIT}
    assert not any(composed.motor_modes())        # commands keep coming, still latched
    wait_until(lambda: "E-stop latched" in statuses(diagnostics)["can_driver"].message, 5,
               "diagnostics reporting the E-stop")
    response = ros_node.call(Trigger, "/can_driver_node/reset_estop", Trigger.Request())
    assert response.success and response.message == "E-stop released"
    wait_until(lambda: all(composed.motor_modes()), 5, "motor mode again")

    assert transition(ros_node, Transition.TRANSITION_DEACTIVATE)
    wait_until(lambda: not any(composed.motor_modes()), 5, "rest after deactivate")
    assert state(ros_node) == "inactive"
    assert transition(ros_node, Transition.TRANSITION_CLEANUP)
    assert state(ros_node) == "unconfigured"
    assert all(link.bus is None for link in composed.node.driver.links.values())


@pytest.mark.parametrize("composed", [{"overrides": {"autostart": True}}],
                         indirect=True)
def test_autostart_and_live_parameters(composed, ros_node):
    wait_until(lambda: composed.node.runner is not None, 10, "autostart to activate")

    def set_parameter(name, value):
        request = SetParameters.Request(parameters=[
            ParameterMsg(name=name, value=Parameter(name, value=value).get_parameter_value())])
        return ros_node.call(SetParameters, "/can_driver_node/set_parameters", request,
                             idempotent=True).results[0]

    refused = set_parameter("limp_timeout", 0.05)
    assert not refused.successful
    assert refused.reason == "limp_timeout 0.05 must be greater than command_timeout 0.1"
    assert not set_parameter("kp", 1000.0).successful
    assert "read-only" in set_parameter("rate_hz", 50.0).reason
    assert composed.node.get_parameter("limp_timeout").value == 1.0
    assert composed.node.driver.settings.limp_timeout == 1.0
    assert set_parameter("kp", 30.0).successful
    assert composed.node.driver.settings.kp == 30.0
    codec = MitCodec(ROBOT.joints[0].actuator.motor)
    composed.frames()
    wait_until(lambda: any(abs(codec.unpack(bytes(f.data)).kp - 30.0) < 0.2
                           for f in composed.frames()
                           if f.arbitration_id == 1 and special_frame(f.data) is None),
               5, "command frames carrying kp 30")


@pytest.mark.parametrize("composed", [{"overrides": {"autostart": True}}],
                         indirect=True)
def test_commands_count_from_their_stamps(composed, ros_node):
    """A command stamped 40 ms before it is sent is carried 40 ms or more along its velocity
    (its age when it arrives), and at most max_extrapolation (0.05 s): read from the
    stamp, not from when the message came (0 to 20 ms between these messages)."""
    wait_until(lambda: composed.node.runner is not None, 10, "autostart to activate")
    publisher = ros_node.node.create_publisher(JointState, "joint_commands", 10)
    wait_until(lambda: publisher.get_subscription_count() > 0, 20,
               "can_driver_node subscribing joint_commands")
    clock = ros_node.node.get_clock()

    def publish():
        command = JointState(name=NAMES, position=[0.0] * len(NAMES),
                             velocity=[0.5] * len(NAMES))
        command.header.stamp = (clock.now() - Duration(seconds=0.04)).to_msg()
        publisher.publish(command)
    ros_node.node.create_timer(0.02, publish)
    codec, seen = MitCodec(ROBOT.joints[0].actuator.motor), []
    composed.frames()

    def collect() -> bool:
        seen.extend(f for f in composed.frames()
                    if f.arbitration_id == 1 and special_frame(f.data) is None)
        return len(seen) >= 60
    wait_until(collect, 10, "60 command frames to the first actuator")
    positions = [codec.unpack(bytes(f.data)).position for f in seen[-30:]]   # the last 0.2 s
    assert all(0.5 * 0.04 - 1e-3 <= p <= 0.5 * 0.05 + 1e-3 for p in positions), positions


@pytest.mark.parametrize("composed", [{"silent": ["body_0_yaw"]}], indirect=True)
def test_configure_fails_naming_the_missing_actuator(composed, capfd):
    assert composed.node.trigger_configure() == TransitionCallbackReturn.FAILURE
    err = capfd.readouterr().err
    yaw = ROBOT.joint("body_0_yaw").actuator
    assert (f"configure failed: no reply within 0.5 s from body_0_yaw (bus can0, id "
            f"{yaw.motor_id})") in err
    assert all(link.bus is None for link in composed.node.driver.links.values())


@pytest.mark.parametrize("args, message", [
    (["-p", "rate_hz:=-5.0"],
     "parameter rate_hz = -5.0 is not allowed; expected a number from 1.0 to 1000.0 Hz"),
    (["-p", "limp_timeout:=0.05"],
     "parameter limp_timeout 0.05 must be greater than command_timeout 0.1"),
    (["-p", "buses.can0.interface:=vcan"],
     "buses.can0.interface = 'vcan' is not allowed; expected one of ["),
    (["-p", "buses.can0.options:=fast"],
     "buses.can0.options = 'fast' is not allowed; expected a YAML mapping"),
    (["-p", "reply_id:=1"],
     "reply_id = 1 is not allowed; expected an 11-bit CAN id (0 to 2047) that is no "
     "actuator's motor id (in use: 1-"),
])
def test_bad_start_up_values_give_one_line_and_exit_2(args, message, capfd):
    assert main(["--ros-args", *args]) == 2
    lines = capfd.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"can_driver_node: {message}")


def test_estop_replies_say_what_was_sent_and_what_was_confirmed(composed, ros_node):
    """Unconfigured, the bus is closed: the E-stop latches but reaches no actuator, and
    says so. Active, a reset that an actuator never confirms keeps the E-stop latched and
    names the actuator."""
    response = ros_node.call(Trigger, "/can_driver_node/estop", Trigger.Request())
    assert response.success and response.message == (
        "E-stop latched, but zero gains and exit motor mode reached no actuator: "
        f"bus can0: none of {len(NAMES)} (closed)")
    response = ros_node.call(Trigger, "/can_driver_node/reset_estop", Trigger.Request())
    assert response.success and response.message == "E-stop released"
    assert composed.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert composed.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    response = ros_node.call(Trigger, "/can_driver_node/estop", Trigger.Request())
    assert response.message == (f"E-stop latched: zero gains and exit motor mode sent to "
                                f"all {len(NAMES)} actuators (bus can0: all {len(NAMES)})")
    wait_until(lambda: not any(composed.motor_modes()), 5, "rest after the E-stop")
    composed.emulator.actuator("body_0_yaw").faults.silent = True
    response = ros_node.call(Trigger, "/can_driver_node/reset_estop", Trigger.Request())
    assert not response.success
    yaw = ROBOT.joint("body_0_yaw").actuator
    assert response.message.startswith("E-stop still latched: no reply to enter motor mode "
                                       f"within 0.5 s from body_0_yaw (bus can0, id "
                                       f"{yaw.motor_id})")
    assert composed.node.driver.estopped
    wait_until(lambda: not any(composed.motor_modes()), 5, "every actuator at rest")


def in_graph(ros_node, namespace: str = "/") -> bool:
    """Whether the observer sees can_driver_node in ``namespace``: the node's name or any of
    its services (change_state among them)."""
    prefix = f"{namespace.rstrip('/')}/can_driver_node/"
    return (("can_driver_node", namespace) in ros_node.node.get_node_names_and_namespaces()
            or any(name.startswith(prefix)
                   for name, _ in ros_node.node.get_service_names_and_types()))


def test_a_destroyed_driver_leaves_the_graph(ros_node):
    """Destroyed, while its object and process live on, the driver is gone from the graph
    with its lifecycle services: rclpy's LifecycleNode alone kept them there, and a client
    could send a restarted driver's change_state request to the stale one."""
    driver = ComposedDriver()
    try:
        wait_until(lambda: in_graph(ros_node), 20, "can_driver_node in the graph")
    finally:
        driver.close()
    wait_until(lambda: not in_graph(ros_node), 10, "can_driver_node to leave the graph")


def test_a_refused_start_up_leaves_no_node_in_the_graph(ros_node):
    """A parameter refused once the node exists (the reply id, checked by the driver)
    leaves nothing of it in the graph, though main() runs in this process (a namespace of
    the test's own: no other test's driver is counted)."""
    namespace = f"/refused_{uuid.uuid4().hex[:8]}"
    assert main(["--ros-args", "-r", f"__ns:={namespace}", "-p", "reply_id:=1"]) == 2
    wait_until(lambda: not in_graph(ros_node, namespace), 10,
               "the refused node to leave the graph")
    deadline = time.monotonic() + 5.0   # the observer has met the node by then, if it lives
    while time.monotonic() < deadline:
        assert not in_graph(ros_node, namespace)
        time.sleep(0.1)
