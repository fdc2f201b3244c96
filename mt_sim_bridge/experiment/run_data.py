"""What the analysis would read back from a trial's bag, collected while it is written (pure).

:func:`mt_robot.analysis.run.load_run` decodes every message of a bag with rosbags, which
costs a trial about as much as a fifth of its physics. A trial knows its messages as it
writes them, so :class:`RunCollector` keeps their serialized bytes and builds from them the
:class:`~mt_robot.analysis.run.RunData` that ``load_run`` would return for the finished bag;
``test_experiment_trial`` checks that both are the same. The JointStates of one topic come
from one pre-serialized frame (:class:`mt_robot.ros.wire.JointStateFrames`): the same layout
and length, only the stamp and values differ, so each topic is decoded at once as a table
of bytes, with the offsets :class:`mt_robot.ros.wire.JointStateReader` finds in its first
message.
"""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from mt_robot.analysis import run as analysis_run
from mt_robot.analysis.run import JointSeries, OdomSeries, RunData
from mt_robot.ros.wire import ENCAPSULATION, JointStateReader

JOINT_TOPICS = {f"/{analysis_run.INTENDED}": "intended", f"/{analysis_run.MEASURED}": "measured",
                f"/{analysis_run.JOINT_STATES}": "joint_states"}
DOCUMENT_TOPICS = {f"/{analysis_run.GAIT_PARAMETERS}": "gait_parameters",
                   f"/{analysis_run.SIM_SETTINGS}": "sim_settings",
                   f"/{analysis_run.TRIAL_SUMMARY}": "trial_summary"}
ODOM = f"/{analysis_run.ODOM}"
ROBOT_DESCRIPTION = f"/{analysis_run.ROBOT_DESCRIPTION}"


class RunCollector:
    """Collects a trial's messages (topic name, serialized bytes, log time) as they are
    written, a table of them at a time; :meth:`run_data` is the analysis's view of the bag.

    Messages are only kept while the trial runs and decoded at the end: collecting them as
    they came (the odometry and documents decoded one by one, with the code cold after
    every physics step) cost an N = 3 trial 18 ms, one pass at the end about 2.
    """

    def __init__(self, topics: dict[str, str]):
        self.topics = dict(topics)           # name -> type
        # name -> (rows: serialized messages of one length, their log times), in order
        self._tables: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {
            name: [] for name in topics}

    @property
    def count(self) -> int:
        """Messages collected."""
        return sum(len(rows) for tables in self._tables.values() for rows, _ in tables)

    def add(self, name: str, rows: np.ndarray, log_times: np.ndarray) -> None:
        """Messages on topic ``name`` (one of :attr:`topics`): the rows of the uint8 table
        ``rows``, logged at ``log_times`` (ns), after those added before."""
        self._tables[name].append((rows, log_times))

    def _messages(self, name: str) -> list[tuple[bytes, int]]:
        """``(serialized bytes, log time)`` of each message of topic ``name``."""
        return [(row.tobytes(), int(log_time)) for rows, log_times in self._tables.get(name, [])
                for row, log_time in zip(rows, log_times)]

    def run_data(self, path: Path) -> RunData:
        """The RunData of the complete bag at ``path``, as ``load_run`` builds it."""
        run = RunData(Path(path), "/", True, None, self.count, topics=dict(self.topics))
        for name, kind in JOINT_TOPICS.items():
            setattr(run, kind, _joint_series(self._tables.get(name, [])))
        if self._tables.get(ODOM):
            run.odom = _odometry(self._tables[ODOM])
        documents = {kind: [(log_time, json.loads(_text(data)))
                            for data, log_time in self._messages(name)]
                     for name, kind in DOCUMENT_TOPICS.items()}
        run.gait_parameters = sorted(documents["gait_parameters"], key=lambda r: r[0])
        for kind in ("sim_settings", "trial_summary"):   # the last one
            if documents[kind]:
                setattr(run, kind, max(documents[kind], key=lambda row: row[0])[1])
        urdf = [(log_time, _text(data)) for data, log_time in self._messages(ROBOT_DESCRIPTION)]
        if urdf:
            run.robot_description = max(urdf, key=lambda row: row[0])[1]
        return run


def _odometry(tables: list[tuple[np.ndarray, np.ndarray]]) -> OdomSeries:
    """load_run's OdomSeries of tables of serialized little-endian nav_msgs/Odometry of one
    frame (the same frame ids, so the same layout), sorted by stamp; the fields are read a
    table at a time (0.5 against 1.1 ms message by message for an N = 3 trial's 540), the
    yaw value by value as ``load_run`` computes it (numpy's vectorised arctan2 may differ
    in the last bit)."""
    table = np.concatenate([rows for rows, _ in tables])
    stamps = _stamps(table)
    order = np.argsort(stamps, kind="stable")
    pose = _field(table, _pose_offset(table[0].tobytes()), "<f8", 7)[order]
    yaw = [float(np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
           for qx, qy, qz, qw in pose[:, 3:].tolist()]
    return OdomSeries(stamps[order], pose[:, 0], pose[:, 1], np.array(yaw))


def _pose_offset(data: bytes) -> int:
    """The offset of pose.pose in a serialized little-endian nav_msgs/Odometry ``data``."""
    offset = len(ENCAPSULATION) + 8   # header.stamp
    for _ in range(2):   # header.frame_id, child_frame_id
        (size,) = struct.unpack_from("<I", data, offset)
        offset += 4 + size
        offset += -(offset - len(ENCAPSULATION)) % 4
    return offset + -(offset - len(ENCAPSULATION)) % 8


def _stamps(table: np.ndarray) -> np.ndarray:
    """header.stamp of every row (a serialized message with a header) of ``table``, ns."""
    return _field(table, 4, "<i4", 1)[:, 0].astype(np.int64) * 1_000_000_000 \
        + _field(table, 8, "<u4", 1)[:, 0]


def _joint_series(tables: list[tuple[np.ndarray, np.ndarray]]) -> JointSeries | None:
    """load_run's JointSeries of tables of serialized JointStates of one frame (same layout
    and length) with their log times, NaN where a field is empty, sorted by stamp."""
    if not tables:
        return None
    table = np.concatenate([rows for rows, _ in tables])
    log_times = np.concatenate([times for _, times in tables]).astype(np.int64)
    message = table[0].tobytes()
    first = JointStateReader().read(message)
    base = np.frombuffer(message, np.uint8).__array_interface__["data"][0]
    stamps = _stamps(table)
    width = len(first.names)

    def column(values: np.ndarray) -> np.ndarray:
        if not len(values):
            return np.full((len(table), width), np.nan)
        return _field(table, values.__array_interface__["data"][0] - base, "<f8", width)

    order = np.argsort(stamps, kind="stable")
    return JointSeries(stamps[order], first.names, column(first.position)[order],
                       column(first.effort)[order], log_times[order])


def _field(table: np.ndarray, offset: int, dtype: str, count: int) -> np.ndarray:
    """``count`` values of ``dtype`` at byte ``offset`` of every row of ``table``."""
    size = np.dtype(dtype).itemsize * count
    return np.ascontiguousarray(table[:, offset:offset + size]).view(dtype)


def _text(data: bytes) -> str:
    """The text of a serialized std_msgs/String."""
    (size,) = struct.unpack_from("<I", data, len(ENCAPSULATION))
    start = len(ENCAPSULATION) + 4
    return data[start:start + size - 1].decode("utf-8")
