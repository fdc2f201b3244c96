"""recorder_node as a separate process, fed by an independent rclpy publisher and by the
real gait_node; its bags are read with mcap + mcap_ros2 and with rosbags and the decoded
values compared with what was published."""
from __future__ import annotations

import signal

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from mt_robot.analysis.report import analyze
from mt_robot.analysis.run import load_run
from mt_robot.bag.qos import load_profiles
from mt_robot.bag.reader import BagError, BagReader
from mt_robot.bag.recover import recover
from test_bag_writer import plain
from test_support.processes import NodeProcess
from test_support.ros import LATCHED, wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


RELIABLE_DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
NOT_OURS = "exclude:=/(rosout|parameter_events)"


def read_both(bag) -> dict[str, list]:
    """Every message of the bag by topic, decoded by mcap_ros2 and by rosbags; asserts the
    two readers agree and returns the (plain) values."""
    mcap_file = next(bag.glob("*.mcap"))
    by_mcap: dict[str, list] = {}
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            by_mcap.setdefault(channel.topic, []).append(plain(msg))
    by_rosbags: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            by_rosbags.setdefault(connection.topic, []).append(
                plain(reader.deserialize(raw, connection.msgtype)))
    assert by_mcap == by_rosbags
    return by_mcap


def channels(bag) -> dict:
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        summary = make_reader(stream).get_summary()
    return {c.topic: (summary.schemas[c.schema_id].name, c.metadata)
            for c in summary.channels.values()}


def recording(observer, topic: str) -> bool:
    """True once recorder_node subscribes to ``topic``."""
    return any(info.node_name == "recorder_node"
               for info in observer.node.get_subscriptions_info_by_topic(topic))


def sample_messages(k: int) -> dict:
    """One message of each recorded type, with values that depend on ``k``."""
    joints = JointState(name=["leg_0_left", "leg_0_right"], position=[k * 0.5, 1.0],
                        velocity=[], effort=[-k * 0.25, 3.0])
    joints.header.stamp.sec, joints.header.stamp.nanosec = k, 1000 * k
    odom = Odometry(child_frame_id="base_link")
    odom.header.frame_id = "odom"
    odom.pose.pose.position.x = 0.01 * k
    odom.pose.covariance[7] = float(k)
    clock = Clock()
    clock.clock.sec = 100 + k
    diagnostics = DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.WARN, name=f"motor {k}", message="hot",
        values=[KeyValue(key="temperature", value=str(40 + k))])])
    return {"/contacts/intended": joints, "/odom": odom, "/clock": clock,
            "/diagnostics": diagnostics}


def start_publishers(node) -> dict:
    types = {"/contacts/intended": JointState, "/odom": Odometry, "/clock": Clock,
             "/diagnostics": DiagnosticArray}
    return {topic: node.create_publisher(t, topic, RELIABLE_DEEP) for topic, t in types.items()}


def publish(publishers: dict, count: int) -> dict[str, list]:
    published = {topic: [] for topic in publishers}
    for k in range(count):
        for topic, msg in sample_messages(k).items():
            publishers[topic].publish(msg)
            published[topic].append(msg)
    for publisher in publishers.values():
        assert publisher.wait_for_all_acked(Duration(seconds=10))
    return published


def test_sigterm_closes_a_bag_that_two_readers_decode(ros_node, tmp_path):
    node = ros_node.node
    latched = node.create_publisher(String, "gait_parameters", LATCHED)
    parameters = String(data='{"period": 2.0, "duty_factor": 0.5}')
    latched.publish(parameters)  # before the recorder exists: it must still get it
    publishers = start_publishers(node)
    bag = tmp_path / "bag"
    recorder = NodeProcess("recorder_node", "--ros-args", "-p", f"output:={bag}",
                           "-p", NOT_OURS, "-p", "flush_period:=1.0")
    try:
        wait_until(lambda: all(p.get_subscription_count() for p in
                               [latched, *publishers.values()]), 60, "the recorder's subscriptions")
        published = publish(publishers, 150)
    finally:
        code = recorder.stop(signal.SIGTERM, timeout=30)
    assert code == 0, recorder.output()
    decoded = read_both(bag)
    expected = {topic: [plain(m) for m in msgs] for topic, msgs in published.items()}
    expected["/gait_parameters"] = [plain(parameters)]
    assert decoded == expected

    recorded = channels(bag)
    assert recorded["/contacts/intended"][0] == "sensor_msgs/msg/JointState"
    graph_hash = str(node.get_publishers_info_by_topic("/odom")[0].topic_type_hash)
    assert recorded["/odom"][1]["topic_type_hash"] == graph_hash
    offered = load_profiles(recorded["/gait_parameters"][1]["offered_qos_profiles"])
    assert [(p.reliability, p.durability) for p in offered] == [("reliable", "transient_local")]
    assert "closed" in recorder.output()


