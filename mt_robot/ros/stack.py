"""The stack's nodes and the parameters each declares, for checks made before or beside a
node: ``bringup`` checks a params file against the nodes it starts, and a node checks a
``/**`` key it does not know against the others (:mod:`mt_robot.ros.node_support`).

Each node module is imported only when its parameters are asked for (the bridge's pulls in
pybullet).
"""
from __future__ import annotations

import importlib

from mt_robot.contract.description import RobotDescription, load_robot
from mt_robot.contract.parameters import ParamSpec
from mt_robot.ros.node_support import RCLPY_PARAMETERS

#: executable -> module that defines its parameters.
NODE_MODULES = {
    "recorder_node": "mt_robot.bag.recorder_node",
    "sim_bridge_node": "mt_sim_bridge.standins.bridge_node",
    "can_driver_node": "mt_robot.can.driver_node",
    "gait_node": "mt_gait.gait_node",
}
NODE_NAMES = tuple(NODE_MODULES)
#: N of the robot whose buses the driver's parameters name when no robot is given.
DEFAULT_MODULES = 6


def node_parameters(node: str, robot: RobotDescription | None = None
                    ) -> tuple[ParamSpec, ...]:
    """The parameters ``node`` declares; the CAN driver's depend on the robot's buses
    (default: the installed robot with its default N)."""
    module = importlib.import_module(NODE_MODULES[node])
    if node == "can_driver_node":
        robot = robot or load_robot(DEFAULT_MODULES)
        return (*module.ROBOT_PARAMETERS, *module.driver_parameters(robot))
    return module.PARAMETERS


def node_parameter_names(node: str, robot: RobotDescription | None = None) -> set[str]:
    """The names of :func:`node_parameters` and those rclpy declares on every node."""
    return {spec.name for spec in node_parameters(node, robot)} | set(RCLPY_PARAMETERS)
