"""``recorder_node``: record the stack's topics into a rosbag2-compatible MCAP bag.

A thin shell around :class:`mt_robot.bag.writer.BagWriter`:

* every ``discovery_period`` it reads the ROS graph and subscribes to each new topic that
  has a publisher and passes the :class:`~mt_robot.bag.selection.TopicSelection` (default:
  every topic); the subscription is raw (the CDR bytes are written untouched) and asks for
  reliable / transient-local delivery when every publisher offers it, as rosbag2 does, so
  latched topics (``robot_description``, ``gait_parameters``, ``sim_settings``) published
  before the recorder joined are recorded too;
* the channel stores the publishers' offered QoS profiles and their RIHS01 type hash (from
  the graph; the installed type description if the graph has none);
* a callback takes every message already waiting on its subscription (up to
  ``MAX_BATCH``) so the executor's per-callback cost is paid once per burst;
* log time = the middleware's receive time (system clock), or the node clock's time with
  ``use_sim_time`` (as rosbag2 records); publish time = the publisher's source timestamp;
* every ``flush_period`` (steady clock, at most 1 s) the chunk in progress goes to disk, so a
  SIGKILL loses at most that much (``matter-transport bag recover`` repairs the file);
* on Ctrl-C / SIGTERM it takes what is still queued, then closes the bag (summary, footer,
  ``metadata.yaml``).

Parameters and topics: docs/bags.md.
"""
from __future__ import annotations

import datetime
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from mt_robot.bag import msgdefs
from mt_robot.common.checks import not_allowed
from mt_robot.bag.qos import QosProfile, QosTime
from mt_robot.bag.selection import TopicSelection
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import CHUNK_SIZE, NEW_BAG_FOLDER, BagWriter
from mt_robot.contract.parameters import ParamSpec
from mt_robot.ros.node_support import (StartupError, declare_parameters,
                                       refuse_unknown_parameters, run_node)

NODE_NAME = "recorder_node"
#: Messages one callback takes from its subscription before yielding to the executor, so
#: the flush and discovery timers run under any load (4096 messages take about 0.15 s at
#: 30 000 msg/s); smaller batches pay the executor's per-callback cost too often.
MAX_BATCH = 4096

PARAMETERS = (
    ParamSpec("output", "", "bag folder to create (must not exist); empty: "
              "matter_transport_<date>-<time> in the working directory", read_only=True),
    ParamSpec("include", "", "regular expression the absolute topic name must match; empty: "
              "every topic", read_only=True),
    ParamSpec("exclude", "", "regular expression of topic names not to record; empty: none",
              read_only=True),
    ParamSpec("include_hidden", False, "also record hidden topics (a name part starting "
              "with _)", read_only=True),
    ParamSpec("discovery_period", 0.5, "how often the graph is checked for new topics", "s",
              0.05, 10.0, read_only=True),
    ParamSpec("flush_period", 0.5, "longest time a received message waits before it is "
              "written to disk", "s", 0.01, 1.0, read_only=True),
    ParamSpec("chunk_size", CHUNK_SIZE, "uncompressed size at which a chunk is closed early",
              "bytes", 4096, 64 * 1024 * 1024, read_only=True),
    ParamSpec("queue_depth", 1000, "messages a subscription holds before the oldest is "
              "dropped", "", 1, 100000, read_only=True),
)


def default_output(now: datetime.datetime | None = None) -> Path:
    """``matter_transport_<YYYY_MM_DD-HH_MM_SS>``, rosbag2's naming with our prefix."""
    return Path(f"matter_transport_{(now or datetime.datetime.now()):%Y_%m_%d-%H_%M_%S}")


