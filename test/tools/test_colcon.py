"""ros2 run compatibility: colcon builds the package and every executable starts from the
install space (lib/matter_transport/<exe>, where ``ros2 run`` looks)."""
import importlib.metadata
import os
import subprocess

import pytest

from test_support.colcon import install, install_env  # noqa: F401 (install: a fixture)
from test_support.processes import NodeProcess
from test_support.ros import wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


EXECUTABLES = sorted(ep.name for ep in
                     importlib.metadata.distribution("matter_transport").entry_points
                     if ep.group == "console_scripts")
NODES = [name for name in EXECUTABLES if name.endswith("_node")]


def test_share_directory(install):
    share = install / "share" / "matter_transport"
    assert (share / "package.xml").is_file()
    for name in ("matter_transport.yaml", "robot.yaml", "motors.yaml"):
        assert (share / "config" / name).is_file()
    assert sorted(p.name for p in (share / "launch").glob("*.launch.py")) == [
        "matter_transport_robot.launch.py", "matter_transport_sim.launch.py"]


def test_every_executable_is_installed(install):
    assert {"gait_node", "sim_bridge_node", "can_driver_node", "recorder_node",
            "matter-transport"} <= set(EXECUTABLES)
    for name in EXECUTABLES:
        assert os.access(install / "lib" / "matter_transport" / name, os.X_OK), name


def test_cli_starts_from_the_install_space(install):
    result = subprocess.run([str(install / "lib" / "matter_transport" / "matter-transport"),
                             "--help"], env={**os.environ, **install_env(install)},
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "bringup" in result.stdout, result.stderr


@pytest.mark.parametrize("name", NODES)
def test_node_starts_from_the_install_space(install, ros_node, tmp_path, name):
    # a namespace of its own: a node of the same name that an earlier test composed may
    # linger in the graph until its DDS lease runs out
    namespace = f"/colcon_{os.getpid()}"
    process = NodeProcess(str(install / "lib" / "matter_transport" / name), "--ros-args",
                          "-r", f"__ns:={namespace}", env=install_env(install), cwd=tmp_path)
    try:
        wait_until(lambda: (name, namespace) in ros_node.node.get_node_names_and_namespaces()
                   or process.process.poll() is not None, 60, f"{name} in the ROS graph")
        assert process.process.poll() is None, process.output()
    finally:
        code = process.stop()
    assert code == 0, process.output()

