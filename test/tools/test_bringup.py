"""matter-transport bringup: separate processes from one params file, signals, exit codes."""
import ast
import io
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from sensor_msgs.msg import JointState

from mt_robot.ros import stack
from mt_robot.tools import bringup as bringup_module
from mt_robot.tools import cli
from mt_robot.tools.bringup import (OVERRIDES_FILE, NodeLaunch, Supervisor, check_params_file,
                                    plan_launches, prepare_log_dir, trial_duration)
from mt_robot.contract.description import load_robot
from mt_robot.contract.paramfile import ConfigError
from mt_robot.contract.paths import config_file
from test_support.processes import BIN_DIR, NodeProcess
from test_support.ros import wait_until


def started_pids(output):
    return {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", output)}


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def nodes_logging_to(log_dir: Path) -> list[int]:
    """The running processes with ``ROS_LOG_DIR=log_dir``: the nodes bring-up started with
    that log folder, found without its output (which a test may have cut off)."""
    marker = f"ROS_LOG_DIR={log_dir}".encode()
    pids = []
    for environ in Path("/proc").glob("[0-9]*/environ"):
        try:
            if marker in environ.read_bytes().split(b"\0"):
                pids.append(int(environ.parent.name))
        except OSError:   # ended meanwhile
            continue
    return pids


def kill_leftovers(pids) -> None:
    """SIGKILL the nodes a failing bring-up left running: orphans would talk into the next
    test run that draws this domain id."""
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_bringup_runs_the_gait_and_stops_cleanly(ros_node, tmp_path, sig):
    """Ctrl-C, kill and a closed terminal (SIGHUP, which used to kill bring-up alone: the
    nodes, in sessions of their own, ran on) stop every node."""
    commands = ros_node.collect("joint_commands", JointState)
    bringup = NodeProcess("matter-transport", "bringup", "--n-modules", "3",
                          "--log-dir", str(tmp_path))
    wait_until(lambda: len(commands) > 10, 60, "joint_commands from the brought-up gait")
    assert list(commands[-1][1].name) == load_robot(3).joint_names
    pids = started_pids(bringup.output())
    assert set(pids) == {"gait_node"}
    try:
        assert bringup.stop(sig, timeout=30) == 0, bringup.output()
        assert not any(alive(pid) for pid in pids.values())
    finally:
        kill_leftovers(pids.values())
    assert f"logs in {tmp_path}" in bringup.output()
    assert "gait started" in (tmp_path / "gait_node.log").read_text()


@pytest.mark.ros
def test_a_failing_node_fails_the_bringup(tmp_path):
    params = yaml.safe_load(config_file("matter_transport.yaml").read_text())
    params["gait_node"]["ros__parameters"]["period"] = -1.0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(params))
    bringup = NodeProcess("matter-transport", "bringup", "--params", str(path),
                          "--log-dir", str(tmp_path / "logs"))
    assert bringup.wait(timeout=60) == 2
    output = bringup.output()
    assert "gait_node exited with code 2" in output
    assert f"gait_node failed with code 2; see {tmp_path}/logs/gait_node.log" in output
    assert "parameter period = -1.0 is not allowed" in output
    bringup.stop()


def test_launch_plan_for_a_recorded_simulated_trial(tmp_path):
    params = config_file("matter_transport.yaml")
    launches = plan_launches(params, sim=True, record=tmp_path / "bag", periods=20,
                             n_modules=8, namespace="robot1")
    assert [launch.name for launch in launches] == ["recorder_node", "sim_bridge_node",
                                                    "gait_node"]
    for launch in launches:
        args = launch.ros_args
        assert args[:3] == ["--ros-args", "--params-file", str(params)]
        assert "__ns:=/robot1" in args
        assert launch.overrides["use_sim_time"] is True
    # only the nodes that load the robot get n_modules (the recorder would refuse it)
    assert [launch.overrides.get("n_modules") for launch in launches] == [None, 8, 8]
    assert launches[0].overrides["output"] == str(tmp_path / "bag")
    assert launches[1].overrides["max_sim_time"] == trial_duration(params, 20)
    # the bridge holds sim time at 0 until the recorder has subscribed to every topic
    assert launches[1].overrides["wait_for_recorder"] == "recorder_node"
    plain = plan_launches(params, sim=True, record=None, periods=20, n_modules=8,
                          namespace="")
    assert "wait_for_recorder" not in plain[0].overrides
    assert trial_duration(params, 20) == pytest.approx(1.0 + 20 * 2.0)



