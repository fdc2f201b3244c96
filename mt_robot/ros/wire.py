"""Standard messages as serialized CDR, written and read without rclpy's conversion (pure).

The hot loops of the stack publish the same message types hundreds or thousands of times
per second: gait_node two JointStates per tick at up to 500 Hz, the bridge /clock, two
JointStates and an Odometry per state publication, and it takes ``joint_commands`` at the
gait's rate. rclpy converts a whole Python message on each publish and take (about 15 us
for a JointState of 23 joints, every name string included), while publishing or taking
the serialized bytes costs a few microseconds. So:

* :class:`JointStateFrames`, :class:`ClockFrame` and :class:`OdometryFrame` lay a message
  out once and per publication write only the stamp and the values into it;
* :class:`JointStateReader` decodes a serialized JointState, the name strings only when
  they differ from the previous message's (a commander sends the same names every time).

The layout is the OMG CDR (XCDR1) encoding that ROS 2 uses on the wire: a 4-byte
encapsulation header (``00 01 00 00`` little-endian, ``00 00 00 00`` big-endian), then
the fields in order, each aligned to its own size counted from the end of the header; a
string is a uint32 length (with the terminating NUL) and its bytes; a sequence is a uint32
count and its elements. The frames write little-endian; the reader reads both.
"""
from __future__ import annotations

import struct
from typing import NamedTuple, Sequence

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"   # CDR_LE, no options
BYTE_ORDERS = {b"\x00\x01": "<", b"\x00\x00": ">"}   # encapsulation id: CDR_LE, CDR_BE
ARRAY_FIELDS = ("position", "velocity", "effort")


class JointStateFrames:
    """JointState messages with ``names`` and ``frame_id``, and one value per joint in each
    of ``fields`` (a subset of position, velocity, effort; the others empty)."""

    def __init__(self, names: Sequence[str], fields: Sequence[str], frame_id: str = ""):
        unknown = set(fields) - set(ARRAY_FIELDS)
        if unknown:
            raise ValueError(f"unknown JointState fields {sorted(unknown)}; "
                             f"expected some of {list(ARRAY_FIELDS)}")
        self.names, self.fields = list(names), tuple(fields)
        body = bytearray(8)   # header.stamp: sec (int32), nanosec (uint32)
        _string(body, frame_id)
        _uint32(body, len(self.names))
        for name in self.names:
            _string(body, name)
        self._slices = {}
        for field in ARRAY_FIELDS:
            count = len(self.names) if field in self.fields else 0
            _uint32(body, count)
            if count:
                _align(body, 8)
                self._slices[field] = slice(len(ENCAPSULATION) + len(body),
                                            len(ENCAPSULATION) + len(body) + 8 * count)
                body += bytes(8 * count)
        self._buffer = bytearray(ENCAPSULATION) + body

    def pack(self, stamp_ns: int, *arrays) -> bytes:
        """The serialized message stamped ``stamp_ns`` (integer nanoseconds), with one array
        of floats per field of ``fields``, in that order."""
        if len(arrays) != len(self.fields):
            raise ValueError(f"expected {len(self.fields)} arrays ({', '.join(self.fields)}), "
                             f"got {len(arrays)}")
        buffer = self._buffer
        _pack_stamp(buffer, stamp_ns)
        for field, values in zip(self.fields, arrays):
            data = np.asarray(values, dtype="<f8")
            if data.shape != (len(self.names),):
                raise ValueError(f"{field}: expected {len(self.names)} values, got "
                                 f"shape {data.shape}")
            buffer[self._slices[field]] = data.tobytes()
        return bytes(buffer)

    def pack_rows(self, stamps_ns: Sequence[int], *tables) -> np.ndarray:
        """The messages :meth:`pack` gives for each stamp of ``stamps_ns`` and the row of
        each table (one per field of ``fields``, a row of values per stamp), byte for
        byte, laid out at once (0.3 against 2 to 5 us a message) as the rows of a uint8
        table."""
        if len(tables) != len(self.fields):
            raise ValueError(f"expected {len(self.fields)} tables ({', '.join(self.fields)}), "
                             f"got {len(tables)}")
        rows = _stamped_rows(self._buffer, stamps_ns)
        for field, values in zip(self.fields, tables):
            data = np.asarray(values, dtype="<f8")
            if data.shape != (len(rows), len(self.names)):
                raise ValueError(f"{field}: expected {len(rows)} rows of {len(self.names)} "
                                 f"values, got shape {data.shape}")
            _put_doubles(rows, self._slices[field].start, data)
        return rows


