"""The bridge's published state as serialized messages (pure: no rclpy).

One place turns a simulated world into the bytes the bridge publishes (``/clock``,
``joint_states``, ``contacts/measured``, ``odom``, ``sim_settings``): ``sim_bridge_node``
publishes them, and an in-process experiment trial (:mod:`mt_sim_bridge.experiment.trial`)
writes the same bytes into its bag. Messages are laid out once and filled per sample
(:mod:`mt_robot.ros.wire`): rclpy's conversion of a message costs as much as a light robot's
physics step.
"""
from __future__ import annotations

import json
from itertools import chain
from typing import Sequence

import numpy as np

from mt_robot.contract.description import RobotDescription
from mt_robot.ros.wire import ClockFrame, JointStateFrames, OdometryFrame
from mt_sim_bridge.sim.config import SimConfig
from mt_sim_bridge.sim.terrain import Terrain
from mt_sim_bridge.sim.world import StateReading, World


class StateFrames:
    """Serialized state messages of a world of ``robot``."""

    def __init__(self, robot: RobotDescription):
        self.clock = ClockFrame()
        # the actuated joints in description order, then the passive knees in leg order,
        # so robot_state_publisher can show the whole robot
        self.joints = JointStateFrames(robot.joint_names + robot.knee_joint_names,
                                       ("position", "velocity", "effort"))
        self.contacts = JointStateFrames(robot.leg_names, ("position", "effort"))
        self.odom = OdometryFrame("odom", "base_link")
        # where each field of a StateReading ends in a row of pack_readings' values, but the
        # last: joints (position, velocity, effort), legs (contact, force), base_link (3, 4,
        # 3 and 3 values)
        joints, legs = len(self.joints.names), len(self.contacts.names)
        self._field_ends = np.cumsum((joints, joints, joints, legs, legs, 3, 4, 3))

    def clock_message(self, time_ns: int) -> bytes:
        """The ``/clock`` message for sim time ``time_ns``."""
        return self.clock.pack(time_ns)

    def state_messages(self, world: World, stamp_ns: int) -> tuple[bytes, bytes, bytes]:
        """``joint_states``, ``contacts/measured`` and ``odom`` of ``world`` now, stamped
        ``stamp_ns``: measured joints (actuated, then the passive knees), foot contacts
        and forces, and the pose of ``base_link`` in ``odom`` (the world frame, where the
        robot starts) with its twist in ``base_link``."""
        reading = world.state_reading()
        joint_states = self.joints.pack(stamp_ns, reading.position, reading.velocity,
                                        reading.effort)
        measured = self.contacts.pack(stamp_ns, reading.in_contact, reading.normal_force)
        orientation = reading.base_orientation
        odom = self.odom.pack(stamp_ns, reading.base_position, orientation,
                              in_body_frame(orientation, reading.base_linear),
                              in_body_frame(orientation, reading.base_angular))
        return joint_states, measured, odom

    def pack_readings(self, stamps_ns: Sequence[int], values: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The :meth:`state_messages` of readings (``World.state_reading``) stamped with
        ``stamps_ns``, the same bytes, laid out at once from ``values``: a row per reading
        of its fields' values in :class:`~mt_sim_bridge.sim.world.StateReading` order
        (:func:`reading_values`). Returns tables of ``joint_states``,
        ``contacts/measured`` and ``odom`` messages, a row each
        (:meth:`mt_robot.ros.wire.JointStateFrames.pack_rows`)."""
        columns = np.split(values, self._field_ends, axis=1)
        position, velocity, effort, in_contact, normal_force = columns[:5]
        joint_states = self.joints.pack_rows(stamps_ns, position, velocity, effort)
        measured = self.contacts.pack_rows(stamps_ns, in_contact, normal_force)
        base_position, orientation, linear, angular = columns[5:]
        quaternion = orientation.T   # in_body_frame takes components, each over the rows
        odom = self.odom.pack_rows(stamps_ns, base_position, orientation,
                                   np.transpose(in_body_frame(quaternion, linear.T)),
                                   np.transpose(in_body_frame(quaternion, angular.T)))
        return joint_states, measured, odom


def reading_values(reading: StateReading) -> list:
    """The values of ``reading``'s fields in order, a row of
    :meth:`StateFrames.pack_readings` (the contact flags count as 1.0 and 0.0)."""
    return list(chain.from_iterable(reading))


def settings_document(config: SimConfig, terrain: Terrain, robot: RobotDescription) -> str:
    """The JSON text of ``sim_settings``: everything that determines a run, with the
    robot's names."""
    settings = config.settings(terrain)
    settings.update(n_modules=robot.n_modules, joint_names=robot.joint_names,
                    leg_names=robot.leg_names, body_length=robot.body_length)
    return json.dumps(settings)


def in_body_frame(quaternion, vector) -> tuple:
    """World-frame ``vector`` in the frame of orientation ``quaternion`` (x, y, z, w, unit):
    the transposed rotation matrix times the vector. For one sample plain floats (numpy's
    per-call cost is larger than the arithmetic); for many, rows of arrays (quaternion 4 x
    k, vector 3 x k), element by element the same operations, so the same values."""
    x, y, z, w = quaternion
    a, b, c = vector
    return ((1 - 2 * (y * y + z * z)) * a + 2 * (x * y + z * w) * b + 2 * (x * z - y * w) * c,
            2 * (x * y - z * w) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + x * w) * c,
            2 * (x * z + y * w) * a + 2 * (y * z - x * w) * b + (1 - 2 * (x * x + y * y)) * c)