def test_trial_duration_takes_what_the_file_leaves_out_from_the_node_table(tmp_path):
    """Without period or ramp_time in the params file, the trial lasts gait_node's declared
    defaults (mt_robot.ros.stack's node table), not values bring-up imports from mt_gait."""
    def drop_gait_timing(params):
        for key in ("period", "ramp_time"):
            params["gait_node"]["ros__parameters"].pop(key, None)
    path = Path(write_params(tmp_path, drop_gait_timing))
    defaults = {spec.name: spec.default for spec in stack.node_parameters("gait_node")}
    assert trial_duration(path, 3) == pytest.approx(defaults["ramp_time"]
                                                    + 3 * defaults["period"])
    path = Path(write_params(tmp_path, _section("gait_node", period=4, ramp_time=0.5)))
    assert trial_duration(path, 3) == pytest.approx(0.5 + 3 * 4.0)    # the file's own


def test_bringup_does_not_import_the_gait():
    """Bring-up reads the gait's settings through the node table, by module name: no import
    of mt_gait, wherever it stands (mt_gait lies above mt_robot in the layout)."""
    tree = ast.parse(Path(bringup_module.__file__).read_text())
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert sorted(name for name in imported if name.split(".")[0] == "mt_gait") == []


@pytest.mark.parametrize("value, allowed", [("fast", "a number from 0.2 to 20.0 s"),
                                            (-1.0, "a number from 0.2 to 20.0 s")])
def test_a_bad_period_in_the_file_is_refused_before_the_trial_is_timed(tmp_path, value,
                                                                       allowed):
    path = Path(write_params(tmp_path, _section("gait_node", period=value)))
    with pytest.raises(ConfigError) as info:
        trial_duration(path, 3)
    assert str(info.value) == f"{path}: gait_node.period = {value!r} is not allowed; " \
        f"expected {allowed}"

def test_bringup_settings_go_last_keyed_by_full_node_name(tmp_path):
    launches = plan_launches(config_file("matter_transport.yaml"), sim=True, record=None,
                             periods=3, n_modules=4, namespace="robot1")
    params = config_file("matter_transport.yaml")
    prepare_log_dir(tmp_path / "logs", launches, "robot1", params)
    path = tmp_path / "logs" / OVERRIDES_FILE
    document = yaml.safe_load(path.read_text())
    # the user's own gait_node section, then bringup's values (which win)
    own = yaml.safe_load(params.read_text())["gait_node"]["ros__parameters"]
    assert document["/robot1/gait_node"]["ros__parameters"] == {**own, "use_sim_time": True,
                                                                "n_modules": 4}
    assert document["/robot1/sim_bridge_node"]["ros__parameters"]["max_sim_time"] == 7.0
    assert document["/robot1/sim_bridge_node"]["ros__parameters"]["rugosity"] == 0.17
    for launch in launches:
        assert launch.ros_args[-2:] == ["--params-file", str(path)]


@pytest.mark.ros
def test_bringup_settings_win_over_the_users_node_section(tmp_path):
    """A max_sim_time in the user's sim_bridge_node section used to beat --periods' -p."""
    params = yaml.safe_load(config_file("matter_transport.yaml").read_text())
    params["sim_bridge_node"]["ros__parameters"]["max_sim_time"] = 1000.0
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(params))
    bringup = NodeProcess("matter-transport", "bringup", "--sim", "--params", str(path),
                          "--periods", "1", "--n-modules", "2", "--log-dir",
                          str(tmp_path / "logs"))
    assert bringup.wait(timeout=90) == 0, bringup.output()
    assert "sim_bridge_node exited with code 0" in bringup.output()
    bringup.stop()


