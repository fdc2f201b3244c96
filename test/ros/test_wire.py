"""The CDR frames and the JointState reader against two CDR implementations: rosbags'
exact serializer byte for byte (rclpy's leaves unset padding bytes, so only its decoding is
compared) and rclpy's serializer and deserializer."""
import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mt_robot.ros.wire import ClockFrame, JointStateFrames, JointStateReader, OdometryFrame
from mt_robot.contract.description import load_robot

STORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = STORE.types


def exact_time(stamp_ns):
    return TYPES["builtin_interfaces/msg/Time"](*divmod(stamp_ns, 10**9))


def exact_cdr(names, stamp_ns, frame_id="", little_endian=True, **arrays):
    """rosbags' serialization of the JointState."""
    header = TYPES["std_msgs/msg/Header"](stamp=exact_time(stamp_ns), frame_id=frame_id)
    values = {field: np.asarray(arrays.get(field, []), dtype=np.float64)
              for field in ("position", "velocity", "effort")}
    msg = TYPES["sensor_msgs/msg/JointState"](header=header, name=list(names), **values)
    return bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState",
                                     little_endian=little_endian))


def rclpy_message(names, stamp_ns, frame_id="", **arrays):
    msg = JointState(name=list(names), **{k: list(map(float, v)) for k, v in arrays.items()})
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    return msg


@pytest.mark.parametrize("n_modules", [1, 2, 3, 8, 16])
@pytest.mark.parametrize("fields", [("position", "velocity"), ("position",),
                                    ("position", "velocity", "effort")])
def test_frames_are_exact_cdr(n_modules, fields):
    names = load_robot(n_modules).joint_names
    frames = JointStateFrames(names, fields)
    rng = np.random.default_rng(n_modules)
    for stamp_ns in (0, 1_797_143_946_211_997_702, 5 * 10**9 + 7):
        arrays = {field: rng.normal(size=len(names)) for field in fields}
        data = frames.pack(stamp_ns, *arrays.values())
        assert data == exact_cdr(names, stamp_ns, **arrays)
        assert deserialize_message(data, JointState) == rclpy_message(names, stamp_ns,
                                                                       **arrays)


def test_odd_names_and_a_frame_id_keep_the_alignment():
    names = ["a", "bc", "def", "ghij", "joint\u00e9"]  # 2..7 bytes with the NUL, UTF-8
    frames = JointStateFrames(names, ("velocity",), frame_id="odom")
    velocity = [1.0, 2.0, 3.0, 4.0, 5.0]
    data = frames.pack(42, velocity)
    assert data == exact_cdr(names, 42, "odom", velocity=velocity)
    assert deserialize_message(data, JointState) == rclpy_message(names, 42, "odom",
                                                                   velocity=velocity)


