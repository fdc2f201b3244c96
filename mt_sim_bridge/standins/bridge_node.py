"""``sim_bridge_node``: the pybullet robot in place of the hardware, on sim time.

The ROS shell of :class:`mt_sim_bridge.sim.bridge_loop.BridgeLoop` (the physics loop, with
the pacing policy of :mod:`mt_sim_bridge.sim.pacing`): it declares the parameters, builds the
session, and is the loop's :class:`~mt_sim_bridge.sim.bridge_loop.BridgePorts`. The
executor spins in a background thread (:func:`mt_robot.ros.node_support.run_node`) and its
callbacks only hand what arrives to the loop; the main thread runs the loop. The loop
takes ``joint_commands`` from the subscription itself: rclpy's Python executor spends
about 0.4 ms of CPU per message, as much as a physics step, so that subscription is in a
callback group no executor runs. docs/sim.md lists every topic, parameter and service.
"""
from __future__ import annotations

import time
from array import array
from dataclasses import replace

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from rclpy.parameter import Parameter as RclpyParameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_robot.contract.description import load_robot
from mt_robot.contract.parameters import ParamSpec
from mt_robot.contract.paramfile import ConfigError
from mt_robot.ros.direct_take import MessageWaiter, TakenByOwner, no_callback, take_serialized
from mt_robot.ros.node_support import (StartupError, declare_parameters,
                                       refuse_unknown_parameters, robot_parameters, run_node)
from mt_robot.ros.qos import LATCHED, STREAM
from mt_sim_bridge.sim.bridge_loop import SETTING_NAMES, BridgeLoop
from mt_sim_bridge.sim.config import NODE_NAME, SETTINGS, config_from_values
from mt_sim_bridge.sim.session import SimSession

#: Wall seconds the end of a trial waits for subscribers to acknowledge the last messages.
FLUSH_TIMEOUT = 2.0
#: Wall seconds the start waits at most for ``wait_for_recorder``; then it warns and starts.
RECORDER_TIMEOUT = 30.0
#: Wall seconds between two looks at the graph while waiting for the recorder.
RECORDER_POLL = 0.05
#: Topics every node publishes: not the stack's data, so not waited for.
EVERY_NODES_TOPICS = ("/rosout", "/parameter_events")

PARAMETERS = (
    *robot_parameters(),
    *(replace(s, description=f"{s.description} (applied at the next ~/reset)")
      if s.applies == "reset" else s for s in SETTINGS),
    ParamSpec("wait_for_recorder", "", "name of a recorder node: the trial starts (sim time "
              "0, the first /clock and state) once it subscribes to every topic the bridge "
              "and the nodes publishing joint_commands publish (at most 30 s); empty: at "
              "once", read_only=True),
)