def write_params(tmp_path, edit) -> str:
    params = yaml.safe_load(config_file("matter_transport.yaml").read_text())
    edit(params)
    path = tmp_path / "edited.yaml"
    path.write_text(yaml.safe_dump(params))
    return str(path)


def bringup_fails(capsys, *args: str) -> str:
    """Run bringup in this process where it must refuse ``args`` before starting any node;
    return its one line on stderr."""
    assert cli.main(["bringup", *args]) == 2
    captured = capsys.readouterr()
    assert "started" not in captured.out
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    return lines[0]


def _section(node, **values):
    return lambda params: params.setdefault(node, {"ros__parameters": {}})[
        "ros__parameters"].update(values)


@pytest.mark.parametrize("edit, message", [
    (_section("sim_bridge_node", rugosty=0.17),
     "parameter 'rugosty' (did you mean 'rugosity'?) is not a parameter of sim_bridge_node"),
    (_section("gait_node", perod=3.0), "'perod' (did you mean 'period'?)"),
    (_section("/**", n_module=3), "'n_module' (did you mean 'n_modules'?) is not a "
                                  "parameter of sim_bridge_node or gait_node"),
    (_section("/**", kp=3.0), "'kp' is not a parameter of sim_bridge_node or gait_node"),
    (_section("gait_nod", period=3.0), "section 'gait_nod' is for no node of the stack "
                                       "(recorder_node, sim_bridge_node, can_driver_node, "
                                       "gait_node); did you mean 'gait_node'?"),
])
def test_params_file_typos_are_refused_before_anything_starts(tmp_path, capsys, edit,
                                                              message):
    line = bringup_fails(capsys, "--sim", "--params", write_params(tmp_path, edit),
                         "--log-dir", str(tmp_path / "logs"))
    assert line.startswith("bringup: ") and message in line


def test_a_key_another_started_node_declares_is_fine_under_shared(tmp_path):
    path = write_params(tmp_path, _section("/**", rugosity=0.1))
    check_params_file(Path(path), ["sim_bridge_node", "gait_node"])
    with pytest.raises(ConfigError, match="'rugosity' is not a parameter of gait_node"):
        check_params_file(Path(path), ["gait_node"])


@pytest.mark.parametrize("args, message", [
    (["--sim", "--periods", "1000000000"], "bringup: --periods = 1000000000 is not allowed; "
     "expected an integer from 1 to 499999 (1000000000 periods of 2.0 s after a 1.0 s ramp "
     "make 2e+09 s of sim time; the longest trial is 1e+06 s)"),
    (["--namespace", "bad name!"], "bringup: --namespace = 'bad name!' is not allowed; "
     "expected a ROS namespace ("),
    (["--log-dir", "/proc/x"], "bringup: --log-dir = '/proc/x' is not allowed; expected a "
     "folder that can be created ("),
])
def test_bad_settings_give_one_line_and_exit_2(capsys, args, message):
    assert bringup_fails(capsys, *args).startswith(message)


class _NoStart:
    """Stands in for :class:`Supervisor` where bring-up must refuse before starting a node."""

    def __init__(self, launches, *_args, **_kwargs):
        self.launches = launches

    def run(self):
        raise AssertionError(f"bring-up started {[launch.name for launch in self.launches]}")


@pytest.mark.parametrize("existing", ["folder", "file"])
def test_an_existing_record_path_is_refused_before_any_node_starts(tmp_path, capsys,
                                                                  monkeypatch, existing):
    """`bringup --sim --record EXISTING` used to start the bridge and gait_node, then the
    recorder refused the path (exit 2); now bring-up refuses it first, as it does --log-dir,
    in the recorder's words."""
    monkeypatch.setattr(bringup_module, "Supervisor", _NoStart)
    bag = tmp_path / "bag"
    bag.mkdir() if existing == "folder" else bag.write_text("")
    assert bringup_fails(capsys, "--sim", "--record", str(bag), "--log-dir",
                         str(tmp_path / "logs")) == (
        f"bringup: --record = '{bag}' is not allowed; expected a bag folder that does not "
        f"exist yet")
    assert not (tmp_path / "logs").exists()