def offered_profile(qos) -> QosProfile:
    """An rclpy QoSProfile (as the graph reports a publisher's) in rosbag2's terms."""
    return QosProfile(
        history=qos.history.name.lower(), depth=qos.depth,
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        deadline=QosTime.from_nanoseconds(qos.deadline.nanoseconds),
        lifespan=QosTime.from_nanoseconds(qos.lifespan.nanoseconds),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=QosTime.from_nanoseconds(
            qos.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def subscription_qos(publishers, depth: int) -> QoSProfile:
    """rosbag2's request adapted to the offers: reliable / transient-local only when every
    publisher offers it (then nothing is refused and latched samples arrive)."""
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  for p in publishers)
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class _Channel:
    """One recorded topic: its raw subscription and the bag channel its messages go to."""

    def __init__(self, node: "RecorderNode", channel_id: int, msg_type, name: str,
                 qos: QoSProfile):
        self.node = node
        self.channel_id = channel_id
        self.subscription = node.create_subscription(msg_type, name, self.on_message, qos,
                                                     raw=True)

    def on_message(self, data: bytes, info: dict) -> None:
        self.node.write(self.channel_id, data, info)
        self.take_waiting(MAX_BATCH - 1)

    def take_waiting(self, limit: int | None) -> None:
        """Write up to ``limit`` (None: all) messages already queued on the subscription."""
        sub = self.subscription
        taken = 0
        with sub.handle:
            while limit is None or taken < limit:
                message = sub.handle.take_message(sub.msg_type, True)
                if message is None:
                    return
                self.node.write(self.channel_id, *message)
                taken += 1


class RecorderNode(Node):
    """Discovers topics, subscribes raw and writes every message to the bag."""

    def __init__(self):
        super().__init__(NODE_NAME)
        values = declare_parameters(self, PARAMETERS)
        refuse_unknown_parameters(self)  # before the bag folder is made
        try:
            self.selection = TopicSelection.from_parameters(
                values["include"], values["exclude"], values["include_hidden"])
        except ValueError as err:
            raise StartupError(str(err)) from None
        output = Path(values["output"]) if values["output"] else default_output()
        if not NEW_BAG_FOLDER.test(output):
            raise StartupError("parameter " + not_allowed("output", str(output),
                                                          NEW_BAG_FOLDER.allowed))
        self._depth = values["queue_depth"]
        self._sim_time = self.get_parameter("use_sim_time").value
        try:
            self.writer = BagWriter(output, chunk_size=values["chunk_size"])
        except OSError as err:
            raise StartupError("parameter " + not_allowed(
                "output", str(output), f"a folder where the bag can be created ({err.strerror})")
            ) from None
        self._channels: dict[str, _Channel] = {}
        self._passed_over: set[str] = set()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(values["flush_period"], self.writer.sync, clock=steady)
        self.create_timer(values["discovery_period"], self.discover, clock=steady)
        self.get_logger().info(f"recording to {self.writer.path}")
        self.discover()

    def discover(self) -> None:
        """Subscribe to every selected topic of the graph not recorded yet."""
        for name, types in self.get_topic_names_and_types():
            if name in self._channels or name in self._passed_over \
                    or not self.selection.selects(name):
                continue
            if len(types) != 1:
                self._pass_over(name, f"it has several types {types}")
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if publishers:  # a topic with subscribers only has nothing to record yet
                self._record(name, types[0], publishers)

    def _record(self, name: str, type_name: str, publishers) -> None:
        hashes = [str(p.topic_type_hash) for p in publishers]
        type_hash = next((h for h in hashes if h.startswith("RIHS")), "")
        try:
            msg_type = msgdefs.message_class(type_name)
            topic = installed_topic(name, type_name,
                                    tuple(offered_profile(p.qos_profile) for p in publishers),
                                    type_hash)
        except (ImportError, AttributeError, msgdefs.DefinitionNotFound) as err:
            self._pass_over(name, f"its type {type_name} is not installed ({err})")
            return
        self._channels[name] = _Channel(self, self.writer.add_topic(topic), msg_type, name,
                                        subscription_qos(publishers, self._depth))
        self.get_logger().info(f"recording {name} [{type_name}]")

    def _pass_over(self, name: str, why: str) -> None:
        self._passed_over.add(name)
        self.get_logger().warning(f"not recording {name}: {why}")

    def write(self, channel_id: int, data: bytes, info: dict) -> None:
        log_time = self.get_clock().now().nanoseconds if self._sim_time \
            else info["received_timestamp"]
        self.writer.write(channel_id, data, log_time, info["source_timestamp"],
                          (info["publication_sequence_number"] or 0) & 0xFFFFFFFF)

    def destroy_node(self) -> None:
        """Write what is still queued, close the bag, then destroy the node."""
        for channel in self._channels.values():
            channel.take_waiting(None)
        meta = self.writer.close()
        # After Ctrl-C / SIGTERM the context is shut down and /rosout is gone: plain print.
        print(f"{NODE_NAME}: closed {self.writer.path}: {meta['message_count']} messages on "
              f"{len(meta['topics_with_message_count'])} topics", flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(NODE_NAME, RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
