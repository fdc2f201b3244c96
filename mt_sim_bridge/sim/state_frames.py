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

import numpy as np

from mt_robot.contract.description import RobotDescription
from mt_robot.ros.wire import ClockFrame, JointStateFrames, OdometryFrame
from mt_sim_bridge.sim.config import SimConfig
from mt_sim_bridge.sim.terrain import Terrain
from mt_sim_bridge.sim.world import World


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
        joints, knees = world.joint_sample(), world.knee_sample()
        joint_states = self.joints.pack(
            stamp_ns, np.concatenate((joints.position, knees.position)),
            np.concatenate((joints.velocity, knees.velocity)),
            np.concatenate((joints.effort, knees.effort)))
        contacts = world.contact_sample()
        measured = self.contacts.pack(stamp_ns, contacts.in_contact, contacts.normal_force)
        base = world.base_state()
        orientation = base.orientation.tolist()
        odom = self.odom.pack(stamp_ns, base.position.tolist(), orientation,
                              in_body_frame(orientation, base.linear_velocity.tolist()),
                              in_body_frame(orientation, base.angular_velocity.tolist()))
        return joint_states, measured, odom


def settings_document(config: SimConfig, terrain: Terrain, robot: RobotDescription) -> str:
    """The JSON text of ``sim_settings``: everything that determines a run, with the
    robot's names."""
    settings = config.settings(terrain)
    settings.update(n_modules=robot.n_modules, joint_names=robot.joint_names,
                    leg_names=robot.leg_names, body_length=robot.body_length)
    return json.dumps(settings)


def in_body_frame(quaternion: list[float], vector: list[float]) -> tuple[float, ...]:
    """World-frame ``vector`` in the frame of orientation ``quaternion`` (x, y, z, w, unit):
    the transposed rotation matrix times the vector (plain floats: numpy's per-call cost is
    larger than the arithmetic)."""
    x, y, z, w = quaternion
    a, b, c = vector
    return ((1 - 2 * (y * y + z * z)) * a + 2 * (x * y + z * w) * b + 2 * (x * z - y * w) * c,
            2 * (x * y - z * w) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + x * w) * c,
            2 * (x * z + y * w) * a + 2 * (y * z - x * w) * b + (1 - 2 * (x * x + y * y)) * c)
