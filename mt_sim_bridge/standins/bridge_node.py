"""``sim_bridge_node``: the pybullet robot in place of the hardware, on sim time.

A thin shell around :class:`mt_sim_bridge.sim.session.SimSession`. The executor spins in a
background thread and only records what arrives (gait parameters, service requests,
parameter changes); the main thread runs the physics loop: take the joint commands that
arrived, wait as the pacing mode says, apply the command in force, step, publish ``/clock``
and, at ``publish_rate``, the measured state. The loop takes ``joint_commands`` from the
subscription itself: rclpy's Python executor spends about 0.4 ms of CPU per message, as
much as a physics step, so that subscription is in a callback group no executor runs.
docs/sim.md lists every topic, parameter and service.

Pacing: ``fast`` steps as fast as it can; ``realtime`` keeps sim time on the wall clock
(after a stall of more than :data:`REALTIME_MAX_LAG` it re-anchors instead of racing);
``lockstep`` waits, at every control step where a ``command_rate`` tick of the commanding
node falls due, for the command stamped with that step's time, so a run gives the same
result whatever the load.
"""
from __future__ import annotations

import os

# numpy's OpenBLAS threads busy-wait on the second core after a BLAS call; the bridge never
# needs them, and the other nodes of the stack share the machine. Before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import rclpy  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter as RclpyParameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from mt_robot.contract.description import load_robot  # noqa: E402
from mt_robot.ros.direct_take import MessageWaiter, TakenByOwner, no_callback, take_serialized  # noqa: E402,E501
from mt_robot.ros.node_support import (ParamSpec, StartupError, declare_parameters,  # noqa: E402
                                   init_ros, refuse_unknown_parameters, robot_parameters)
from mt_robot.contract.paramfile import ConfigError  # noqa: E402
from mt_robot.ros.qos import LATCHED  # noqa: E402
from mt_sim_bridge.sim.commands import BadCommand, CommandFilter, Throttle  # noqa: E402
from mt_sim_bridge.sim.config import NODE_NAME, SETTINGS, config_from_values  # noqa: E402
from mt_sim_bridge.sim.session import SimSession  # noqa: E402
from mt_sim_bridge.sim.state_frames import StateFrames, settings_document  # noqa: E402

