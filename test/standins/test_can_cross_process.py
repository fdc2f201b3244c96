"""can_driver_node and actuator_emulator as separate processes on python-can
``udp_multicast``, inside a private network namespace (``unshare -n``: nothing leaves the
machine), observed by a third process over DDS; the emulated motors move either their own
servo inertias or the simulated robot. Skipped where ``unshare -n`` is not allowed."""
import json
import subprocess
import sys
import textwrap

import pytest

from mt_robot.contract.description import load_robot

pytestmark = pytest.mark.ros  # starts processes or DDS participants


SCENARIO = textwrap.dedent('''
    import json, os, signal, subprocess, sys, time
    for command in ("ip link set lo up", "ip link set lo multicast on",
                    "ip route add 224.0.0.0/4 dev lo"):
        subprocess.run(command.split(), check=True)
    params, plant, tolerance, python = (sys.argv[1], sys.argv[2], float(sys.argv[3]),
                                        sys.executable)
    emulator = subprocess.Popen([python, "-m", "mt_sim_bridge.standins.emulator_cli", "--params", params,
                                 "--plant", plant],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # The driver probes its actuators for probe_timeout after it starts: start it once the
    # emulator serves (the world plant takes seconds to build on a loaded machine).
    emulator_log = ""
    while "actuator_emulator: " not in emulator_log and emulator.poll() is None:
        emulator_log += emulator.stdout.readline()
    driver = subprocess.Popen([python, "-m", "mt_robot.can.driver_node", "--ros-args",
                               "--params-file", params],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    import rclpy
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node("cross_process_observer")
    states = []
    node.create_subscription(JointState, "joint_states", states.append, 10)
    publisher = node.create_publisher(JointState, "joint_commands", 10)
    from mt_robot.contract.description import load_robot
    names = load_robot(2).joint_names
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and not (
            states and all(abs(p - 0.2) < tolerance for p in states[-1].position)):
        publisher.publish(JointState(name=names, position=[0.2] * len(names)))
        rclpy.spin_once(node, timeout_sec=0.02)
    result = {"states": len(states),
              "positions": list(states[-1].position) if states else []}
    for name, process in (("driver", driver), ("emulator", emulator)):
        process.send_signal(signal.SIGINT)
        result[name] = {"code": process.wait(timeout=20), "log": process.stdout.read()}
    result["emulator"]["log"] = emulator_log + result["emulator"]["log"]
    print(json.dumps(result))
''')

PARAMS = textwrap.dedent('''
    /**:
      ros__parameters:
        n_modules: 2
        robot_config: ""
    can_driver_node:
      ros__parameters:
        autostart: true
        rate_hz: 100.0
        stale_cycles: 20
        probe_timeout: 2.0
        buses:
          can0: {interface: udp_multicast, channel: 239.74.163.2, options: "{port: 43113}"}
''')


def unshare_works() -> bool:
    try:
        return subprocess.run(["unshare", "-n", "true"], capture_output=True,
                              timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.skipif(not unshare_works(), reason="unshare -n is not allowed here")
@pytest.mark.parametrize("plant, tolerance, moving", [
    ("servo", 3e-3, "their own servo inertias"),
    # the robot's weight on its raised legs: a sag of load / kp
    ("world", 0.02, "the simulated robot")])
def test_driver_and_emulator_processes_on_udp_multicast(tmp_path, plant, tolerance, moving):
    (tmp_path / "params.yaml").write_text(PARAMS)
    (tmp_path / "scenario.py").write_text(SCENARIO)
    run = subprocess.run(["unshare", "-n", sys.executable, str(tmp_path / "scenario.py"),
                          str(tmp_path / "params.yaml"), plant, str(tolerance)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    joints = len(load_robot(2).joint_names)
    assert result["positions"] == pytest.approx([0.2] * joints, abs=tolerance), result
    assert f"configured: {joints} actuators answered on can0" in result["driver"]["log"]
    assert result["driver"]["code"] == 0 and result["emulator"]["code"] == 0
    assert f"actuator_emulator: {joints} actuators on can0, moving {moving}" \
        in result["emulator"]["log"]