PERIODS_ALLOWED = ("an integer >= 1 (at most as many as fit, after gait_node's ramp_time, in "
                   "the bridge's longest trial: max_sim_time 1e+06 s)")


def test_periods_the_parser_refuses_are_told_the_upper_limit(capsys):
    """`--periods 1e9` was told "expected an integer >= 1", though no more than 499999 periods
    (with the stack's params file) fit in the bridge's longest trial."""
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["bringup", "--sim", "--periods", "1e9"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"matter-transport bringup: error: argument --periods: '1e9' is not allowed; "
        f"expected {PERIODS_ALLOWED}")
    with pytest.raises(SystemExit):
        cli.main(["bringup", "--help"])
    assert f"gait periods of sim time: {PERIODS_ALLOWED}" in " ".join(
        capsys.readouterr().out.split())   # argparse wraps the lines


def test_too_many_modules_are_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["bringup", "--n-modules", "17"])
    assert exit_info.value.code == 2
    assert "argument --n-modules: '17' is not allowed; expected an integer from 1 to 16" in \
        capsys.readouterr().err


@pytest.mark.ros
def test_an_unwritable_bag_folder_stops_the_recorder_with_its_line(tmp_path):
    bringup = NodeProcess("matter-transport", "bringup", "--record", "/proc/x/bag",
                          "--log-dir", str(tmp_path))
    assert bringup.wait(timeout=60) == 2
    output = bringup.output()
    assert "recorder_node: parameter output = '/proc/x/bag' is not allowed; expected a " \
           "folder where the bag can be created" in output and "Traceback" not in output
    bringup.stop()


@pytest.mark.ros
def test_a_closed_stdout_neither_ends_the_trial_nor_orphans_its_nodes(tmp_path):
    """``bringup --sim ... | head -1``: bring-up's stdout breaks after its first line. It
    used to exit 1 at its next line and leave the nodes running; now it stops echoing (says
    so on stderr) and supervises the trial to its end, its nodes stopped and fully logged."""
    logs = tmp_path / "logs"
    read_end, write_end = os.pipe()
    with open(tmp_path / "stderr", "wb") as stderr:
        bringup = subprocess.Popen(
            [str(BIN_DIR / "matter-transport"), "bringup", "--sim", "--periods", "1",
             "--n-modules", "2", "--log-dir", str(logs)], stdout=write_end, stderr=stderr)
    os.close(write_end)
    try:
        with open(read_end, "rb") as head:   # head -1
            assert head.readline() == f"bringup: logs in {logs}\n".encode()
        assert bringup.wait(timeout=90) == 0, (tmp_path / "stderr").read_text()
        assert nodes_logging_to(logs) == []
    finally:
        bringup.kill()
        bringup.wait()
        kill_leftovers(nodes_logging_to(logs))
    err = (tmp_path / "stderr").read_text()
    assert f"bringup: stopped echoing node output (BrokenPipeError(32, 'Broken pipe')); the " \
           f"logs in {logs} have it all" in err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert "gait started" in (logs / "gait_node.log").read_text()
    assert "trial completed" in (logs / "sim_bridge_node.log").read_text()


class _EchoFails(io.StringIO):
    """A stdout that takes bring-up's own lines but fails on each echoed node line."""

    def __init__(self, error: Exception):
        super().__init__()
        self.error = error
        self.echoes = 0

    def write(self, text):
        if text.startswith("["):
            self.echoes += 1
            raise self.error
        return super().write(text)


