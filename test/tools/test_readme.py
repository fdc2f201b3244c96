"""README.md documents every parameter of every node, every executable and every command."""
import importlib.metadata
import re
from pathlib import Path

import pytest

from mt_robot.tools.cli import COMMANDS
from mt_robot.contract.description import load_robot

README = (Path(__file__).resolve().parents[2] / "README.md").read_text()


def node_parameters():
    from mt_gait.gait_node import PARAMETERS as gait
    from mt_robot.bag.recorder_node import PARAMETERS as recorder
    from mt_robot.can.driver_node import ROBOT_PARAMETERS, driver_parameters
    from mt_sim_bridge.standins.bridge_node import PARAMETERS as bridge
    driver = (*ROBOT_PARAMETERS, *driver_parameters(load_robot(6)))
    return {"gait_node": gait, "sim_bridge_node": bridge, "can_driver_node": driver,
            "recorder_node": recorder}


@pytest.mark.parametrize("node", ["gait_node", "sim_bridge_node", "can_driver_node",
                                  "recorder_node"])
def test_every_parameter_is_documented(node):
    for spec in node_parameters()[node]:
        name = re.sub(r"^buses\.[^.]+\.", "buses.<bus>.", spec.name)
        assert f"`{name}`" in README, f"{node} parameter {spec.name} is not in README.md"


def test_every_executable_and_command_is_documented():
    for entry in importlib.metadata.distribution("matter_transport").entry_points:
        assert f"`{entry.name}`" in README or entry.name == "matter-transport"
    for command, entry in COMMANDS.items():
        names = [f"{command} {sub}" for sub in entry] if isinstance(entry, dict) else [command]
        for name in names:
            assert f"matter-transport {name.split()[0]}" in README, name
    for bench in COMMANDS["bench"]:
        assert f"`bench {bench}`" in README


@pytest.mark.parametrize("topic", ["joint_commands", "joint_states", "contacts/intended",
                                   "contacts/measured", "odom", "/clock", "robot_description",
                                   "gait_parameters", "sim_settings", "diagnostics"])
def test_every_topic_is_documented(topic):
    assert f"| `{topic}` |" in README
