"""``gait_node``: publishes the open-loop gait's servo setpoints for N leg pairs.

A thin shell around :class:`mt_gait.gait.GaitRunner`: declares the parameters, evaluates the
gait at the node clock's time on every tick (so sim time and late ticks are honoured) and
publishes the setpoints and the intended bac schedule. Ticks come from a
:class:`~mt_robot.ros.clock_ticker.ClockTicker` thread on the grid of ``1 / rate_hz`` of the node
clock; the executor serves the services and parameters. With ``feedback`` on, each tick takes
the measured contacts waiting on its subscription (on sim time, waiting for one still on
its way: :class:`~mt_gait.feedback.SampleGrid`) into a
:class:`~mt_gait.feedback.LatestContacts` buffer and feeds the newest with the intended ones
to :class:`~mt_gait.feedback.FeedbackController`,
which sets the vertical wave's amplitude once per period. See README.md for every topic,
service and parameter.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import fields, replace

import rclpy

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_gait.feedback import (HOLDING, STATE_NAMES, TIMED_OUT, ContactSource,
                               FeedbackSettings, GaitFeedback, LatestContacts, SampleGrid,
                               body_pitch_limit, check_feedback_settings,
                               check_open_loop_amplitude)
from mt_gait.gait import TWO_PI, GaitParams, GaitRunner, check_gait_params
from mt_robot.ros.wire import JointStateFrames
from mt_robot.ros.clock_ticker import ClockTicker
from mt_robot.ros.direct_take import (MessageWaiter, TakenByOwner, no_callback,
                                      take_serialized)
from mt_robot.ros.qos import LATCHED, STREAM
from mt_robot.contract.description import load_robot
from mt_robot.contract.parameters import ParamSpec
from mt_robot.ros.node_support import (StartupError, declare_parameters,
                                       refuse_unknown_parameters, robot_parameters,
                                       run_node)

NODE_NAME = "gait_node"
DEFAULTS = GaitParams()
#: Live gait changes refused while this many cross-fades are under way: each sample blends
#: every gait of the chain (21.7 ms a sample at 900, past the 10 ms tick, and a
#: RecursionError that stopped the node at 1200). The feedback's once-per-period changes
#: stay under 51 (ramp_time 10 s over a period of 0.2 s) on top of these.
MAX_LIVE_FADES = 32
FEEDBACK = FeedbackSettings()

#: Every parameter of gait_node; the gait's own are the fields of GaitParams.
PARAMETERS = (
    *robot_parameters(),
    ParamSpec("rate_hz", 100.0, "setpoint publishing rate", "Hz", 1.0, 1000.0, read_only=True),
    ParamSpec("autostart", True, "start the gait as soon as the clock runs", read_only=True),
    ParamSpec("period", DEFAULTS.period, "gait period tau", "s", 0.2, 20.0),
    ParamSpec("body_amplitude", DEFAULTS.body_amplitude, "body wave amplitude A_b", "rad",
              0.0, 1.5, also="at most the body yaw joints' limit (robot description)"),
    ParamSpec("phase_lag", DEFAULTS.phase_lag, "phase lag dphi between consecutive modules",
              "rad", 0.0, TWO_PI),
    ParamSpec("body_waves", DEFAULTS.body_waves, "waves on the body k; > 0 sets "
              "phase_lag = 2 pi k / N, 0 uses phase_lag", "", 0.0, 8.0),
    ParamSpec("duty_factor", DEFAULTS.duty_factor, "fraction D of the period in stance", "",
              0.05, 0.95),
    ParamSpec("lift_amplitude", DEFAULTS.lift_amplitude, "lift angle A_l at mid-swing", "rad",
              0.0, 1.5, also="at most the lift joints' upper limit (robot description)"),
    ParamSpec("vertical_amplitude", DEFAULTS.vertical_amplitude, "contact modulation: "
              "amplitude A_v of the vertical body wave on the pitch joints", "rad", 0.0, 1.5,
              also="at most the body pitch joints' limit (robot description) and, with "
              "feedback, feedback_max_amplitude"),
    ParamSpec("vertical_phase", DEFAULTS.vertical_phase, "phase phi_v of the vertical body "
              "wave against the stepping", "rad", -3.141592653589793, 3.141592653589793),
    ParamSpec("direction", DEFAULTS.direction, "1 forward, -1 backward", "", -1, 1, step=2),
    ParamSpec("leg_phase_offset", DEFAULTS.leg_phase_offset, "phase phi_0 of the stepping "
              "against the body wave", "rad", -3.141592653589793, 3.141592653589793),
    ParamSpec("ramp_time", DEFAULTS.ramp_time, "ramp from/to the neutral pose and blend time "
              "of live changes", "s", 0.0, 10.0),
    ParamSpec("feedback", False, "contact feedback sets vertical_amplitude from the measured "
              "contacts; false: the open-loop gait", read_only=True),
    ParamSpec("feedback_source", "contacts", "where measured contacts come from: "
              "contacts/measured (simulation) or the lift joints' effort in joint_states "
              "(hardware)", read_only=True, choices=("contacts", "effort")),
    ParamSpec("feedback_effort_threshold", 0.0, "lift effort above which a leg is in contact; "
              "0: the analysis's default (twice the unloaded leg's torque)", "N*m", 0.0, 100.0,
              read_only=True),
    ParamSpec("feedback_gain", FEEDBACK.gain, "A_v per unit of mean contact-ratio deviation "
              "from flat ground", "rad", 0.0, 10.0, read_only=True),
    ParamSpec("feedback_window", FEEDBACK.window, "bacs per leg the contact ratio and b-hat "
              "are taken over", "", 1, 1000, step=1, read_only=True),
    ParamSpec("feedback_reference", FEEDBACK.reference, "flat-ground contact ratio at "
              "A_v = 0", "", 0.0, 1.0, read_only=True),
    ParamSpec("feedback_reference_slope", FEEDBACK.reference_slope, "fall of the flat-ground "
              "contact ratio per rad of A_v", "1/rad", 0.0, 10.0, read_only=True),
    ParamSpec("feedback_max_amplitude", FEEDBACK.max_amplitude, "largest A_v the feedback "
              "sets", "rad", 0.0, 1.5, read_only=True,
              also="at most the body pitch joints' limit (robot description)"),
    ParamSpec("feedback_rate_limit", FEEDBACK.rate_limit, "fastest change of A_v", "rad/s",
              0.001, 1.0, read_only=True),
    ParamSpec("feedback_timeout", FEEDBACK.timeout, "time without contact data after which "
              "A_v returns to vertical_amplitude", "s", 0.1, 60.0, read_only=True),
)
GAIT_FIELDS = tuple(f.name for f in fields(GaitParams))
FEEDBACK_FIELDS = tuple(f.name for f in fields(FeedbackSettings))
#: Wall seconds a tick on sim time waits for a contact sample the simulator has published
#: but DDS not yet delivered: it comes within a millisecond or two, so this only bounds a
#: simulator that stopped in between.
SAMPLE_WAIT = 0.05


class GaitNode(Node):
    """Publishes ``joint_commands`` and ``contacts/intended`` at ``rate_hz``."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        values = declare_parameters(self, PARAMETERS)
        # here, before anything is published or the ticker starts: after the constructor,
        # in run_node, it came after the first tick (autostart) at a fast rate
        refuse_unknown_parameters(self)
        self.robot = load_robot(values["n_modules"], values["robot_config"] or None)
        params = GaitParams(**{name: values[name] for name in GAIT_FIELDS})
        try:
            check_gait_params(params, self.robot)
        except ValueError as err:
            raise StartupError(f"parameter {err}") from None
        self.runner = GaitRunner(self.robot, params)
        self._autostart = values["autostart"]
        self._feedback = _Feedback(self, values) if values["feedback"] else None

        # serialized once, stamped and filled per tick (see mt_robot.ros.wire)
        self._commands = JointStateFrames(self.robot.joint_names, ("position", "velocity"))
        self._contacts = JointStateFrames(self.robot.leg_names, ("position",))
        self._command_pub = self.create_publisher(JointState, "joint_commands", STREAM)
        self._contact_pub = self.create_publisher(JointState, "contacts/intended", STREAM)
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
        if self._feedback is not None:
            self._feedback.destroy()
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
            params = self.runner.params
            if self._feedback is not None:   # the gait's own A_v, not the one feedback set
                params = replace(params, vertical_amplitude=self._feedback.open_loop_amplitude)
            self.runner = GaitRunner(self.robot, params)
            if self._feedback is not None:
                self._feedback.restart(params)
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
            if self._feedback is not None and self.runner.running:
                self._feedback.tick(now_ns, sample.contacts)
        self._command_pub.publish(self._commands.pack(now_ns, sample.positions,
                                                      sample.velocities))
        self._contact_pub.publish(self._contacts.pack(now_ns, sample.contacts))

    def _on_start(self, _request, response):
        with self._lock:
            self._autostart = False
            response.success = self.runner.start(self._now())
            if response.success and self._feedback is not None:
                self._feedback.loop.resync()   # it was not fed while the gait stood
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
        fades = self.runner.fades(self._now())
        if fades >= MAX_LIVE_FADES and any(p.name in GAIT_FIELDS for p in parameters):
            return SetParametersResult(successful=False, reason=(
                f"refused: {fades} cross-fades of earlier changes are still under way "
                f"(ramp_time {self.runner.params.ramp_time:g} s each); change again once "
                "some have ended"))
        try:
            params = self._changed_params(parameters)
            check_gait_params(params, self.robot)
            if self._feedback is not None and any(p.name == "vertical_amplitude"
                                                  for p in parameters):
                check_open_loop_amplitude(self._feedback.settings, params.vertical_amplitude)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=f"refused: {err}")
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters) -> None:
        with self._lock:
            params = self._changed_params(parameters)
            if self._feedback is not None:
                self._feedback.follow(parameters, params)
            if params != self.runner.params:
                self.runner.set_params(self._now(), params)
                self._publish_parameters()

    def _publish_parameters(self) -> None:
        """Latch the gait in force, with the names, so a bag is self-describing."""
        self._params_pub.publish(String(data=json.dumps(self.runner.parameters_document())))