@pytest.mark.ros
@pytest.mark.parametrize("error", [
    BrokenPipeError(32, "Broken pipe"),
    UnicodeEncodeError("ascii", "\ufffd", 0, 1, "ordinal not in range(128)")],
    ids=["broken pipe", "unencodable"])
def test_a_failing_echo_turns_the_echo_off_and_the_log_stays_whole(tmp_path, monkeypatch,
                                                                   error):
    """A failing echo of a node's line used to end the thread that writes the node's log:
    the log stopped there and a node with more to say than its stdout pipe holds blocked.
    Now the first failure turns the echo off and the log gets every line."""
    lines = 20000   # about 200 kB: more than a pipe holds (64 kB)
    script = f"for i in range({lines}): print('line', i)"
    monkeypatch.setattr(bringup_module, "node_command",
                        lambda name: [sys.executable, "-c", script])
    stdout, stderr = _EchoFails(error), io.StringIO()
    monkeypatch.setattr(sys, "stdout", stdout)
    monkeypatch.setattr(sys, "stderr", stderr)
    supervisor = Supervisor([NodeLaunch("talker")], tmp_path)
    # a blocked node would never end: stop the run as Ctrl-C would
    watchdog = threading.Timer(10, supervisor._stop_requested.set)
    watchdog.start()
    try:
        assert supervisor.run() == 0
    finally:
        watchdog.cancel()
    assert "bringup: talker exited with code 0" in stdout.getvalue()
    log = tmp_path / "talker.log"
    wait_until(lambda: log.read_text().count("\n") == lines, 10, "every line in the log")
    assert stdout.echoes == 1
    assert stderr.getvalue() == f"bringup: stopped echoing node output ({error!r}); the logs " \
                                f"in {tmp_path} have it all\n"


class _SlowTerminal(io.StringIO):
    """A stdout that takes a millisecond for each echoed node line (a terminal over ssh)."""

    def write(self, text):
        if text.startswith("["):
            time.sleep(0.001)
        return super().write(text)


@pytest.mark.ros
def test_the_last_lines_of_a_node_reach_its_log_before_bringup_ends(tmp_path, monkeypatch):
    """A node's last lines, still in its pipe when it ended (a traceback, its shutdown
    summary), were lost: bring-up returned while its log writer, behind a slow terminal,
    was still at the first of them. Now it waits for every log to reach the node's end."""
    lines = 1000   # about 10 kB: all in the pipe when the node ends, a second to echo
    script = f"for i in range({lines}): print('line', i)"
    monkeypatch.setattr(bringup_module, "node_command",
                        lambda name: [sys.executable, "-c", script])
    stdout = _SlowTerminal()
    monkeypatch.setattr(sys, "stdout", stdout)
    assert Supervisor([NodeLaunch("talker")], tmp_path).run() == 0
    assert (tmp_path / "talker.log").read_text().count("\n") == lines   # no waiting here
    echoed = stdout.getvalue()
    assert echoed.index(f"[talker] line {lines - 1}\n") < echoed.index("talker exited")


@pytest.mark.ros
def test_a_grandchild_holding_a_nodes_output_open_does_not_hold_bringup(tmp_path,
                                                                        monkeypatch):
    """Waiting for a log to end is bounded: a node's grandchild keeps its stdout open."""
    grandchild = "import subprocess, sys; subprocess.Popen([sys.executable, '-c', " \
                 "'import time; time.sleep(60)'])"
    monkeypatch.setattr(bringup_module, "node_command",
                        lambda name: [sys.executable, "-c", grandchild])
    monkeypatch.setattr(bringup_module, "LOG_TIMEOUT", 0.5)
    supervisor = Supervisor([NodeLaunch("spawner")], tmp_path)
    start = time.monotonic()
    try:
        assert supervisor.run() == 0
        assert time.monotonic() - start < 10
    finally:   # the grandchild is in the node's process group (its session)
        os.killpg(supervisor.processes[0][1].pid, signal.SIGKILL)


