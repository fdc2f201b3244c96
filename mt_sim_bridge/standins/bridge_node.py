"""``sim_bridge_node``: the pybullet robot in place of the hardware, on sim time.

A thin shell around :class:`mt_sim_bridge.sim.session.SimSession` (world, sim clock, trial)
and :class:`mt_sim_bridge.sim.pacing.Pacer` (the pacing policy). The executor spins in a
background thread (:func:`mt_robot.ros.node_support.run_node`) and only records what
arrives (gait parameters, service requests, parameter changes); the main thread runs the
physics loop: take the joint commands that arrived, do what the pacer says (step, sleep,
wait for a command, stand still while paused, republish ``/clock``) and publish ``/clock``
and, at ``publish_rate``, the measured state. The loop takes ``joint_commands`` from the
subscription itself: rclpy's Python executor spends about 0.4 ms of CPU per message, as
much as a physics step, so that subscription is in a callback group no executor runs.
docs/sim.md lists every topic, parameter and service.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import replace

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter as RclpyParameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_robot.contract.description import load_robot
from mt_robot.contract.paramfile import ConfigError
from mt_robot.ros.direct_take import MessageWaiter, TakenByOwner, no_callback, take_serialized
from mt_robot.ros.node_support import (ParamSpec, StartupError, declare_parameters,
                                       refuse_unknown_parameters, robot_parameters, run_node)
from mt_robot.ros.qos import LATCHED
from mt_sim_bridge.sim.commands import BadCommand, CommandFilter, Throttle
from mt_sim_bridge.sim.config import NODE_NAME, SETTINGS, config_from_values
from mt_sim_bridge.sim.gait_document import GaitDocument
from mt_sim_bridge.sim.pacing import (PAUSED, WAIT_FOR_COMMAND, Decision, Pacer, TrialTimer,
                                      counts_for_trial)
from mt_sim_bridge.sim.session import SimSession
from mt_sim_bridge.sim.state_frames import StateFrames, settings_document

#: Wall seconds between two warnings about rejected commands (or a long wait for one).
WARN_INTERVAL = 2.0
#: Wall seconds the end of a trial waits for subscribers to acknowledge the last messages.
FLUSH_TIMEOUT = 2.0
#: Wall seconds a ~/reset request waits for the physics loop.
RESET_TIMEOUT = 10.0

PARAMETERS = (
    *robot_parameters(),
    *(ParamSpec(s.name, s.default, s.description + ("" if s.applies != "reset" else
                                                    " (applied at the next ~/reset)"),
                s.unit, s.low, s.high, read_only=s.applies == "fixed", choices=s.choices)
      for s in SETTINGS),
)
SETTING_NAMES = tuple(s.name for s in SETTINGS)
IMMEDIATE = tuple(s.name for s in SETTINGS if s.applies == "now")


class SimBridgeNode(Node):
    """Declares the parameters, builds the session, owns the ROS interfaces and runs the
    physics loop (:meth:`run`)."""

    def __init__(self):
        super().__init__(NODE_NAME)
        # The bridge is the source of /clock: it stamps everything with its own sim time,
        # so it does not listen to /clock even when the bring-up sets use_sim_time for all.
        self.set_parameters([RclpyParameter("use_sim_time", RclpyParameter.Type.BOOL, False)])
        values = declare_parameters(self, PARAMETERS)
        refuse_unknown_parameters(self)   # before the world is built
        self._values = {name: values[name] for name in SETTING_NAMES}
        try:
            config = config_from_values(self._values)
            self.robot = load_robot(values["n_modules"], values["robot_config"] or None)
            terrain = config.load_terrain()
        except ConfigError as err:
            raise StartupError(f"parameter {err}") from None
        self.session = SimSession(self.robot, config, terrain)
        self._next_config = config          # applied at the next ~/reset

        self.wake = threading.Condition()   # guards everything the two threads share
        self.paused = False
        self.reset_requests: list[dict] = []
        self.gait = GaitDocument()
        # physics thread only:
        self.filter = CommandFilter(self.robot.joint_names)
        self._warn = Throttle(WARN_INTERVAL)
        self._summary_throttle = Throttle(WARN_INTERVAL)
        self._rejection = ""                # the reason of the last rejected command
        self._reported_rejections = 0       # rejected commands in the last trial_summary
        self._steady_gait: GaitDocument | None = None   # the trial's steady part is from
        self._frames = StateFrames(self.robot)
        self._stamp_ns = 0                  # the last /clock value, the stamp of the state

        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.joint_pub = self.create_publisher(JointState, "joint_states", 10)
        self.contact_pub = self.create_publisher(JointState, "contacts/measured", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self._settings_pub = self.create_publisher(String, "sim_settings", LATCHED)
        self._summary_pub = self.create_publisher(String, "trial_summary", LATCHED)
        self.create_publisher(String, "robot_description", LATCHED).publish(
            String(data=self.robot.to_urdf()))
        self.publish_settings()
        self._commands = self.create_subscription(JointState, "joint_commands", no_callback,
                                                  10, callback_group=TakenByOwner(), raw=True)
        self.command_waiter = MessageWaiter(self, self._commands)
        self.pacer = Pacer(self._commands.get_publisher_count)
        self.create_subscription(String, "gait_parameters", self._on_gait_parameters, LATCHED)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Trigger, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(self._apply_change)
        self.get_logger().info(
            f"N = {self.robot.n_modules} on R_g = {terrain.spec.rugosity} "
            f"(seed {terrain.spec.seed}), time step {config.world.time_step:.6g} s, "
            f"pacing {config.pacing}")

    # -- executor thread: record what arrives ---------------------------------------------

    def _on_gait_parameters(self, msg: String) -> None:
        document = GaitDocument.parse(msg.data)
        if document is not None:
            with self.wake:
                self.gait = document

    def _on_reset(self, _request, response):
        done = threading.Event()
        request = {"done": done, "message": ""}
        with self.wake:
            self.reset_requests.append(request)
            self._wake_loop()
        response.success = done.wait(RESET_TIMEOUT) and request.get("ok", False)
        response.message = request["message"] or "the simulation is not running"
        return response

    def _on_pause(self, _request, response):
        with self.wake:
            response.success, self.paused = not self.paused, True
            self._wake_loop()
        response.message = f"paused at t = {self.session.time:.6f} s" if response.success \
            else "already paused"
        return response

    def _on_resume(self, _request, response):
        with self.wake:
            response.success, self.paused = self.paused, False
            self._wake_loop()
        response.message = "resumed" if response.success else "not paused"
        return response

    def _candidate(self, parameters) -> dict:
        return {**self._values, **{p.name: p.value for p in parameters
                                   if p.name in SETTING_NAMES}}

    def _check_change(self, parameters) -> SetParametersResult:
        try:
            config_from_values(self._candidate(parameters))
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=f"refused: {err}")
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters) -> None:
        values = self._candidate(parameters)
        config = config_from_values(values)
        with self.wake:
            self._values, self._next_config = values, config
            now = {name: getattr(config, name) for name in IMMEDIATE}
            self.session.config = replace(self.session.config, **now)
            self._wake_loop()

    def _wake_loop(self) -> None:
        """Wake the physics loop wherever it waits: paused, or for a command."""
        self.wake.notify_all()
        self.command_waiter.wake()

    def destroy_node(self) -> None:
        self.session.close()
        self.command_waiter.destroy()
        super().destroy_node()

    # -- physics thread -------------------------------------------------------------------

    def run(self) -> None:
        """The physics loop until the trial ends or the context shuts down."""
        session, timer = self.session, TrialTimer()
        self._publish_trial_state()
        while self.context.ok():
            session.trial.add_time(*timer.lap(self._trial_counts()))
            self._take_commands()
            with self.wake:
                while self.reset_requests:
                    self._handle_reset(self.reset_requests.pop(0))
                if session.finished():
                    break
                decision = self._decide()
                if decision.action == PAUSED:
                    self._repeat_clock(decision)
                    self.wake.wait(decision.seconds)
                    continue
            if decision.action == WAIT_FOR_COMMAND:
                self._repeat_clock(decision)
                # until a command arrives, a service or parameter change wakes the loop,
                # or the clock is due again
                self.command_waiter.wait(decision.seconds)
                continue
            self._step(decision)
        session.trial.add_time(*timer.lap(False))
        if session.finished():
            self._publish_state()
            self._publish_summary()
            self.get_logger().info(session.summary(self._gait_period()).line())
            self._flush()

    def _decide(self) -> Decision:
        session, config = self.session, self.session.config
        return self.pacer.next(pacing=config.pacing,
                               wait_for_commander=config.wait_for_commander,
                               paused=self.paused, started=session.control_steps > 0,
                               command_missing=session.must_wait(self.filter.command),
                               sim_time=session.time)

    def _step(self, decision: Decision) -> None:
        if decision.seconds > 0:
            time.sleep(decision.seconds)     # realtime pacing
        publish = self.session.advance(self.filter.command)
        # Every stamp on a topic and every command tick is a clock value; other steps
        # need no /clock, and each publication costs about as much as a physics step.
        if publish or self.session.command_due():
            self._publish_clock()
        if publish:
            self._publish_state()
        if self.gait is not self._steady_gait:   # new gait parameters, or a new trial
            self._steady_gait = self.gait
            start = self.gait.steady_start()
            if start is not None and start != self.session.trial.steady_from:
                self.session.trial.set_steady_from(start)

    def _repeat_clock(self, decision: Decision) -> None:
        """Republish the standing clock if it is due, and warn about a long wait."""
        if not decision.repeat_clock or not self.context.ok():
            return
        self._publish_clock()
        if decision.warn and self._warn.ready():
            config = self.session.config
            self.get_logger().warning(
                f"{config.pacing}: waited {decision.waited:.1f} s for joint_commands stamped "
                f"t = {self.session.time:.6f} s (command_rate {config.command_rate:g} Hz); "
                "is gait_node running on sim time with the same rate_hz?")

    def _trial_counts(self) -> bool:
        config = self.session.config
        return counts_for_trial(config.pacing, config.wait_for_commander, self.paused,
                                self.filter.command.stamp_ns >= 0)

    def _take_commands(self) -> None:
        """Merge every joint command that arrived into the command in force; a bad one is
        counted and warned about (throttled), and changes nothing. Taken serialized and
        decoded by the filter: rclpy's conversion to a message costs more."""
        while (data := take_serialized(self._commands)) is not None:
            try:
                self.filter.accept_serialized(data)
            except BadCommand as err:
                self._rejection = str(err)
                if self._warn.ready():
                    self.get_logger().warning(
                        f"rejected joint command ({self.filter.rejected} so far): {err}; "
                        "keeping the last good command")
        # the warnings are throttled; the latched counts catch up within WARN_INTERVAL, so
        # a recorder keeps every burst whole
        if self.filter.rejected != self._reported_rejections \
                and self._summary_throttle.ready():
            self._publish_summary()

    def _handle_reset(self, request: dict) -> None:
        """Rebuild the world with the parameters in force: a new trial."""
        config = replace(self._next_config, **{name: getattr(self.session.config, name)
                                                for name in IMMEDIATE})
        try:
            terrain = config.load_terrain()
        except ConfigError as err:
            request["message"] = f"reset refused, world unchanged: {err}"
        else:
            self.session.reset(config, terrain)
            self.pacer.reanchor()
            self._steady_gait = None
            self.publish_settings()
            self._publish_trial_state()
            spec = terrain.spec
            request["ok"] = True
            request["message"] = (f"world reset at t = {self.session.time:.6f} s: R_g = "
                                  f"{spec.rugosity}, seed {spec.seed}, friction "
                                  f"{config.world.friction}")
            self.get_logger().info(request["message"])
        request["done"].set()

    def _gait_period(self) -> float | None:
        """The gait period for the trial summary: the parameter, else gait_parameters'."""
        return self.session.config.gait_period or self.gait.period()

    def _publish_clock(self) -> None:
        self._stamp_ns = self.session.time_ns
        self.clock_pub.publish(self._frames.clock_message(self._stamp_ns))
        self.pacer.clock_published()

    def _publish_state(self) -> None:
        """joint_states, contacts/measured and odom, stamped with the last /clock value."""
        joints, contacts, odom = self._frames.state_messages(self.session.world,
                                                             self._stamp_ns)
        self.joint_pub.publish(joints)
        self.contact_pub.publish(contacts)
        self.odom_pub.publish(odom)

    def _publish_trial_state(self) -> None:
        """/clock, the measured state and the trial summary, as a trial starts."""
        self._publish_clock()
        self._publish_state()
        self._publish_summary()

    def publish_settings(self) -> None:
        self._settings_pub.publish(String(data=settings_document(
            self.session.config, self.session.terrain, self.robot)))

    def _publish_summary(self) -> None:
        """Latch the trial's figures so far (``running``) or final: its outcome, distance,
        speed, and the rejected joint commands (count and last reason), JSON."""
        document = self.session.summary(self._gait_period()).as_dict()
        document.update(rejected_commands=self.filter.rejected,
                        last_rejection=self._rejection)
        self._reported_rejections = self.filter.rejected
        self._summary_pub.publish(String(data=json.dumps(document)))

    def _flush(self) -> None:
        """Wait (up to :data:`FLUSH_TIMEOUT` s) until every subscriber has the messages
        published so far, so the last ones of a trial are not lost when the node exits."""
        for publisher in (self.clock_pub, self.joint_pub, self.contact_pub, self.odom_pub,
                          self._summary_pub):
            publisher.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT))


def main(args: list[str] | None = None) -> int:
    """Run the bridge: exit code 0 after a finished trial or Ctrl-C, 2 after a start-up
    error (one line on stderr), 1 if the simulation failed."""
    return run_node(NODE_NAME, SimBridgeNode, args, main_loop=SimBridgeNode.run)


if __name__ == "__main__":
    raise SystemExit(main())