class ClockFrame:
    """rosgraph_msgs/Clock messages."""

    def pack(self, time_ns: int) -> bytes:
        """The serialized Clock for ``time_ns`` (integer nanoseconds)."""
        return ENCAPSULATION + struct.pack("<iI", *divmod(time_ns, 10**9))

    @staticmethod
    def unpack(data: bytes) -> int:
        """The time of a serialized Clock in integer nanoseconds; :class:`ValueError` if
        ``data`` is not one."""
        return _read_stamp(data, 12)[1]


class OdometryFrame:
    """nav_msgs/Odometry messages in ``frame_id`` of ``child_frame_id``, covariances 0
    (unknown)."""

    def __init__(self, frame_id: str, child_frame_id: str):
        body = bytearray(8)   # header.stamp
        _string(body, frame_id)
        _string(body, child_frame_id)
        _align(body, 8)
        self._pose = len(ENCAPSULATION) + len(body)
        body += bytes(8 * (7 + 36))     # pose.pose (position, orientation), covariance
        self._twist = len(ENCAPSULATION) + len(body)
        body += bytes(8 * (6 + 36))     # twist.twist (linear, angular), covariance
        self._buffer = bytearray(ENCAPSULATION) + body

    def pack(self, stamp_ns: int, position, orientation, linear, angular) -> bytes:
        """The serialized Odometry stamped ``stamp_ns``: ``position`` (x, y, z) m and
        ``orientation`` (x, y, z, w) of the child frame in the frame, its ``linear`` m/s and
        ``angular`` rad/s velocity in the child frame."""
        buffer = self._buffer
        _pack_stamp(buffer, stamp_ns)
        struct.pack_into("<7d", buffer, self._pose, *position, *orientation)
        struct.pack_into("<6d", buffer, self._twist, *linear, *angular)
        return bytes(buffer)

    def pack_rows(self, stamps_ns: Sequence[int], positions, orientations, linear,
                  angular) -> np.ndarray:
        """The messages :meth:`pack` gives for each stamp of ``stamps_ns`` and the row of
        each table (``positions`` k x 3, ``orientations`` k x 4, ``linear`` and ``angular``
        k x 3), byte for byte, laid out at once as the rows of a uint8 table."""
        rows = _stamped_rows(self._buffer, stamps_ns)
        tables = [np.asarray(table, dtype="<f8")
                  for table in (positions, orientations, linear, angular)]
        if [table.shape for table in tables] != [(len(rows), n) for n in (3, 4, 3, 3)]:
            raise ValueError(f"expected tables of {len(rows)} rows of 3, 4, 3 and 3 values, "
                             f"got shapes {[table.shape for table in tables]}")
        _put_doubles(rows, self._pose, np.hstack(tables[:2]))
        _put_doubles(rows, self._twist, np.hstack(tables[2:]))
        return rows


