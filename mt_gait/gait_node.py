"""``gait_node``: publishes the open-loop gait's servo setpoints for N leg pairs.

A thin shell around :class:`mt_gait.gait.GaitRunner`: declares the parameters, evaluates the
gait at the node clock's time on every tick (so sim time and late ticks are honoured) and
publishes the setpoints and the intended bac schedule. Ticks come from a
:class:`~mt_robot.clock_ticker.ClockTicker` thread on the grid of ``1 / rate_hz`` of the node
clock; the executor serves the services and parameters. See README.md for every topic,
service and parameter.
"""
from __future__ import annotations

import json
import threading
from dataclasses import fields, replace

import rclpy

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_gait.gait import GaitParams, GaitRunner, check_gait_params
from mt_robot.wire import JointStateFrames
from mt_robot.clock_ticker import ClockTicker
from mt_robot.description import load_robot
from mt_robot.node_support import (ParamSpec, StartupError, declare_parameters,
                                   robot_parameters, run_node)

NODE_NAME = "gait_node"
DEFAULTS = GaitParams()
TWO_PI = 6.283185307179586

#: Every parameter of gait_node; the gait's own are the fields of GaitParams.
PARAMETERS = (
    *robot_parameters(),
    ParamSpec("rate_hz", 100.0, "setpoint publishing rate", "Hz", 1.0, 1000.0, read_only=True),
    ParamSpec("autostart", True, "start the gait as soon as the clock runs", read_only=True),
    ParamSpec("period", DEFAULTS.period, "gait period tau", "s", 0.2, 20.0),
    ParamSpec("body_amplitude", DEFAULTS.body_amplitude, "body wave amplitude A_b", "rad",
              0.0, 1.5),
    ParamSpec("phase_lag", DEFAULTS.phase_lag, "phase lag dphi between consecutive modules",
              "rad", 0.0, TWO_PI),
    ParamSpec("body_waves", DEFAULTS.body_waves, "waves on the body k; > 0 sets "
              "phase_lag = 2 pi k / N, 0 uses phase_lag", "", 0.0, 8.0),
    ParamSpec("duty_factor", DEFAULTS.duty_factor, "fraction D of the period in stance", "",
              0.05, 0.95),
    ParamSpec("lift_amplitude", DEFAULTS.lift_amplitude, "lift angle A_l at mid-swing", "rad",
              0.0, 1.5),
    ParamSpec("vertical_amplitude", DEFAULTS.vertical_amplitude, "contact modulation: "
              "amplitude A_v of the vertical body wave on the pitch joints", "rad", 0.0, 1.5),
    ParamSpec("vertical_phase", DEFAULTS.vertical_phase, "phase phi_v of the vertical body "
              "wave against the stepping", "rad", -3.141592653589793, 3.141592653589793),
    ParamSpec("direction", DEFAULTS.direction, "1 forward, -1 backward", "", -1, 1, step=2),
    ParamSpec("leg_phase_offset", DEFAULTS.leg_phase_offset, "phase phi_0 of the stepping "
              "against the body wave", "rad", -3.141592653589793, 3.141592653589793),
    ParamSpec("ramp_time", DEFAULTS.ramp_time, "ramp from/to the neutral pose and blend time "
              "of live changes", "s", 0.0, 10.0),
)
GAIT_FIELDS = tuple(f.name for f in fields(GaitParams))
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


