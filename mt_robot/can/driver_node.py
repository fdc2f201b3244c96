"""``can_driver_node``: the managed (lifecycle) node around :class:`~mt_robot.can.driver.Driver`.

Lifecycle: *configure* opens every bus and probes every actuator (fails naming those that
do not answer); *activate* enters motor mode and starts the cycle thread; *deactivate*
sends a limp frame and exit-motor-mode to every actuator; *cleanup* and *shutdown* close
the buses. While active it takes ``joint_commands``, publishes ``joint_states`` every cycle
and ``diagnostics`` every ``diagnostics_period``; ``~/estop`` and ``~/reset_estop`` work in
every state, ``~/estop`` even while a transition or a reset waits in a handshake.
docs/can.md documents every parameter, topic and service.
"""
from __future__ import annotations

from dataclasses import fields, replace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from mt_robot.can.bus import (DEFAULT_BITRATE, DEFAULT_INTERFACE, MAX_BITRATE, MIN_BITRATE,
                              BusConfig, BusOpenError, bus_config, bus_names)
from mt_robot.can.diagnostics import Status, cycle_status
from mt_robot.can.driver import Driver, DriverSettings, EstopLatched
from mt_robot.can.runner import CycleRunner
from mt_robot.contract.description import RobotDescription, load_robot
from mt_robot.contract.parameters import ParamSpec
from mt_robot.ros.direct_take import ServiceThread, TakenByOwner
from mt_robot.ros.node_support import (StartupError, declare_parameters,
                                       robot_parameters, run_node)
from mt_robot.ros.qos import STREAM

NODE_NAME = "can_driver_node"
DEFAULTS = DriverSettings()
SETTINGS_FIELDS = tuple(f.name for f in fields(DriverSettings))
COMMANDS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)

#: Parameters that select the robot (declared first: the others depend on it).
ROBOT_PARAMETERS = robot_parameters()


def driver_parameters(robot: RobotDescription) -> tuple[ParamSpec, ...]:
    """Every other parameter; gain ranges are those of the weakest motor model in use, and
    each bus of the description gets its ``buses.<name>.*`` parameters."""
    motors = [joint.actuator.motor for joint in robot.joints]
    kp_max = min(motor.kp_max for motor in motors)
    kd_max = min(motor.kd_max for motor in motors)
    specs = [
        ParamSpec("rate_hz", DEFAULTS.rate_hz, "command frames per actuator per second",
                  "Hz", 1.0, 1000.0, read_only=True),
        ParamSpec("command_timeout", DEFAULTS.command_timeout, "joint_commands older than "
                  "this: hold the last position with damping", "s", 0.001, 10.0,
                  also="at least one command period, 1 / rate_hz"),
        ParamSpec("limp_timeout", DEFAULTS.limp_timeout, "joint_commands older than this: "
                  "go limp (must exceed command_timeout)", "s", 0.002, 60.0,
                  also="above command_timeout"),
        ParamSpec("kp", DEFAULTS.kp, "position gain while following and holding",
                  "N*m/rad", 0.0, kp_max),
        ParamSpec("kd", DEFAULTS.kd, "velocity gain (damping) while following and holding",
                  "N*m*s/rad", 0.0, kd_max),
        ParamSpec("limp_kd", DEFAULTS.limp_kd, "damping while limp (0: free)", "N*m*s/rad",
                  0.0, kd_max),
        ParamSpec("rate_limit", DEFAULTS.rate_limit, "fastest setpoint motion (each joint "
                  "also keeps its velocity limit from the robot description)", "rad/s",
                  0.01, 100.0),
        ParamSpec("max_extrapolation", DEFAULTS.max_extrapolation, "longest a followed "
                  "command is carried along its velocity past its stamp (0: never)", "s",
                  0.0, 10.0),
        ParamSpec("stale_cycles", DEFAULTS.stale_cycles, "cycles without a reply before a "
                  "joint is stale (limp, reported)", "", 1, 1000),
        ParamSpec("backoff_initial", DEFAULTS.backoff_initial, "first wait before reopening "
                  "a failed bus; doubles per failure", "s", 0.001, 10.0,
                  also="at most backoff_max"),
        ParamSpec("backoff_max", DEFAULTS.backoff_max, "longest wait before reopening a "
                  "failed bus", "s", 0.001, 60.0, also="at least backoff_initial"),
        ParamSpec("probe_timeout", 0.5, "how long a handshake (configure, activate, E-stop "
                  "reset) retries and waits for every actuator's reply", "s", 0.01, 10.0),
        ParamSpec("reply_id", 0, "arbitration id the actuators reply on (master id); no "
                  "actuator's motor id", "", 0, 0x7FF, read_only=True),
        ParamSpec("diagnostics_period", 1.0, "time between diagnostics messages", "s",
                  0.05, 60.0, read_only=True),
        ParamSpec("autostart", False, "configure and activate at start-up (without a "
                  "lifecycle manager)", read_only=True),
    ]
    for bus in bus_names(robot.joints):
        specs += [
            ParamSpec(f"buses.{bus}.interface", DEFAULT_INTERFACE, f"python-can interface of bus "
                      f"{bus} (socketcan, pcan, slcan, virtual, udp_multicast, ...)",
                      read_only=True),
            ParamSpec(f"buses.{bus}.channel", bus, f"python-can channel of bus {bus}",
                      read_only=True),
            ParamSpec(f"buses.{bus}.bitrate", DEFAULT_BITRATE, f"bitrate of bus {bus}", "bit/s",
                      MIN_BITRATE, MAX_BITRATE, read_only=True),
            ParamSpec(f"buses.{bus}.options", "", f"further python-can keyword arguments of "
                      f"bus {bus}, as a YAML mapping, e.g. '{{fd: true}}'", read_only=True),
        ]
    return tuple(specs)