#: Wall seconds between re-publications of /clock while the clock stands still (paused,
#: or lock-step waiting), so a node that joins late still learns the time.
CLOCK_REPEAT = 0.05
#: Wall seconds a joint_commands publisher must have been seen before a bridge that waits
#: for its commander leaves sim time 0: the commander then surely saw the clock at 0, so
#: its tick grid starts there whether it takes its origin at creation or at its first
#: look at the clock.
COMMANDER_GRACE = 0.5
#: Wall seconds lock-step waits before it warns that no command arrives.
LOCKSTEP_PATIENCE = 3.0
#: Realtime pacing re-anchors when it falls this many wall seconds behind.
REALTIME_MAX_LAG = 0.5
#: Wall seconds between two warnings about rejected commands.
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
    """Declares the parameters, builds the session and owns the ROS interfaces."""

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
        self.filter = CommandFilter(self.robot.joint_names)   # physics thread only
        self._warn = Throttle(WARN_INTERVAL)
        self._commander_seen: float | None = None
        self.paused = False
        self.reset_requests: list[dict] = []
        self.gait: dict = {}

        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.joint_pub = self.create_publisher(JointState, "joint_states", 10)
        self.contact_pub = self.create_publisher(JointState, "contacts/measured", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self._settings_pub = self.create_publisher(String, "sim_settings", LATCHED)
        self._summary_pub = self.create_publisher(String, "trial_summary", LATCHED)
        self._rejection = ""                # the reason of the last rejected command
        self._reported_rejections = 0       # rejected commands in the last trial_summary
        self._summary_throttle = Throttle(WARN_INTERVAL)
        self.create_publisher(String, "robot_description", LATCHED).publish(
            String(data=self.robot.to_urdf()))
        self.publish_settings()
        self._commands = self.create_subscription(JointState, "joint_commands", no_callback,
                                                  10, callback_group=TakenByOwner(), raw=True)
        self.command_waiter = MessageWaiter(self, self._commands)   # physics thread only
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
        try:
            document = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        if isinstance(document, dict):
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

    def destroy_node(self) -> None:
        self.command_waiter.destroy()
        super().destroy_node()

    def _wake_loop(self) -> None:
        """Wake the physics loop wherever it waits: paused, or for a command."""
        self.wake.notify_all()
        self.command_waiter.wake()

    # -- physics thread -------------------------------------------------------------------

    def commander_ready(self) -> bool:
        """Whether the clock may leave 0: always, unless the bridge waits for a commander
        (lockstep or ``wait_for_commander``), which must have had a ``joint_commands``
        publisher for :data:`COMMANDER_GRACE` s."""
        config = self.session.config
        if self.session.control_steps > 0 or not (config.pacing == "lockstep"
                                                  or config.wait_for_commander):
            return True
        if self._commands.get_publisher_count() == 0:
            self._commander_seen = None
            return False
        self._commander_seen = self._commander_seen or time.monotonic()
        return time.monotonic() - self._commander_seen >= COMMANDER_GRACE

    def take_commands(self) -> None:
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
            self.publish_summary()

    def handle_reset(self, request: dict) -> None:
        """Rebuild the world with the parameters in force (physics thread)."""
        config = replace(self._next_config, **{name: getattr(self.session.config, name)
                                                for name in IMMEDIATE})
        try:
            terrain = config.load_terrain()
        except ConfigError as err:
            request["message"] = f"reset refused, world unchanged: {err}"
        else:
            self.session.reset(config, terrain)
            self.publish_settings()
            spec = terrain.spec
            request["ok"] = True
            request["message"] = (f"world reset at t = {self.session.time:.6f} s: R_g = "
                                  f"{spec.rugosity}, seed {spec.seed}, friction "
                                  f"{config.world.friction}")
            self.get_logger().info(request["message"])
        request["done"].set()

    def flush(self) -> None:
        """Wait (up to :data:`FLUSH_TIMEOUT` s) until every subscriber has the messages
        published so far, so the last ones of a trial are not lost when the node exits."""
        for publisher in (self.clock_pub, self.joint_pub, self.contact_pub, self.odom_pub,
                          self._summary_pub):
            publisher.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT))

    def publish_settings(self) -> None:
        self._settings_pub.publish(String(data=settings_document(
            self.session.config, self.session.terrain, self.robot)))

    def publish_summary(self) -> None:
        """Latch the trial's figures so far (``running``) or final: its outcome, distance,
        speed, and the rejected joint commands (count and last reason), JSON."""
        document = self.session.summary(self.gait_period()).as_dict()
        document.update(rejected_commands=self.filter.rejected,
                        last_rejection=self._rejection)
        self._reported_rejections = self.filter.rejected
        self._summary_pub.publish(String(data=json.dumps(document)))

    def warn_waiting(self, waited: float) -> None:
        if self._warn.ready():
            self.get_logger().warning(
                f"{self.session.config.pacing}: waited {waited:.1f} s for joint_commands "
                f"stamped t = {self.session.time:.6f} s (command_rate "
                f"{self.session.config.command_rate:g} Hz); is gait_node running on sim time "
                "with the same rate_hz?")

    def gait_period(self) -> float | None:
        """The gait period for the trial summary: the parameter, else gait_parameters."""
        if self.session.config.gait_period > 0:
            return self.session.config.gait_period
        period = self.gait.get("period")
        return float(period) if isinstance(period, (int, float)) and period > 0 else None

    def steady_start(self) -> float | None:
        """Sim time the gait's start ramp ends, from gait_parameters, if known."""
        start, ramp = self.gait.get("start_time"), self.gait.get("ramp_time", 0.0)
        if isinstance(start, (int, float)) and isinstance(ramp, (int, float)):
            return float(start) + float(ramp)
        return None


class Publisher:
    """Publishes the bridge's measurements, each message pre-serialized
    (:class:`mt_sim_bridge.sim.state_frames.StateFrames`)."""

    def __init__(self, node: SimBridgeNode):
        self.node = node
        self.frames = StateFrames(node.robot)
        self.stamp_ns = 0   # the last /clock value, the stamp of the state

    def publish_clock(self, time_ns: int) -> None:
        self.stamp_ns = time_ns
        self.node.clock_pub.publish(self.frames.clock_message(time_ns))

    def publish_state(self) -> None:
        joints, contacts, odom = self.frames.state_messages(self.node.session.world,
                                                            self.stamp_ns)
        self.node.joint_pub.publish(joints)
        self.node.contact_pub.publish(contacts)
        self.node.odom_pub.publish(odom)