@pytest.mark.ros
@pytest.mark.parametrize("command, reason", [
    (None, "matter_transport has no executable 'broken'"),
    (["/nonexistent/broken"], "[Errno 2] No such file or directory: '/nonexistent/broken'")],
    ids=["no executable", "Popen raises"])
def test_a_node_that_cannot_be_started_stops_the_ones_before_it(tmp_path, monkeypatch,
                                                                command, reason):
    """node_command or Popen raising for a later node used to end bring-up with a traceback,
    the earlier nodes left running; now they are stopped and one line says why."""
    sleeper = [sys.executable, "-c", "import time; time.sleep(60)"]
    real = bringup_module.node_command
    monkeypatch.setattr(bringup_module, "node_command",
                        lambda name: sleeper if name == "sleeper" else command or real(name))
    stderr = io.StringIO()
    monkeypatch.setattr(sys, "stderr", stderr)
    supervisor = Supervisor([NodeLaunch("sleeper"), NodeLaunch("broken")], tmp_path)
    try:
        assert supervisor.run() == 1
        [(name, process)] = supervisor.processes
        assert name == "sleeper" and process.poll() is not None
    finally:
        kill_leftovers(process.pid for _, process in supervisor.processes)
    assert stderr.getvalue() == f"bringup: could not start broken ({reason}); stopped sleeper\n"


def stop_recorder(name: str, record: Path) -> list[str]:
    """A node that says ``ready`` once its SIGINT handler is set, and on SIGINT appends its
    name to ``record`` and ends cleanly."""
    script = ("import signal, sys, time\n"
              f"def stop(*_): open({str(record)!r}, 'a').write({name!r} + ' '); sys.exit(0)\n"
              "signal.signal(signal.SIGINT, stop)\nprint('ready')\ntime.sleep(60)")
    return [sys.executable, "-c", script]


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_while_the_nodes_start_starts_no_further_node(tmp_path, monkeypatch, sig):
    """Ctrl-C (kill, a closed terminal) while the third node was being started used to
    start it (and any after it) before stopping them all; now no node starts after a stop
    request, and those started are stopped, last started first."""
    stops = tmp_path / "stops"

    def ready(name: str) -> bool:
        log = tmp_path / f"{name}.log"
        return log.exists() and "ready" in log.read_text()

    def command(name: str) -> list[str]:
        if name == "third":   # the stop arrives while it is being started
            for started in ("first", "second"):
                wait_until(lambda: ready(started), 10, f"{started} ready")
            signal.raise_signal(sig)
        return stop_recorder(name, stops)
    monkeypatch.setattr(bringup_module, "node_command", command)
    supervisor = Supervisor([NodeLaunch(name) for name in ("first", "second", "third")],
                            tmp_path)
    try:
        assert supervisor.run() == 0
    finally:
        kill_leftovers(process.pid for _, process in supervisor.processes)
    assert [name for name, _ in supervisor.processes] == ["first", "second"]
    assert stops.read_text().split() == ["second", "first"]


class _Ended:
    def __init__(self, code):
        self.returncode = code


def test_nodes_stopped_by_bringup_are_not_failures(tmp_path, capsys):
    """gait_node refused its configuration (2); the bridge, stopped by our SIGINT before it
    had set up its handler, ended with -2: only the gait_node failed."""
    supervisor = Supervisor([], tmp_path)
    supervisor.processes = [("sim_bridge_node", _Ended(-2)), ("gait_node", _Ended(2))]
    assert supervisor._report(("gait_node", 2), {"gait_node": 2, "sim_bridge_node": -2}) == 2
    err = capsys.readouterr().err
    assert "gait_node failed with code 2" in err and "sim_bridge_node" not in err
    assert supervisor._report(("gait_node", 1), {"gait_node": 1, "sim_bridge_node": -9}) == 1