class _Feedback:
    """gait_node's contact feedback: the subscription into a :class:`LatestContacts`, the
    controller run from the tick, and ``feedback/state``."""

    def __init__(self, node: GaitNode, values: dict):
        self.node = node
        self.settings = FeedbackSettings(**{name: values[f"feedback_{name}"]
                                            for name in FEEDBACK_FIELDS})
        try:
            check_feedback_settings(self.settings, body_pitch_limit(node.robot),
                                    node.runner.params.vertical_amplitude)
        except ValueError as err:
            raise StartupError(f"parameter {err}") from None
        self.contacts = LatestContacts()
        self.loop = GaitFeedback(self.settings, 2 * node.robot.n_modules, node.runner.params)
        legs = node.robot.leg_names
        self._state = JointState(name=[*legs, *STATE_NAMES])
        self._state_pub = node.create_publisher(JointState, "feedback/state", STREAM)
        source = values["feedback_source"]
        self.source = ContactSource(source, legs, values["feedback_effort_threshold"],
                                    node.robot.to_urdf() if source == "effort" else "")
        self._topic = self.source.topic
        # Taken by the tick, not the executor: a sample the simulator published before the
        # tick's /clock is then nearly always there at that tick, as in an in-process trial.
        # Through the executor it came a tick late often enough that the nodes' mean contact
        # ratio strayed from the in-process one by a median 0.010 and up to 0.049 (7 runs);
        # taken here, a median 0.007 and at most 0.018 (8 runs).
        self._subscription = node.create_subscription(
            JointState, self._topic, no_callback, 10, callback_group=TakenByOwner(), raw=True)
        # On sim time the tick also waits for a sample the simulator published before the
        # tick's /clock but DDS has not delivered yet (SampleGrid).
        self._grid = SampleGrid() if node.get_parameter("use_sim_time").value else None
        self._waiter = MessageWaiter(node, self._subscription)
        node.get_logger().info(f"contact feedback on, from {self._topic}")

    def restart(self, params: GaitParams) -> None:
        """A new controller from the gait's open-loop A_v (after a clock jump)."""
        self.loop.restart(params)
        if self._grid is not None:   # the stamps start again from the new time
            self._grid = SampleGrid()

    @property
    def open_loop_amplitude(self) -> float:
        """The gait's own A_v (the ``vertical_amplitude`` parameter), which the controller
        starts from and returns to."""
        return self.loop.controller.open_loop_amplitude

    def follow(self, changed, params: GaitParams) -> None:
        """A live change of the gait: a new ``vertical_amplitude`` is the open-loop value and
        the A_v in force; a new period spaces the updates."""
        controller = self.loop.controller
        if any(p.name == "vertical_amplitude" for p in changed):
            controller.open_loop_amplitude = params.vertical_amplitude
            controller.amplitude = params.vertical_amplitude
        controller.period = params.period

    def tick(self, now_ns: int, intended) -> None:
        """Feed one tick to the controller (under the node's lock); on a control update,
        cross-fade to the new A_v (:class:`~mt_gait.feedback.GaitFeedback`) and publish the
        state."""
        now = now_ns * 1e-9
        self._take_waiting()
        if self._grid is not None:
            self._await_owed_sample(now_ns)
        measured = self.contacts.get(now)
        result = self.loop.tick(self.node.runner, now, intended, measured)
        if not result.updated:
            return
        if result.changed:
            self.node._publish_parameters()
        if measured is None:
            controller = self.loop.controller
            what = {HOLDING: "holding", TIMED_OUT: "returning to the open-loop"}.get(
                controller.mode, "keeping the open-loop")
            self.node.get_logger().warning(
                f"contact feedback: no fresh {self._topic}, {what} A_v = "
                f"{controller.amplitude:.3f} rad (open loop after {self.settings.timeout} s "
                "without data)", throttle_duration_sec=10.0)
        self._state.header.stamp.sec, self._state.header.stamp.nanosec = divmod(now_ns, 10**9)
        self._state.position = self.loop.state_values()
        self._state_pub.publish(self._state)

    def _await_owed_sample(self, now_ns: int) -> None:
        """Wait, at most :data:`SAMPLE_WAIT` wall seconds, for the sample due at or before
        ``now_ns`` that has not arrived."""
        deadline = time.monotonic() + SAMPLE_WAIT
        while self._grid.owes(now_ns) and (left := deadline - time.monotonic()) > 0:
            self._waiter.wait(left)
            self._take_waiting()

    def _take_waiting(self) -> None:
        """Store every message waiting on the subscription, in order."""
        while (data := take_serialized(self._subscription)) is not None:
            self._on_message(deserialize_message(data, JointState))

    def destroy(self) -> None:
        self._waiter.destroy()

    def _on_message(self, msg: JointState) -> None:
        """Store the message's contacts; a message without every wanted name is ignored,
        with a throttled warning."""
        if self._grid is not None:
            self._grid.saw(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        contacts = self.source.contacts(msg.name, msg.position, msg.effort)
        if contacts is not None:
            self.contacts.put(_seconds(msg), contacts)
            return
        missing = self.source.missing(msg.name)
        if missing:
            self.node.get_logger().warning(
                f"{self._topic} has no entry for {', '.join(missing)}: ignored",
                throttle_duration_sec=10.0)


def _seconds(msg: JointState) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def main(args: list[str] | None = None) -> int:
    return run_node(NODE_NAME, GaitNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