class GaitNode(Node):
    """Publishes ``joint_commands`` and ``contacts/intended`` at ``rate_hz``."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        values = declare_parameters(self, PARAMETERS)
        self.robot = load_robot(values["n_modules"], values["robot_config"] or None)
        params = GaitParams(**{name: values[name] for name in GAIT_FIELDS})
        try:
            check_gait_params(params, self.robot)
        except ValueError as err:
            raise StartupError(f"parameter {err}") from None
        self.runner = GaitRunner(self.robot, params)
        self._autostart = values["autostart"]

        # serialized once, stamped and filled per tick (see mt_robot.wire)
        self._commands = JointStateFrames(self.robot.joint_names, ("position", "velocity"))
        self._contacts = JointStateFrames(self.robot.leg_names, ("position",))
        self._command_pub = self.create_publisher(JointState, "joint_commands", 10)
        self._contact_pub = self.create_publisher(JointState, "contacts/intended", 10)
        self._params_pub = self.create_publisher(String, "gait_parameters", LATCHED)
        self.create_publisher(String, "robot_description", LATCHED).publish(
            String(data=self.robot.to_urdf()))
        self._publish_parameters()
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(self._apply_change)
        # The runner is shared by the tick thread and the executor's callbacks.
        self._lock = threading.Lock()
        self._ticker = ClockTicker(self, round(1e9 / values["rate_hz"]), self._tick,
                                   self._on_tick_error, self._on_time_jump)

    def destroy_node(self) -> None:
        self._ticker.stop()
        super().destroy_node()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_tick_error(self, err: BaseException) -> None:
        self.get_logger().fatal(f"gait tick failed: {err!r}; shutting down")
        self.exit_code = 1
        rclpy.try_shutdown(context=self.context)

    def _on_time_jump(self, old_ns: int, new_ns: int) -> None:
        """Sim time went back (a restarted simulator): the gait's clock times are void, so
        start it again from rest on the new clock, as at start-up if it was running."""
        with self._lock:
            was_running = self._autostart or self.runner.running
            self.runner = GaitRunner(self.robot, self.runner.params)
            self._autostart = was_running
            self._publish_parameters()
        self.get_logger().warning(
            f"clock jumped back from {old_ns * 1e-9:.6f} s to {new_ns * 1e-9:.6f} s (a "
            "restarted simulator?): the gait restarts on the new clock"
            + (" and starts again at its first tick" if was_running else ""))

    def _tick(self, now_ns: int) -> None:
        with self._lock:
            if self._autostart and now_ns > 0:
                self._autostart = False
                self.runner.start(now_ns * 1e-9)
                self._publish_parameters()
                self.get_logger().info(f"gait started (N = {self.robot.n_modules})")
            sample = self.runner.sample(now_ns * 1e-9)
        self._command_pub.publish(self._commands.pack(now_ns, sample.positions,
                                                      sample.velocities))
        self._contact_pub.publish(self._contacts.pack(now_ns, sample.contacts))

    def _on_start(self, _request, response):
        with self._lock:
            self._autostart = False
            response.success = self.runner.start(self._now())
            self._publish_parameters()
        response.message = "gait started" if response.success else "gait already running"
        return response

    def _on_stop(self, _request, response):
        with self._lock:
            self._autostart = False
            response.success = self.runner.stop(self._now())
            self._publish_parameters()
        response.message = "gait stopping: ramping to the neutral pose" if response.success \
            else "gait is not running"
        return response

    def _changed_params(self, parameters) -> GaitParams:
        changes = {p.name: p.value for p in parameters if p.name in GAIT_FIELDS}
        return replace(self.runner.params, **changes)

    def _check_change(self, parameters) -> SetParametersResult:
        try:
            check_gait_params(self._changed_params(parameters), self.robot)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=f"refused: {err}")
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters) -> None:
        with self._lock:
            params = self._changed_params(parameters)
            if params != self.runner.params:
                self.runner.set_params(self._now(), params)
                self._publish_parameters()

    def _publish_parameters(self) -> None:
        """Latch the gait in force, with the names, so a bag is self-describing."""
        document = {**self.runner.params.as_dict(), "n_modules": self.robot.n_modules,
                    "phase_lag_effective": self.runner.gait.phase_lag,
                    "bac_duration": self.runner.gait.bac_duration,
                    "running": self.runner.running, "start_time": self.runner.start_time,
                    "joint_names": self.robot.joint_names, "leg_names": self.robot.leg_names}
        self._params_pub.publish(String(data=json.dumps(document)))


def main(args: list[str] | None = None) -> int:
    return run_node(NODE_NAME, GaitNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