def test_hardware_plan_starts_the_driver_before_the_gait():
    launches = plan_launches(config_file("matter_transport.yaml"), sim=False, can=True,
                             record=None, periods=None, n_modules=None, namespace="")
    assert [launch.name for launch in launches] == ["can_driver_node", "gait_node"]
    assert launches[0].overrides == {"autostart": True}
    assert launches[1].overrides == {}
    with pytest.raises(ConfigError, match="--sim and --can exclude each other"):
        plan_launches(config_file("matter_transport.yaml"), sim=True, can=True, record=None,
                      periods=None, n_modules=None, namespace="")


def test_periods_need_the_simulator():
    with pytest.raises(ConfigError, match="--periods needs --sim"):
        plan_launches(config_file("matter_transport.yaml"), sim=False, record=None,
                      periods=5, n_modules=None, namespace="")


@pytest.mark.ros
def test_bad_cli_values_are_rejected():
    process = NodeProcess("matter-transport", "bringup", "--periods", "0")
    assert process.wait(timeout=30) == 2
    assert "argument --periods: '0' is not allowed; expected an integer >= 1" in \
        process.output()
    process.stop()


@pytest.mark.parametrize("started", [["sim_bridge_node", "gait_node"],
                                     ["can_driver_node", "gait_node"],
                                     ["recorder_node", "sim_bridge_node", "gait_node"]])
def test_the_stacks_own_params_file_passes_the_check(started):
    check_params_file(config_file("matter_transport.yaml"), started)


ROBOTS = {"r1": 3, "r2": 4}   # namespace -> N: the other robot's commands would not fit


# every node's own topics, outside any namespace
GLOBAL_TOPICS = {"/clock", "/rosout", "/parameter_events"}


def robot_topics(node, name: str, namespace: str) -> dict[str, set[str]]:
    """The topics node ``namespace/name`` publishes and subscribes to, once it has any
    of its own (waits for discovery)."""
    from rclpy._rclpy_pybind11 import NodeNameNonExistentError
    def topics() -> dict[str, set[str]]:
        return {"publishes": {t for t, _ in node.get_publisher_names_and_types_by_node(
                    name, namespace)} - GLOBAL_TOPICS,
                "subscribes": {t for t, _ in node.get_subscriber_names_and_types_by_node(
                    name, namespace)} - GLOBAL_TOPICS}

    def discovered() -> bool:
        try:
            return bool(topics()["publishes"])
        except NodeNameNonExistentError:   # not discovered yet
            return False
    wait_until(discovered, 30, f"the topics of {namespace}/{name}")
    return topics()


@pytest.fixture(scope="module")
def two_robots(tmp_path_factory):
    """``bringup --sim --namespace r1`` and ``--namespace r2`` at once, lock-step trials of
    four gait periods, watched by an observer; what it saw, each bringup's exit code and
    the nodes' logs."""
    import json
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String
    from test_support.ros import LATCHED, SpinningNode
    observer = SpinningNode("two_robots_observer")
    seen = {ns: {"odom": observer.collect(f"/{ns}/odom", Odometry, 1000),
                 "commands": observer.collect(f"/{ns}/joint_commands", JointState, 1000),
                 "settings": observer.collect(f"/{ns}/sim_settings", String, LATCHED),
                 "summary": observer.collect(f"/{ns}/trial_summary", String, LATCHED)}
            for ns in ROBOTS}
    logs = {ns: tmp_path_factory.mktemp(ns) for ns in ROBOTS}
    # realtime pacing: a 9 s trial lasts 9 s of wall time, long enough for the observer to
    # discover both robots (a lock-step trial can be over in one second)
    document = yaml.safe_load(config_file("matter_transport.yaml").read_text())
    document["sim_bridge_node"]["ros__parameters"]["pacing"] = "realtime"
    params = tmp_path_factory.mktemp("params") / "realtime.yaml"
    params.write_text(yaml.safe_dump(document))
    bringups = {ns: NodeProcess("matter-transport", "bringup", "--sim", "--namespace", ns,
                                "--params", str(params), "--n-modules", str(n),
                                "--periods", "4", "--quiet", "--log-dir", str(logs[ns]))
                for ns, n in ROBOTS.items()}
    try:
        wait_until(lambda: all(seen[ns]["odom"] for ns in ROBOTS), 60, "odom of both robots")
        graph = {(ns, node): robot_topics(observer.node, node, f"/{ns}")
                 for ns in ROBOTS for node in ("sim_bridge_node", "gait_node")}
        codes = {ns: bringup.wait(timeout=120) for ns, bringup in bringups.items()}
        wait_until(lambda: all(s["summary"] and json.loads(s["summary"][-1][1].data)["outcome"]
                               != "running" for s in seen.values()), 10, "both trial summaries")
    finally:
        outputs = {ns: bringup.output() for ns, bringup in bringups.items()}
        for bringup in bringups.values():
            bringup.stop()
        observer.close()
    return {"seen": seen, "graph": graph, "codes": codes, "outputs": outputs,
            "summaries": {ns: json.loads(s["summary"][-1][1].data) for ns, s in seen.items()},
            "settings": {ns: json.loads(s["settings"][-1][1].data) for ns, s in seen.items()},
            "gait_logs": {ns: (logs[ns] / "gait_node.log").read_text() for ns in ROBOTS}}