def test_sigkill_then_recover_keeps_everything_up_to_the_last_flush(ros_node, tmp_path):
    publishers = start_publishers(ros_node.node)
    bag = tmp_path / "bag"
    recorder = NodeProcess("recorder_node", "--ros-args", "-p", f"output:={bag}",
                           "-p", NOT_OURS, "-p", "flush_period:=0.1")
    try:
        wait_until(lambda: all(p.get_subscription_count() for p in publishers.values()), 60,
                   "the recorder's subscriptions")
        published = publish(publishers, 100)

        def on_disk() -> int:
            with BagReader(bag) as reader:
                return sum(1 for _ in reader.messages())
        wait_until(lambda: on_disk() == 400, 10, "every message flushed to disk", poll=0.1)
    finally:
        recorder.stop(signal.SIGKILL)
    assert not (bag / "metadata.yaml").exists()
    report = recover(bag)
    assert not report.was_complete and report.messages == 400
    assert read_both(bag) == {t: [plain(m) for m in msgs] for t, msgs in published.items()}


def test_records_the_gait_node(ros_node, tmp_path):
    intended = ros_node.collect("contacts/intended", JointState, RELIABLE_DEEP)
    commands = ros_node.collect("joint_commands", JointState, RELIABLE_DEEP)
    bag = tmp_path / "gait"
    with NodeProcess("gait_node", "--ros-args", "-p", "n_modules:=2", "-p", "period:=0.6",
                     "-p", "ramp_time:=0.0") as gait:
        ros_node.wait_for_publisher("/gait_parameters", timeout=60)
        recorder = NodeProcess("recorder_node", "--ros-args", "-p", f"output:={bag}",
                               "-p", NOT_OURS)
        try:
            wait_until(lambda: recording(ros_node, "/contacts/intended"), 60,
                       "the recorder to subscribe to contacts/intended")
            seen = len(intended)
            wait_until(lambda: len(intended) > seen + 250, 60, "2.5 s of the gait")
        finally:
            gait.stop(timeout=30)  # the gait first, so the recorder sees its last messages
            code = recorder.stop(timeout=30)
    assert code == 0, recorder.output()

    decoded = read_both(bag)
    assert {"/robot_description", "/gait_parameters", "/joint_commands",
            "/contacts/intended"} <= set(decoded)
    for topic, observed in (("/contacts/intended", intended), ("/joint_commands", commands)):
        recorded = {(m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"]): m
                    for m in decoded[topic]}
        first, last = min(recorded), max(recorded)
        overlap = [plain(m) for _, m in observed
                   if first <= (m.header.stamp.sec, m.header.stamp.nanosec) <= last]
        assert len(overlap) > 200
        assert all(recorded[(m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"])]
                   == m for m in overlap)
    graph = channels(bag)
    assert load_profiles(graph["/robot_description"][1]["offered_qos_profiles"])[0].durability \
        == "transient_local"

    report = analyze(load_run(bag))
    assert report.legs == ("leg_0_left", "leg_0_right", "leg_1_left", "leg_1_right")
    assert report.period == 600_000_000 and report.period_source == "gait_parameters"
    assert len(report.bacs) >= 12
    # Intended bacs last D tau = 0.3 s: typically to one 10 ms sample of the gait node's
    # rate; a tick that comes more than a period late (skipped, as rcl timers do) moves an
    # edge by one more sample. A gait node kept off the CPU for longer (one CI run: a gap of
    # ~0.29 s as the recorder started) skips as many ticks, and a bac around that gap is as
    # short as the node made it: those are judged by the node's own stamps, not by 0.3 s.
    taus = np.array([b.tau for b in report.bacs])
    assert abs(np.median(taus) - 300_000_000) <= 10_000_000
    stamps = report.run.intended.stamps
    late = np.flatnonzero(np.diff(stamps) > 25_000_000)   # ticks the node skipped after these
    on_time = [b for b in report.bacs if not any(
        stamps[k] < b.start + b.tau and stamps[k + 1] > b.start - 25_000_000 for k in late)]
    assert len(on_time) >= 12
    assert all(abs(b.tau - 300_000_000) <= 20_000_000 for b in on_time)
    assert not any(b.observed for b in report.bacs)
    assert any("neither contacts/measured nor joint_states" in m for m in report.missing)


def test_records_a_simulated_run_on_sim_time(ros_node, tmp_path):
    measured = ros_node.collect("contacts/measured", JointState, RELIABLE_DEEP)
    bag = tmp_path / "sim"
    sim = ["--ros-args", "-p", "use_sim_time:=true", "-p", "n_modules:=2"]
    # the recorder does not load the robot: n_modules would be refused as unknown
    recorder = NodeProcess("recorder_node", *sim[:3], "-p", f"output:={bag}", "-p", NOT_OURS)
    bridge = NodeProcess("sim_bridge_node", *sim)
    gait = NodeProcess("gait_node", *sim, "-p", "period:=0.6", "-p", "ramp_time:=0.0")
    try:
        wait_until(lambda: all(recording(ros_node, topic) for topic in (
            "/contacts/measured", "/odom", "/joint_states", "/clock")), 90,
            "the recorder to subscribe to the bridge's topics")
        seen = len(measured)
        wait_until(lambda: len(measured) > seen + 200, 90, "3 s of sim time")
    finally:
        gait.stop(timeout=30)
        bridge.stop(timeout=30)
        code = recorder.stop(timeout=30)
    assert code == 0, recorder.output()

    decoded = read_both(bag)
    assert {"/clock", "/joint_states", "/contacts/measured", "/odom", "/sim_settings",
            "/gait_parameters", "/robot_description"} <= set(decoded)
    recorded = {(m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"]): m
                for m in decoded["/contacts/measured"]}
    first, last = min(recorded), max(recorded)
    overlap = [plain(m) for _, m in measured
               if first <= (m.header.stamp.sec, m.header.stamp.nanosec) <= last]
    assert len(overlap) > 100
    assert all(recorded[(m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"])] == m
               for m in overlap)
    with BagReader(bag) as reader:
        log_times = [m.log_time for m in reader.messages(topics=["/contacts/measured"])]
    stamps = sorted(s * 10**9 + ns for s, ns in recorded)
    # Logged on the sim clock, which is the stamps' clock: at most a few steps apart.
    assert max(log_times) < 10**12 and abs(max(log_times) - stamps[-1]) < 10**8

    report = analyze(load_run(bag))
    assert report.contacts.source == "contacts/measured"
    assert len(report.observed) >= 8 and report.loss is not None
    assert all(0 <= b.c1 + b.tau_u <= b.tau for b in report.observed if not b.lost)
    assert report.cycles and report.transport is not None
    assert report.run.sim_settings["leg_names"] == list(report.legs)


#: The bridge's and gait_node's streams the stalled recorder must keep, with their types.
STREAMS = {"contacts/measured": JointState, "joint_states": JointState, "odom": Odometry,
           "joint_commands": JointState, "contacts/intended": JointState}


def stamp_key(message) -> tuple[int, int]:
    """A message's header stamp as (sec, nanosec)."""
    return message.header.stamp.sec, message.header.stamp.nanosec


def recorded_stamps(bag, topic: str) -> set:
    """The header stamps (sec, nanosec) of ``topic`` in the bag as far as it is written
    (a recorder still running has closed a chunk at least every flush_period)."""
    try:
        with BagReader(bag) as reader:
            return {stamp_key(deserialize_message(m.data, STREAMS[topic]))
                    for m in reader.messages(topics=["/" + topic])}
    except BagError:   # nothing written yet
        return set()


def test_a_recorder_stalled_for_a_second_misses_no_state_message(ros_node, tmp_path):
    """A recorder the machine starves (here frozen with SIGSTOP for 1 s, about 180 state
    messages per topic of a lock-step run) must still get every message of the bridge's
    and gait_node's streams: their publishers keep enough history to resend what it has
    not acknowledged (mt_robot.ros.qos.STREAM; with 10 messages it lost 54 of 254
    contacts/measured messages here). It gets them at a writer's next heartbeat (Fast
    DDS: every 3 s), so the publishers run on until the bag holds the stall."""
    topics = tuple(STREAMS)
    published = {t: ros_node.collect(t, STREAMS[t], RELIABLE_DEEP) for t in topics}
    bag = tmp_path / "stalled"
    sim = ["--ros-args", "-p", "use_sim_time:=true", "-p", "n_modules:=2"]
    recorder = NodeProcess("recorder_node", *sim[:3], "-p", f"output:={bag}", "-p", NOT_OURS)
    bridge = NodeProcess("sim_bridge_node", *sim)
    gait = NodeProcess("gait_node", *sim, "-p", "period:=0.6", "-p", "ramp_time:=0.0")
    measured = published["contacts/measured"]
    try:
        wait_until(lambda: all(recording(ros_node, "/" + topic) and published[topic]
                               for topic in topics), 90,
                   "the recorder to subscribe to the streams, and the test to get each")
        seen = len(measured)
        wait_until(lambda: len(measured) > seen + 60, 90, "1 s of sim time")
        recorder.process.send_signal(signal.SIGSTOP)
        stall_start = stamp_key(measured[-1][1])
        try:
            stalled_from = len(measured)
            wait_until(lambda: len(measured) > stalled_from + 120, 90,
                       "2 s of sim time with the recorder stopped")
        finally:
            recorder.process.send_signal(signal.SIGCONT)
        stall_end = {t: stamp_key(published[t][-1][1]) for t in topics}
        wait_until(lambda: all(stall_end[t] in recorded_stamps(bag, t) for t in topics), 60,
                   "the recorder to get the messages of its stall")
    finally:
        gait.stop(timeout=30)
        bridge.stop(timeout=30)
        code = recorder.stop(timeout=30)
    assert code == 0, recorder.output()
    for topic in topics:
        recorded = recorded_stamps(bag, topic)
        first, last = min(recorded), max(recorded)
        assert first <= stall_start and last >= stall_end[topic], topic
        expected = [stamp_key(m) for _, m in published[topic] if first <= stamp_key(m) <= last]
        missing = [k for k in expected if k not in recorded]
        assert len(expected) > 150 and not missing, (topic, len(missing), len(expected))


@pytest.mark.parametrize("args, message", [
    (["-p", "include:=(unclosed"], "parameter include = '(unclosed' is not allowed"),
    (["-p", "flush_period:=5.0"], "parameter flush_period = 5.0 is not allowed"),
])
def test_bad_parameters_stop_the_recorder_with_one_line(tmp_path, args, message):
    recorder = NodeProcess("recorder_node", "--ros-args", "-p", f"output:={tmp_path / 'b'}",
                           *args)
    assert recorder.wait(timeout=60) == 2
    output = recorder.output()
    recorder.stop()
    assert message in output and output.count("\n") == 1
    assert not (tmp_path / "b").exists()


def test_existing_output_folder_is_refused(tmp_path):
    recorder = NodeProcess("recorder_node", "--ros-args", "-p", f"output:={tmp_path}")
    assert recorder.wait(timeout=60) == 2
    output = recorder.output()
    recorder.stop()
    assert f"parameter output = '{tmp_path}' is not allowed" in output


@pytest.mark.parametrize("include_hidden", [False, True])
def test_include_exclude_and_hidden_topics_over_dds(ros_node, tmp_path, include_hidden):
    """Real topics, a real recorder: only the selected ones end up in the bag."""
    node = ros_node.node
    names = ["/keep/a", "/keep/b", "/drop/c", "/keep/_hidden"]
    publishers = {name: node.create_publisher(String, name, RELIABLE_DEEP) for name in names}
    selected = {"/keep/a"} | ({"/keep/_hidden"} if include_hidden else set())
    bag = tmp_path / "bag"
    recorder = NodeProcess("recorder_node", "--ros-args", "-p", f"output:={bag}",
                           "-p", "include:=/keep/.*", "-p", "exclude:=/keep/b",
                           "-p", f"include_hidden:={str(include_hidden).lower()}",
                           "-p", "discovery_period:=0.1")
    try:
        # One discovery pass sees every topic of the graph: once the selected ones are
        # subscribed, a wrongly selected one would be too.
        wait_until(lambda: all(publishers[name].get_subscription_count() for name in selected),
                   60, f"the recorder's subscriptions to {sorted(selected)}")
        for k in range(5):
            for publisher in publishers.values():
                publisher.publish(String(data=f"m{k}"))
        for name in selected:
            assert publishers[name].wait_for_all_acked(Duration(seconds=10))
        assert not any(publishers[name].get_subscription_count() for name in names
                       if name not in selected)
    finally:
        code = recorder.stop(signal.SIGINT, timeout=30)
    assert code == 0, recorder.output()
    recorded = read_both(bag)
    assert set(recorded) == selected
    assert all(len(messages) == 5 for messages in recorded.values())