def run_loop(node: SimBridgeNode) -> None:
    """The physics loop (main thread) until the trial ends or the context shuts down."""
    session, wake, out = node.session, node.wake, Publisher(node)
    out.publish_clock(session.time_ns)
    out.publish_state()
    node.publish_summary()
    anchor = None        # (wall, sim) pair realtime pacing follows
    wait_began = None    # wall time the clock began waiting for a command
    repeated = 0.0       # wall time /clock was last republished while waiting
    last = None          # (wall, CPU) time of the previous iteration, while the trial runs
    gait = None          # the gait_parameters the trial's steady part was last set from
    while node.context.ok():
        now = (time.perf_counter(), time.process_time())
        if last is not None:
            session.trial.add_time(now[0] - last[0], now[1] - last[1])
        last = now if _trial_running(node) else None
        node.take_commands()
        with wake:
            while node.reset_requests:
                node.handle_reset(node.reset_requests.pop(0))
                anchor = gait = None
                out.publish_clock(session.time_ns)
                out.publish_state()
                node.publish_summary()
            if session.finished():
                break
            if node.paused:
                anchor = None
                if not wake.wait(CLOCK_REPEAT) and node.context.ok():
                    out.publish_clock(session.time_ns)
                continue
            config = session.config
        command = node.filter.command
        if not node.commander_ready() or session.must_wait(command):
            wall = time.monotonic()
            wait_began = wait_began or wall
            waited = wall - wait_began
            if wall - repeated > CLOCK_REPEAT and node.context.ok():
                out.publish_clock(session.time_ns)
                repeated = wall
                if waited > LOCKSTEP_PATIENCE:
                    node.warn_waiting(waited)
            # until a command arrives, a service or parameter change wakes the loop, or the
            # clock is due again
            node.command_waiter.wait(repeated + CLOCK_REPEAT - time.monotonic())
            continue
        wait_began = None
        if config.pacing == "realtime":
            anchor = _pace_realtime(anchor, session.time)
        else:
            anchor = None
        publish = session.advance(command)
        # Every stamp on a topic and every command tick is a clock value; other steps
        # need no /clock, and each publication costs about as much as a physics step.
        if publish or session.command_due():
            out.publish_clock(session.time_ns)
        if publish:
            out.publish_state()
        if node.gait is not gait:   # new gait parameters, or a new trial
            gait = node.gait
            _track_steady_start(node)
    if last is not None:
        session.trial.add_time(time.perf_counter() - last[0], time.process_time() - last[1])
    if session.finished():
        out.publish_state()
        node.publish_summary()
        node.get_logger().info(session.summary(node.gait_period()).line())
        node.flush()


def _trial_running(node: SimBridgeNode) -> bool:
    """Whether wall time counts for the real-time factor: not while paused, nor before the
    first joint command while the bridge holds its clock for it."""
    config = node.session.config
    holds = config.pacing == "lockstep" or config.wait_for_commander
    return not node.paused and (node.filter.command.stamp_ns >= 0 or not holds)


def _track_steady_start(node: SimBridgeNode) -> None:
    start = node.steady_start()
    if start is not None and start != node.session.trial.steady_from:
        node.session.trial.set_steady_from(start)


def _pace_realtime(anchor: tuple[float, float] | None, sim_time: float):
    """Sleep until the wall clock reaches ``sim_time`` on ``anchor``'s time line; returns
    the anchor (a new one at the start and after a stall)."""
    now = time.monotonic()
    if anchor is None:
        return now, sim_time
    target = anchor[0] + (sim_time - anchor[1])
    if now - target > REALTIME_MAX_LAG:
        return now, sim_time
    if target > now:
        time.sleep(target - now)
    return anchor


def main(args: list[str] | None = None) -> int:
    """Run the bridge: exit code 0 after a finished trial or Ctrl-C, 2 after a start-up
    error (one line on stderr), 1 if the simulation failed."""
    from rclpy._rclpy_pybind11 import RCLError
    node = None
    spinner = None
    try:
        init_ros(args)
        node = SimBridgeNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = threading.Thread(target=_spin, args=(executor,), daemon=True)
        spinner.start()
        run_loop(node)
    except (StartupError, ConfigError) as err:
        print(f"{NODE_NAME}: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # Ctrl-C / SIGTERM shut the context down while the physics loop was publishing
        # ("publisher's context is invalid"): a clean stop. Anything else is a failure.
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.session.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        if spinner is not None:
            spinner.join(timeout=2.0)
    return 0


def _spin(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except (ExternalShutdownException, rclpy.executors.ShutdownException):
        pass


if __name__ == "__main__":
    raise SystemExit(main())
