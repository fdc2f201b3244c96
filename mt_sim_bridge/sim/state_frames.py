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
from typing import NamedTuple, Sequence

import numpy as np

from mt_robot.contract.description import RobotDescription
from mt_robot.ros.wire import ClockFrame, JointStateFrames, OdometryFrame
from mt_sim_bridge.sim.config import SimConfig
from mt_sim_bridge.sim.terrain import Terrain
from mt_sim_bridge.sim.world import BaseState, ContactSample, JointSample, World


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

    def clock_message(self, time_ns: int) -> bytes:
        """The ``/clock`` message for sim time ``time_ns``."""
        return self.clock.pack(time_ns)

    def state_messages(self, world: World, stamp_ns: int) -> tuple[bytes, bytes, bytes]:
        """``joint_states``, ``contacts/measured`` and ``odom`` of ``world`` now, stamped
        ``stamp_ns``: measured joints (actuated, then the passive knees), foot contacts
        and forces, and the pose of
        ``base_link`` in ``odom`` (the world frame, where the robot starts) with its twist
        in ``base_link``."""
        joints, knees, contacts, base = self.sample(world)
        joint_states = self.joints.pack(
            stamp_ns, np.concatenate((joints.position, knees.position)),
            np.concatenate((joints.velocity, knees.velocity)),
            np.concatenate((joints.effort, knees.effort)))
        measured = self.contacts.pack(stamp_ns, contacts.in_contact, contacts.normal_force)
        orientation = base.orientation.tolist()
        odom = self.odom.pack(stamp_ns, base.position.tolist(), orientation,
                              in_body_frame(orientation, base.linear_velocity.tolist()),
                              in_body_frame(orientation, base.angular_velocity.tolist()))
        return joint_states, measured, odom

    @staticmethod
    def sample(world: World) -> StateSample:
        """What the state messages of ``world`` now hold."""
        return StateSample(world.joint_sample(), world.knee_sample(), world.contact_sample(),
                           world.base_state())

    def pack_samples(self, stamps_ns: Sequence[int], samples: Sequence[StateSample]
                     ) -> tuple[list[bytes], list[bytes], list[bytes]]:
        """The :meth:`state_messages` of each of ``samples`` stamped with ``stamps_ns``
        (the same bytes), laid out at once: ``joint_states``, ``contacts/measured`` and
        ``odom`` messages."""
        def table(part: int, field: str) -> np.ndarray:
            return np.array([getattr(sample[part], field) for sample in samples])

        joint_states = self.joints.pack_rows(stamps_ns, *(
            np.hstack((table(0, field), table(1, field)))
            for field in ("position", "velocity", "effort")))
        measured = self.contacts.pack_rows(stamps_ns, table(2, "in_contact"),
                                           table(2, "normal_force"))
        orientation = table(3, "orientation").T
        odom = self.odom.pack_rows(
            stamps_ns, table(3, "position"), orientation.T,
            np.transpose(in_body_frame(orientation, table(3, "linear_velocity").T)),
            np.transpose(in_body_frame(orientation, table(3, "angular_velocity").T)))
        return joint_states, measured, odom


class StateSample(NamedTuple):
    """The world's measurements the state messages hold."""

    joints: JointSample
    knees: JointSample
    contacts: ContactSample
    base: BaseState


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