class SimBridgeNode(Node):
    """Declares the parameters, builds the session and its loop, owns the ROS interfaces
    and serves the loop as its ports."""

    def __init__(self):
        super().__init__(NODE_NAME)
        # The bridge is the source of /clock: it stamps everything with its own sim time,
        # so it does not listen to /clock even when the bring-up sets use_sim_time for all.
        self.set_parameters([RclpyParameter("use_sim_time", RclpyParameter.Type.BOOL, False)])
        values = declare_parameters(self, PARAMETERS)
        refuse_unknown_parameters(self)   # before the world is built
        try:
            config = config_from_values({name: values[name] for name in SETTING_NAMES})
            robot = load_robot(values["n_modules"], values["robot_config"] or None)
            terrain = config.load_terrain()
        except ConfigError as err:
            raise StartupError(f"parameter {err}") from None
        session = SimSession(robot, config, terrain)

        self.clock_pub = self.create_publisher(Clock, "/clock", STREAM)
        self.joint_pub = self.create_publisher(JointState, "joint_states", STREAM)
        self.contact_pub = self.create_publisher(JointState, "contacts/measured", STREAM)
        self.odom_pub = self.create_publisher(Odometry, "odom", STREAM)
        self.settings_pub = self.create_publisher(String, "sim_settings", LATCHED)
        self.summary_pub = self.create_publisher(String, "trial_summary", LATCHED)
        self.create_publisher(String, "robot_description", LATCHED).publish(
            String(data=robot.to_urdf()))
        self._commands = self.create_subscription(JointState, "joint_commands", no_callback,
                                                  10, callback_group=TakenByOwner(), raw=True)
        self._recorder = values["wait_for_recorder"]
        self._command_waiter = MessageWaiter(self, self._commands)
        self.loop = BridgeLoop(session, values, self)
        self.create_subscription(String, "gait_parameters",
                                 lambda msg: self.loop.set_gait(msg.data), LATCHED)
        self.create_service(Trigger, "~/reset", self._answer(self.loop.reset))
        self.create_service(Trigger, "~/pause", self._answer(self.loop.pause))
        self.create_service(Trigger, "~/resume", self._answer(self.loop.resume))
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(
            lambda parameters: self.loop.apply(_changes(parameters)))
        self.get_logger().info(
            f"N = {robot.n_modules} on R_g = {terrain.spec.rugosity} "
            f"(seed {terrain.spec.seed}), time step {config.world.time_step:.6g} s, "
            f"pacing {config.pacing}")

    @staticmethod
    def _answer(action):
        """A Trigger service callback answering with ``action()``'s (success, message)."""
        def serve(_request, response):
            response.success, response.message = action()
            return response
        return serve

    def _check_change(self, parameters) -> SetParametersResult:
        reason = self.loop.refusal(_changes(parameters))
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def destroy_node(self) -> None:
        self.loop.session.close()
        self._command_waiter.destroy()
        super().destroy_node()

    # -- the loop's ports -----------------------------------------------------------------

    def publish_clock(self, data: bytes) -> None:
        self.clock_pub.publish(data)

    def publish_state(self, joints: bytes, contacts: bytes, odom: bytes) -> None:
        self.joint_pub.publish(joints)
        self.contact_pub.publish(contacts)
        self.odom_pub.publish(odom)

    def publish_summary(self, text: str) -> None:
        self.summary_pub.publish(String(data=text))

    def publish_settings(self, text: str) -> None:
        self.settings_pub.publish(String(data=text))

    def info(self, text: str) -> None:
        self.get_logger().info(text)

    def warning(self, text: str) -> None:
        self.get_logger().warning(text)

    def wait_for_recording(self) -> None:
        """Hold the start until ``wait_for_recorder`` records the stack's topics (a
        recorder discovers topics every half second or so, and the simulation, faster than
        real time, would be seconds in by then: ``make demo`` once lost its first 0.54 s of
        odometry)."""
        if not self._recorder:
            return
        deadline, missing = time.monotonic() + RECORDER_TIMEOUT, ["joint_commands"]
        while self.context.ok() and time.monotonic() < deadline:
            missing = self._unrecorded()
            if not missing:
                self.get_logger().info(f"{self._recorder} records every topic: starting")
                return
            time.sleep(RECORDER_POLL)
        if self.context.ok():
            self.get_logger().warning(
                f"{self._recorder} did not record {', '.join(missing)} within "
                f"{RECORDER_TIMEOUT:g} s: starting anyway, the recording may miss the start")

    def _unrecorded(self) -> list[str]:
        """The topics of the bridge and of joint_commands' publishers that the recorder does
        not subscribe to yet (``joint_commands`` itself while nothing publishes it)."""
        commands = self._commands.topic_name
        publishers = self.get_publishers_info_by_topic(commands)
        # an endpoint seen before its node is (discovery tells them apart) has no namespace
        if not publishers or not all(info.node_namespace.startswith("/") for info in publishers):
            return [commands]
        nodes = {(NODE_NAME, self.get_namespace())} | {
            (info.node_name, info.node_namespace) for info in publishers}
        try:
            topics = {name for node, namespace in nodes for name, _ in
                      self.get_publisher_names_and_types_by_node(node, namespace)}
        except RCLError:   # a node not discovered yet, or gone (NodeNameNonExistentError)
            return [commands]
        return sorted(topic for topic in topics - set(EVERY_NODES_TOPICS)
                      if not any(info.node_name == self._recorder for info in
                                 self.get_subscriptions_info_by_topic(topic)))

    def take_command(self) -> bytes | None:
        return take_serialized(self._commands)

    def wait_for_command(self, timeout: float) -> None:
        self._command_waiter.wait(timeout)

    def wake_command_wait(self) -> None:
        self._command_waiter.wake()

    def commander_count(self) -> int:
        return self._commands.get_publisher_count()

    def ok(self) -> bool:
        return self.context.ok()

    def flush(self) -> None:
        """Wait (up to :data:`FLUSH_TIMEOUT` s) until every subscriber has the messages
        published so far, so the last ones of a trial are not lost when the node exits."""
        for publisher in (self.clock_pub, self.joint_pub, self.contact_pub, self.odom_pub,
                          self.summary_pub):
            publisher.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT))


def _changes(parameters) -> dict:
    """Parameter changes as a dict of names and values, a list-of-numbers value as a list
    (rclpy gives an ``array('d', ...)``, which a refusal would print as such)."""
    return {parameter.name: list(parameter.value) if isinstance(parameter.value, array)
            else parameter.value for parameter in parameters}


def main(args: list[str] | None = None) -> int:
    """Run the bridge: exit code 0 after a finished trial or Ctrl-C, 2 after a start-up
    error (one line on stderr), 1 if the simulation failed."""
    return run_node(NODE_NAME, SimBridgeNode, args, main_loop=lambda node: node.loop.run())


if __name__ == "__main__":
    raise SystemExit(main())