def bus_configs(robot: RobotDescription, values: dict) -> dict[str, BusConfig]:
    """Bus configurations from the declared ``buses.<name>.*`` values (ConfigError)."""
    configs = {}
    for bus in bus_names(robot.joints):
        prefix = f"buses.{bus}."
        configs[bus] = bus_config(bus, {key[len(prefix):]: value for key, value in
                                        values.items() if key.startswith(prefix)})
    return configs


class CanDriverNode(LifecycleNode):
    """Managed node driving the robot's actuators (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._set_up()
        except BaseException:   # a refused start-up leaves nothing of the node in the graph
            self._destroy_lifecycle_node()
            raise

    def _set_up(self) -> None:
        robot_values = declare_parameters(self, ROBOT_PARAMETERS)
        self.robot = load_robot(robot_values["n_modules"], robot_values["robot_config"] or None)
        values = declare_parameters(self, driver_parameters(self.robot))
        settings = DriverSettings(**{name: values[name] for name in SETTINGS_FIELDS})
        try:
            settings.check()
        except ValueError as err:
            raise StartupError(f"parameter {err}") from None
        # a handshake ends at SIGTERM (rclpy shuts the context down), not up to
        # probe_timeout later: a supervisor may SIGKILL a node that takes that long
        self.driver = Driver(self.robot.joints, bus_configs(self.robot, values), settings,
                             reply_id=values["reply_id"],
                             stopping=lambda: not self.context.ok())
        self.runner: CycleRunner | None = None
        self._probe_timeout = values["probe_timeout"]

        self._states_pub = self.create_lifecycle_publisher(JointState, "joint_states", STREAM)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self.create_subscription(JointState, "joint_commands", self._on_commands,
                                 COMMANDS_QOS)
        # Served by a thread of its own: configure, activate and reset_estop wait up to
        # probe_timeout in a handshake in the executor's thread, and an E-stop must not.
        self._estop_server = ServiceThread(self, self.create_service(
            Trigger, "~/estop", self._on_estop, callback_group=TakenByOwner()))
        self.create_service(Trigger, "~/reset_estop", self._on_reset_estop)
        self.create_timer(values["diagnostics_period"], self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if values["autostart"]:
            self._autostart_timer = self.create_timer(0.0, self._autostart)
        self._estop_server.start()   # last: a constructor that fails leaves no thread

    # -- lifecycle -----------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.driver.open()
        except BusOpenError as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        missing = self.driver.probe(self._probe_timeout)
        if missing:
            self.get_logger().error(f"configure failed: no reply within {self._probe_timeout}"
                                    f" s from {', '.join(missing)}")
            self.driver.close()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f"configured: {len(self.driver.channels)} actuators answered "
                               f"on {', '.join(self.driver.links)}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            missing = self.driver.enable(self._probe_timeout)
        except EstopLatched as err:
            self.get_logger().error(f"activate refused: {err}")
            return TransitionCallbackReturn.FAILURE
        if missing:
            self.get_logger().error(f"activate failed: no reply to enter motor mode from "
                                    f"{', '.join(missing)}; every actuator was disabled")
            return TransitionCallbackReturn.FAILURE
        result = super().on_activate(state)   # joint_states enabled before the first cycle
        self.runner = CycleRunner(self._cycle, self.driver.settings.rate_hz)
        self.runner.start()
        self.get_logger().info(f"active: cycling at {self.driver.settings.rate_hz} Hz")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_cycle()
        self.driver.disable()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.driver.close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        try:
            self._release()   # the E-stop still served meanwhile
        finally:
            self._estop_server.stop()
            self._destroy_lifecycle_node()

    def _destroy_lifecycle_node(self) -> None:
        """Destroy the node and its lifecycle state machine. rclpy's (jazzy) LifecycleNode
        leaves the state machine, which holds the node's handle: a destroyed driver's name
        and lifecycle services (change_state, get_state, ...) stayed in the graph as long
        as the object lived (still there 25 s later in a composed process), and a client
        could take the stale change_state for a restarted driver's and send its request
        there, to be lost."""
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    # -- callbacks -----------------------------------------------------------------------

    def _cycle(self, now: float) -> None:
        self.driver.cycle(now)
        positions, velocities, efforts = self.driver.joint_states()
        msg = JointState(name=self.robot.joint_names, position=positions,
                         velocity=velocities, effort=efforts)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._states_pub.publish(msg)

    def _on_commands(self, msg: JointState) -> None:
        stamp = Time.from_msg(msg.header.stamp)
        age = 0.0 if not stamp.nanoseconds else \
            (self.get_clock().now() - stamp).nanoseconds * 1e-9   # 0: unstamped, as if new
        result = self.driver.set_commands(msg.name, msg.position, msg.velocity, msg.effort,
                                          age=age)
        problem = result.error or "; ".join(
            [f"{name}: {reason}" for name, reason in result.rejected.items()]
            + [f"unknown joint {name!r}" for name in result.unknown])
        if problem:
            self.get_logger().warning(f"joint_commands rejected: {problem}",
                                      throttle_duration_sec=1.0)

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response):
        report = self.driver.estop()
        # success: the E-stop is latched (activation refused, exit motor mode every cycle
        # while active); the message says which actuators the frames reached
        response.success = True
        response.message = report.message()
        if report.unsent:
            self.get_logger().error(response.message)
        else:
            self.get_logger().warning(response.message)
        return response

    def _on_reset_estop(self, request: Trigger.Request, response: Trigger.Response):
        reset = self.driver.reset_estop(self._probe_timeout)
        response.success = reset.released or not reset.was_latched
        response.message = reset.message(self._probe_timeout)
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().error(response.message)
        return response

    def _publish_diagnostics(self) -> None:
        statuses = self.driver.diagnostics()
        if self.runner is not None:
            statuses.append(cycle_status(self.runner.stats))
        msg = DiagnosticArray(status=[_status_msg(status) for status in statuses])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(msg)

    def _check_parameters(self, parameters) -> SetParametersResult:
        try:
            self._settings_with(parameters).check()
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        self.driver.update(self._settings_with(parameters))
        for parameter in parameters:
            if parameter.name == "probe_timeout":
                self._probe_timeout = parameter.value

    def _settings_with(self, parameters) -> DriverSettings:
        changes = {p.name: p.value for p in parameters if p.name in SETTINGS_FIELDS}
        return replace(self.driver.settings, **changes)

    def _autostart(self) -> None:
        self._autostart_timer.cancel()
        if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            self.trigger_activate()

    def _stop_cycle(self) -> None:
        if self.runner is not None:
            self.runner.stop()
            self.runner = None

    def _release(self) -> None:
        """Stop the cycle, leave the actuators at rest and close the buses."""
        self._stop_cycle()
        self.driver.disable()
        self.driver.close()


def _status_msg(status: Status) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([int(status.level)]), name=status.name,
                            message=status.message, hardware_id=status.hardware_id,
                            values=[KeyValue(key=key, value=value)
                                    for key, value in status.values])


def main(args: list[str] | None = None) -> int:
    """Entry point of ``can_driver_node``; the exit code (2: bad configuration)."""
    return run_node(NODE_NAME, CanDriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