class JointStateView(NamedTuple):
    """The fields of a serialized JointState: arrays are read-only views of its bytes."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class JointStateReader:
    """Decodes serialized sensor_msgs/JointState messages.

    The name strings are decoded only when their bytes differ from the previous message's;
    otherwise the previous ``names`` tuple itself is returned, so a consumer can recognise
    an unchanged name list by identity.
    """

    def __init__(self):
        self._names_at = -1        # offset of the previous message's name sequence
        self._names_bytes = b""    # and its bytes
        self._names: tuple[str, ...] = ()

    def read(self, data: bytes) -> JointStateView:
        """The fields of ``data``; :class:`ValueError` saying what is wrong if it is not a
        complete CDR JointState."""
        order, stamp_ns = _read_stamp(data, 16)   # header.stamp and a frame_id length
        frame_id, offset = _string_at(data, 12, order)
        if offset == self._names_at and data.startswith(self._names_bytes, offset):
            offset += len(self._names_bytes)
        else:
            start = offset
            count, offset = _count_at(data, offset, order, 5)  # a string: 4 + 1 bytes at least
            names = []
            for _ in range(count):
                name, offset = _string_at(data, offset, order)
                names.append(name)
            self._names_at, self._names_bytes = start, data[start:offset]
            self._names = tuple(names)
        position, offset = _doubles_at(data, offset, order)
        velocity, offset = _doubles_at(data, offset, order)
        effort, offset = _doubles_at(data, offset, order)
        return JointStateView(stamp_ns, frame_id, self._names, position, velocity, effort)


_EMPTY = np.empty(0)
_EMPTY.flags.writeable = False


def _read_stamp(data: bytes, size: int) -> tuple[str, int]:
    """The byte order of a message of at least ``size`` bytes and the stamp (int32 sec,
    uint32 nanosec) that begins its body, in integer nanoseconds."""
    order = BYTE_ORDERS.get(bytes(data[:2]))
    if order is None:
        raise ValueError(f"not a CDR message: encapsulation header {bytes(data[:4]).hex()!r}")
    if len(data) < size:
        raise ValueError(f"truncated: {len(data)} bytes")
    sec, nanosec = struct.unpack_from(order + "iI", data, 4)
    return order, sec * 10**9 + nanosec


def _count_at(data: bytes, offset: int, order: str, element_size: int) -> tuple[int, int]:
    """A uint32 length at ``offset`` (aligned) and the offset after it, checked against the
    bytes left for elements of ``element_size`` bytes at least."""
    offset += -(offset - len(ENCAPSULATION)) % 4
    if offset + 4 > len(data):
        raise ValueError(f"truncated at byte {offset} of {len(data)}")
    (count,) = struct.unpack_from(order + "I", data, offset)
    offset += 4
    if count * element_size > len(data) - offset:
        raise ValueError(f"a sequence of {count} elements does not fit in the "
                         f"{len(data) - offset} bytes left")
    return count, offset


def _string_at(data: bytes, offset: int, order: str) -> tuple[str, int]:
    size, offset = _count_at(data, offset, order, 1)
    end = offset + size
    if size == 0 or data[end - 1] != 0:
        raise ValueError("a string is not NUL-terminated")
    try:
        return data[offset:end - 1].decode("utf-8"), end
    except UnicodeDecodeError as err:
        raise ValueError(f"a string is not UTF-8: {err}") from None


def _doubles_at(data: bytes, offset: int, order: str) -> tuple[np.ndarray, int]:
    count, offset = _count_at(data, offset, order, 8)
    if count == 0:
        return _EMPTY, offset
    offset += -(offset - len(ENCAPSULATION)) % 8
    end = offset + 8 * count
    if end > len(data):
        raise ValueError(f"truncated at byte {offset} of {len(data)}")
    return np.frombuffer(data, order + "f8", count, offset), end


def _pack_stamp(buffer: bytearray, stamp_ns: int) -> None:
    """Write header.stamp (sec int32, nanosec uint32) at the start of the body."""
    struct.pack_into("<iI", buffer, len(ENCAPSULATION), *divmod(stamp_ns, 10**9))


def _stamped_rows(frame: bytearray, stamps_ns: Sequence[int]) -> np.ndarray:
    """A table of copies of ``frame``, one row per stamp, header.stamp written in each."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    sec, nanosec = np.divmod(stamps, 10**9)
    if len(sec) and not (-2**31 <= sec.min() and sec.max() < 2**31):
        raise ValueError("a stamp's seconds do not fit header.stamp.sec (int32)")
    rows = np.empty((len(stamps), len(frame)), dtype=np.uint8)
    rows[:] = np.frombuffer(frame, dtype=np.uint8)
    start = len(ENCAPSULATION)
    rows[:, start:start + 4] = sec.astype("<i4").view(np.uint8).reshape(-1, 4)
    rows[:, start + 4:start + 8] = nanosec.astype("<u4").view(np.uint8).reshape(-1, 4)
    return rows


def _put_doubles(rows: np.ndarray, offset: int, values: np.ndarray) -> None:
    """Write the k x n little-endian doubles ``values`` at byte ``offset`` of every row."""
    data = np.ascontiguousarray(values, dtype="<f8")
    width = 8 * data.shape[1]
    rows[:, offset:offset + width] = data.view(np.uint8).reshape(len(rows), width)


def _align(body: bytearray, size: int) -> None:
    body += bytes(-len(body) % size)


def _uint32(body: bytearray, value: int) -> None:
    _align(body, 4)
    body += struct.pack("<I", value)


def _string(body: bytearray, text: str) -> None:
    encoded = text.encode("utf-8") + b"\x00"
    _uint32(body, len(encoded))
    body += encoded