def test_bad_uses_are_refused():
    with pytest.raises(ValueError, match="unknown JointState fields"):
        JointStateFrames(["a"], ("positions",))
    frames = JointStateFrames(["a", "b"], ("position",))
    with pytest.raises(ValueError, match="expected 1 arrays"):
        frames.pack(0, [1.0, 2.0], [3.0, 4.0])
    with pytest.raises(ValueError, match="position: expected 2 values"):
        frames.pack(0, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("fields", [("position", "velocity"), ("position",),
                                    ("position", "velocity", "effort")])
def test_rows_are_the_messages_pack_gives(fields):
    """pack_rows lays out many messages at once: each row of its table is pack's message,
    byte for byte (bool contacts too, as the gait's intended contacts are packed)."""
    names = load_robot(3).joint_names
    frames = JointStateFrames(names, fields)
    rng = np.random.default_rng(len(fields))
    stamps = [0, 1, 5 * 10**9 + 7, 1_797_143_946_211_997_702, 2**31 * 10**9 - 1]
    tables = [rng.normal(size=(len(stamps), len(names))) for _ in fields]
    tables[-1] = tables[-1] > 0
    assert messages(frames.pack_rows(stamps, *tables)) == \
        [frames.pack(stamp, *rows) for stamp, *rows in zip(stamps, *tables)]
    assert messages(frames.pack_rows([], *(table[:0] for table in tables))) == []
    odometry = OdometryFrame("odom", "base_link")
    poses = [rng.normal(size=(len(stamps), n)) for n in (3, 4, 3, 3)]
    assert messages(odometry.pack_rows(stamps, *poses)) == \
        [odometry.pack(stamp, *rows) for stamp, *rows in zip(stamps, *poses)]


def test_bad_rows_are_refused():
    frames = JointStateFrames(["a", "b"], ("position",))
    with pytest.raises(ValueError, match="expected 1 tables"):
        frames.pack_rows([0], [[1.0, 2.0]], [[3.0, 4.0]])
    with pytest.raises(ValueError, match="position: expected 2 rows of 2 values"):
        frames.pack_rows([0, 1], [[1.0, 2.0]])
    with pytest.raises(ValueError, match="do not fit header.stamp.sec"):
        frames.pack_rows([2**31 * 10**9], [[1.0, 2.0]])
    with pytest.raises(ValueError, match="expected tables of 1 rows of 3, 4, 3 and 3"):
        OdometryFrame("odom", "base_link").pack_rows([0], [[0.0] * 3], [[0.0] * 3],
                                                     [[0.0] * 3], [[0.0] * 3])


@pytest.mark.parametrize("stamp_ns", [0, 1, 12_345_678_901, 2**31 * 10**9 - 1])
def test_clock_frame_is_exact_cdr(stamp_ns):
    data = ClockFrame().pack(stamp_ns)
    exact = TYPES["rosgraph_msgs/msg/Clock"](clock=exact_time(stamp_ns))
    assert data == bytes(STORE.serialize_cdr(exact, "rosgraph_msgs/msg/Clock"))
    clock = deserialize_message(data, Clock).clock
    assert clock.sec * 10**9 + clock.nanosec == stamp_ns
    assert ClockFrame.unpack(serialize_message(deserialize_message(data, Clock))) == stamp_ns
    big_endian = bytes(STORE.serialize_cdr(exact, "rosgraph_msgs/msg/Clock",
                                           little_endian=False))
    assert ClockFrame.unpack(big_endian) == stamp_ns


def test_a_clock_that_is_not_one_is_refused():
    data = ClockFrame().pack(5)
    with pytest.raises(ValueError, match="truncated: 11 bytes"):
        ClockFrame.unpack(data[:11])
    with pytest.raises(ValueError, match="encapsulation header '07070000'"):
        ClockFrame.unpack(b"\x07\x07" + data[2:])


@pytest.mark.parametrize("frames", [("odom", "base_link"), ("", "b"), ("map_frame", "")])
def test_odometry_frame_is_exact_cdr(frames):
    rng = np.random.default_rng(len(frames[0]))
    position, orientation = rng.normal(size=3), rng.normal(size=4)
    linear, angular = rng.normal(size=3), rng.normal(size=3)
    data = OdometryFrame(*frames).pack(7_000_000_123, position, orientation, linear, angular)
    t = TYPES
    vector = t["geometry_msgs/msg/Vector3"]
    exact = t["nav_msgs/msg/Odometry"](
        header=t["std_msgs/msg/Header"](stamp=exact_time(7_000_000_123), frame_id=frames[0]),
        child_frame_id=frames[1],
        pose=t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](*position),
                                             orientation=t["geometry_msgs/msg/Quaternion"](
                                                 *orientation)),
            covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=vector(*linear),
                                               angular=vector(*angular)),
            covariance=np.zeros(36)))
    assert data == bytes(STORE.serialize_cdr(exact, "nav_msgs/msg/Odometry"))
    msg = deserialize_message(data, Odometry)
    assert (msg.header.frame_id, msg.child_frame_id) == frames
    assert msg.pose.pose.orientation.w == orientation[3]
    assert msg.twist.twist.angular.z == angular[2]