@pytest.mark.ros
def test_two_namespaced_robots_run_their_trials_without_cross_talk(two_robots):
    """Both lock-step trials end, every topic of a robot's nodes is under its namespace
    (but ``/clock``, ``/rosout``, ``/parameter_events``), each bridge took its own gait_node's commands only (the other
    robot's, of another N, would be rejected and counted) and each robot moved."""
    for ns, n in ROBOTS.items():
        assert two_robots["codes"][ns] == 0, two_robots["outputs"][ns]
        summary = two_robots["summaries"][ns]
        assert summary["outcome"] == "completed" and summary["rejected_commands"] == 0, summary
        commands = two_robots["seen"][ns]["commands"]
        assert commands and {len(m.name) for _, m in commands} == {4 * n - 2}
        # odom is relative to the start: its last pose is where the trial ended
        last = two_robots["seen"][ns]["odom"][-1][1].pose.pose.position
        assert last.x > 0.05 and last.x == pytest.approx(summary["distance"], abs=0.01)
    for (ns, node), topics in two_robots["graph"].items():
        every = topics["publishes"] | topics["subscribes"]
        assert all(topic.startswith(f"/{ns}/") for topic in every), (ns, node, topics)
    bridge, gait = (two_robots["graph"]["r2", node] for node in ("sim_bridge_node",
                                                                "gait_node"))
    assert {"/r2/joint_commands", "/r2/gait_parameters"} <= bridge["subscribes"]
    assert {"/r2/joint_states", "/r2/odom", "/r2/trial_summary"} <= bridge["publishes"]
    assert {"/r2/joint_commands", "/r2/gait_parameters"} <= gait["publishes"]


@pytest.mark.ros
def test_two_namespaced_robots_each_keep_their_own_clock(two_robots):
    """bringup remaps /clock to <namespace>/clock for a simulated robot's nodes: with both
    bridges on the one /clock each gait_node took the other's sim time for a restarted
    simulator and restarted its gait 88 to 125 times in a 9 s trial (0.14-0.37 m walked)."""
    for ns in ROBOTS:
        assert "clock jumped back" not in two_robots["gait_logs"][ns]
        # realtime pacing (the fixture) walked 0.57 to 0.8 m here; on one shared /clock 0.14-0.37
        assert two_robots["summaries"][ns]["distance"] > 0.45


@pytest.mark.ros
def test_the_params_file_applies_to_namespaced_robots(two_robots):
    """The file's `sim_bridge_node:` section (R_g = 0.17) reaches /r1/sim_bridge_node too:
    bringup carries it under the namespaced name (it ran R_g = 0 before)."""
    for ns in ROBOTS:
        assert two_robots["settings"][ns]["terrain"]["rugosity"] == 0.17
        assert two_robots["settings"][ns]["pacing"] == "realtime"
