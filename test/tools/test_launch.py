"""``ros2 launch`` of the package's launch files, for real: the colcon-built package, the
node processes the launch files start, and an independent rclpy observer in the test.
Skipped where the ros2 command line is not installed (it is not on PyPI)."""
import json
import os
import re
import subprocess

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from mt_robot.bag.info import bag_info
from test_support.colcon import ROS2, install, install_env, require_ros2  # noqa: F401
from test_support.processes import NodeProcess
from test_support.ros import LATCHED, wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


require_ros2()

PACKAGE = "matter_transport"
ROBOT = "matter_transport_robot.launch.py"
SIM = "matter_transport_sim.launch.py"


def launch(install, launch_file: str, *arguments: str, cwd=None) -> NodeProcess:
    """``ros2 launch matter_transport <launch_file> <arguments>`` as a child process, its
    output unbuffered: a launch killed after a stop timeout still shows which of its
    processes it was waiting for."""
    return NodeProcess(str(ROS2), "launch", PACKAGE, launch_file, *arguments,
                       env={**install_env(install), "PYTHONUNBUFFERED": "1"}, cwd=cwd)


def stamp(message: JointState) -> float:
    return message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec


def stamp_span(received: list) -> float:
    """Seconds of clock time the collected ``(time, JointState)`` messages cover."""
    return stamp(received[-1][1]) - stamp(received[0][1]) if received else 0.0


def moved(received: list) -> bool:
    """Whether any collected joint command differs from the first one."""
    first = received[0][1].position
    return any(list(message.position) != list(first) for _, message in received)


@pytest.mark.parametrize("launch_file", [ROBOT, SIM])
def test_every_launch_argument_has_a_description(install, launch_file):
    shown = subprocess.run([str(ROS2), "launch", PACKAGE, launch_file, "--show-args"],
                           env={**os.environ, **install_env(install)},
                           capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0, shown.stdout + shown.stderr
    arguments = re.findall(r"^    '(\w+)':\n        (.*)$", shown.stdout, re.MULTILINE)
    assert {"params_file", "record"} <= {name for name, _ in arguments}, shown.stdout
    undescribed = [name for name, text in arguments if text == "no description given"]
    assert not undescribed, shown.stdout


def test_robot_launch_waits_for_the_operator(install, ros_node):
    """The params file says ``autostart: true`` for the gait; on hardware the launch file
    must override it: the gait stands until ``~/start``, and the driver stays unconfigured
    (no bus is opened, so this runs without CAN hardware; configuring it then fails
    naming the bus)."""
    commands = ros_node.collect("joint_commands", JointState)
    parameters = ros_node.collect("gait_parameters", String, LATCHED)
    process = launch(install, ROBOT)
    try:
        wait_until(lambda: parameters or process.process.poll() is not None, 60,
                   "gait_parameters")
        assert process.process.poll() is None, process.output()
        ramp = json.loads(parameters[-1][1].data)["ramp_time"]
        wait_until(lambda: stamp_span(commands) > 2 * ramp, 60,
                   "two ramp times of joint_commands")
        assert not json.loads(parameters[-1][1].data)["running"], process.output()
        assert not moved(commands), "the gait moved before /gait_node/start"
        state = ros_node.call(GetState, "/can_driver_node/get_state", GetState.Request(),
                              idempotent=True)
        assert state.current_state.id == State.PRIMARY_STATE_UNCONFIGURED
        started = ros_node.call(Trigger, "/gait_node/start", Trigger.Request())
        assert started.success, started.message
        wait_until(lambda: moved(commands), 20, "the gait to move after /gait_node/start")
        configure = ChangeState.Request(transition=Transition(
            id=Transition.TRANSITION_CONFIGURE))
        assert not ros_node.call(ChangeState, "/can_driver_node/change_state",
                                 configure).success       # no CAN hardware here
        wait_until(lambda: "configure failed: bus can0: cannot open socketcan" in
                   process.output(), 20, "the driver naming the bus it cannot open")
    finally:
        code = process.stop()
    assert code == 0, process.output()


def test_sim_launch_runs_a_trial_and_records_it(install, tmp_path):
    """``max_sim_time`` reaches the bridge, which ends the trial and with it the launch;
    the gait starts by itself on sim time and walks; the recorder gets its bag folder.
    The trial takes about a second: the recorded bag is the observer here. The folder's
    name has a quote and a space, which broke the recorder's condition when it was a
    Python expression."""
    bag = tmp_path / "it's a bag"
    process = launch(install, SIM, "max_sim_time:=4.0", f"record:={bag}", cwd=tmp_path)
    try:
        code = process.wait(timeout=120)
    except subprocess.TimeoutExpired:
        code = None
    finally:
        process.stop()
    output = process.output()
    assert code == 0, output
    summary = re.search(r"trial completed: 4\.000 s sim, distance travelled ([-\d.]+) m along x",
                        output)
    assert summary and float(summary.group(1)) > 0.05, output
    counts = {topic.name: count for topic, count in bag_info(bag).topics}
    assert counts.get("/joint_commands", 0) > 0 and counts.get("/odom", 0) > 0, counts


def test_a_record_folder_the_recorder_refuses_ends_the_launch(install, tmp_path):
    """The recorder refuses a folder that exists; the launch ran the trial on unrecorded
    (and ended 0). Now the recorder's end ends the launch before the trial does."""
    existing = tmp_path / "exists"
    existing.mkdir()
    process = launch(install, SIM, "max_sim_time:=30.0", f"record:={existing}", cwd=tmp_path)
    try:
        process.wait(timeout=60)
    finally:
        process.stop()
    output = process.output()
    assert "expected a bag folder that does not exist yet" in output, output
    assert "trial completed" not in output, output
    assert list(existing.iterdir()) == []