def test_the_reader_decodes_what_rclpy_serializes():
    reader = JointStateReader()
    rng = np.random.default_rng(3)
    cases = [(["a"], "", {"position": [1.5]}),
             (load_robot(8).joint_names, "base", {"position": rng.normal(size=23),
                                                  "velocity": rng.normal(size=23)}),
             (["x", "yz", "joint\u00e9"], "odom", {"velocity": [1.0, 2.0, 3.0],
                                                   "effort": [4.0, 5.0, 6.0]}),
             ([], "", {})]
    for names, frame_id, arrays in cases:
        stamp_ns = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
        view = reader.read(serialize_message(rclpy_message(names, stamp_ns, frame_id,
                                                           **arrays)))
        assert (view.stamp_ns, view.frame_id, view.names) == (stamp_ns, frame_id,
                                                              tuple(names))
        for field in ("position", "velocity", "effort"):
            np.testing.assert_array_equal(getattr(view, field), arrays.get(field, []))


def test_the_reader_reads_big_endian_too():
    data = exact_cdr(["a", "b"], 3 * 10**9 + 4, "f", little_endian=False,
                     position=[1.0, -2.0])
    assert data[:2] == b"\x00\x00"
    view = JointStateReader().read(data)
    assert (view.stamp_ns, view.frame_id, view.names) == (3 * 10**9 + 4, "f", ("a", "b"))
    np.testing.assert_array_equal(view.position, [1.0, -2.0])


def test_unchanged_names_are_the_same_tuple_and_changed_ones_are_decoded():
    names = load_robot(3).joint_names
    frames = JointStateFrames(names, ("position",))
    reader = JointStateReader()
    first = reader.read(frames.pack(1, np.zeros(len(names))))
    second = reader.read(frames.pack(2, np.ones(len(names))))
    assert second.names is first.names and second.stamp_ns == 2
    np.testing.assert_array_equal(second.position, np.ones(len(names)))
    renamed = [*names[:-1], names[-1][:-1] + "X"]   # same length, last byte differs
    third = reader.read(JointStateFrames(renamed, ("position",)).pack(3, np.zeros(len(names))))
    assert third.names == tuple(renamed)
    moved = reader.read(JointStateFrames(names, ("position",), frame_id="odom").pack(
        4, np.zeros(len(names))))   # same names at another offset
    assert moved.names == tuple(names) and moved.frame_id == "odom"


def test_the_reader_refuses_malformed_messages_with_the_reason():
    data = JointStateFrames(["a", "bb"], ("position", "velocity")).pack(5, [1.0, 2.0],
                                                                        [3.0, 4.0])
    reader = JointStateReader()
    for cut in range(len(data)):   # every truncation, the cached names included
        with pytest.raises(ValueError):
            reader.read(data[:cut])
    with pytest.raises(ValueError, match="encapsulation header"):
        reader.read(b"\x01\x00\x00\x00" + data[4:])
    huge = bytearray(data)
    huge[20:24] = (10**6).to_bytes(4, "little")   # the name count
    with pytest.raises(ValueError, match="does not fit"):
        JointStateReader().read(bytes(huge))
    unterminated = bytearray(data)
    unterminated[29] = ord("z")   # the NUL of "a"
    with pytest.raises(ValueError, match="NUL-terminated"):
        JointStateReader().read(bytes(unterminated))
    bad_utf8 = bytearray(data)
    bad_utf8[28] = 0xff   # the "a"
    with pytest.raises(ValueError, match="UTF-8"):
        JointStateReader().read(bytes(bad_utf8))


def messages(table) -> list[bytes]:
    """The rows of a table of messages (pack_rows), one bytes object each."""
    return [row.tobytes() for row in table]
