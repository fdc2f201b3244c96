"""mt_robot.ros.node_support: unknown parameters refused, ROS-argument errors in one line,
choices, integers for doubles, the words of the descriptors, and run_node with a main loop
of its own beside the executor."""
from __future__ import annotations

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from mt_robot.contract.parameters import ParamSpec
from mt_robot.ros.node_support import StartupError, declare_parameters
from mt_robot.contract.paramfile import parse_ros_arguments
from test_support.processes import NodeProcess

pytestmark = pytest.mark.ros  # starts processes or DDS participants


TINY = (
    ParamSpec("pacing", "lockstep", "how the clock runs",
              choices=("fast", "realtime", "lockstep")),
    ParamSpec("period", 2.0, "a period", "s", 0.2, 20.0),
    ParamSpec("extent", [-1.0, 1.0], "a rectangle", "m"),
    ParamSpec("names", ["a"], "some names"),
)


@pytest.fixture
def tiny_node():
    """Make a node with ``TINY`` declared, given these overrides, in a private context."""
    context = Context()
    rclpy.init(context=context)
    nodes = []

    def make(**overrides) -> Node:
        node = Node("tiny", context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in overrides.items()])
        nodes.append(node)
        declare_parameters(node, TINY)
        return node

    yield make
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)


def test_descriptors_say_what_a_list_holds_and_which_choices(tiny_node):
    node = tiny_node()
    constraints = {name: node.describe_parameter(name).additional_constraints
                   for name in ("pacing", "extent", "names", "period")}
    assert constraints == {"pacing": "allowed: one of ['fast', 'realtime', 'lockstep']",
                           "extent": "allowed: a list of numbers",
                           "names": "allowed: a list of strings",
                           "period": "allowed: a number from 0.2 to 20.0 s"}


def test_a_descriptor_names_what_the_node_checks_beyond_the_range():
    """``ros2 param describe /gait_node body_amplitude`` promised 0 to 1.5 rad; the node
    takes no more than the yaw joints' limit (0.8 rad)."""
    from mt_gait.gait_node import PARAMETERS
    from mt_robot.ros.node_support import descriptor
    [body] = [spec for spec in PARAMETERS if spec.name == "body_amplitude"]
    assert descriptor(body).additional_constraints == (
        "allowed: a number from 0.0 to 1.5 rad; also at most the body yaw joints' limit "
        "(robot description)")
    assert descriptor(ParamSpec("x", 1.0, "d", "s", 0.0, 2.0)).additional_constraints == \
        "allowed: a number from 0.0 to 2.0 s"


def test_a_choice_outside_the_list_is_refused_at_start_up_and_live(tiny_node):
    with pytest.raises(StartupError, match=r"parameter pacing = 'fastest' is not allowed; "
                                           r"expected one of \['fast', 'realtime', 'lockstep'\]"):
        tiny_node(pacing="fastest")
    node = tiny_node(pacing="fast")
    assert node.get_parameter("pacing").value == "fast"
    result = node.set_parameters([Parameter("pacing", value="slow")])[0]
    assert not result.successful
    assert result.reason == "parameter pacing = 'slow' is not allowed; expected one of " \
                            "['fast', 'realtime', 'lockstep']"
    assert node.get_parameter("pacing").value == "fast"
    assert node.set_parameters([Parameter("pacing", value="realtime")])[0].successful


def test_an_integer_is_taken_for_a_double_parameter(tiny_node):
    node = tiny_node(period=3)
    assert node.get_parameter("period").value == 3.0
    assert node.get_parameter("period").type_ == Parameter.Type.DOUBLE
    # what `ros2 param set /tiny period 4` sends, through the parameter service's call
    result = node.set_parameters_atomically([Parameter("period", value=4)])
    assert result.successful, result.reason
    assert node.get_parameter("period").value == 4.0
    assert not node.set_parameters([Parameter("period", value=40)])[0].successful


def test_a_list_of_integers_is_taken_for_a_list_of_doubles_at_start_up(tiny_node):
    """As an integer for a double: ``-p extent:=[-2, 5]`` means those numbers; a list of
    strings still takes no numbers."""
    node = tiny_node(extent=[-2, 5])
    assert node.get_parameter("extent").value == [-2.0, 5.0]
    assert node.get_parameter("extent").type_ == Parameter.Type.DOUBLE_ARRAY
    with pytest.raises(StartupError, match=r"parameter names = \[1, 2\] is not allowed; "
                                           r"expected a list of strings"):
        tiny_node(names=[1, 2])


def test_a_list_of_integers_is_taken_for_a_list_of_doubles_live(tiny_node):
    """What ``ros2 param set /tiny extent '[-3, 4]'`` sends, an INTEGER_ARRAY, means those
    numbers; a list of strings still takes no numbers."""
    node = tiny_node()
    result = node.set_parameters_atomically([Parameter("extent", value=[-3, 4])])
    assert result.successful, result.reason
    assert list(node.get_parameter("extent").value) == [-3.0, 4.0]
    assert node.get_parameter("extent").type_ == Parameter.Type.DOUBLE_ARRAY
    assert not node.set_parameters([Parameter("names", value=[1, 2])])[0].successful
    assert node.get_parameter("names").value == ["a"]


def test_ros_arguments_name_params_files_and_rules(tmp_path):
    params = write_params(tmp_path, "/**:\n  ros__parameters: {s: 1}\n"
                                    "/robot1/gait_node:\n  ros__parameters: {g: {h: 1}}\n")
    arguments = parse_ros_arguments(["prog", "--ros-args", "--params-file", params, "-p",
                                     "x:=1", "-r", "__ns:=/n", "--param", "gait_node:y:=2",
                                     "--", "-p", "not_ros"])
    assert arguments.params_files == (params,)
    assert arguments.param_rules == ("x:=1", "gait_node:y:=2")
    assert arguments.own_parameter_names("gait_node", "/robot1") == {"g.h", "x", "y"}
    assert arguments.own_parameter_names("recorder_node") == {"x"}


def run_recorder(tmp_path, *ros_args: str) -> tuple[int, str]:
    """Start recorder_node (output in tmp_path) with ``ros_args``; (exit code, output) of a
    run that ends by itself, or (None, output) of one still running after 10 s."""
    recorder = NodeProcess("recorder_node", "--ros-args", "-p",
                           f"output:={tmp_path / 'bag'}", *ros_args)
    try:
        code = recorder.wait(timeout=10)
    except Exception:  # still running: it accepted its parameters
        code = None
    output = recorder.output()
    recorder.stop()
    return code, output


def write_params(tmp_path, text: str):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text, typo, close", [
    ("recorder_node:\n  ros__parameters:\n    flush_perod: 0.3\n", "flush_perod",
     "flush_period"),
    ("/**:\n  ros__parameters:\n    n_modulez: 3\n", "n_modulez", "n_modules"),
])
def test_a_params_file_typo_stops_the_node_with_one_line(tmp_path, text, typo, close):
    code, output = run_recorder(tmp_path, "--params-file", write_params(tmp_path, text))
    assert code == 2, output
    assert output.count("\n") == 1, output
    assert f"recorder_node: parameter '{typo}' (did you mean '{close}'?) is not a " \
           "parameter of recorder_node" in output
    assert not (tmp_path / "bag").exists()


def test_a_p_typo_stops_the_node(tmp_path):
    code, output = run_recorder(tmp_path, "-p", "include_hiden:=true")
    assert code == 2 and "'include_hiden' (did you mean 'include_hidden'?)" in output


def test_a_shared_key_another_node_declares_is_ignored(tmp_path):
    """``n_modules`` under /** is for the robot's nodes; the recorder, which does not load
    the robot, starts (and rclpy's own use_sim_time is a parameter of every node)."""
    params = write_params(tmp_path, "/**:\n  ros__parameters:\n    n_modules: 3\n"
                                    "    use_sim_time: false\n")
    code, output = run_recorder(tmp_path, "--params-file", params)
    assert code is None, output
    assert "recording to" in output


@pytest.mark.parametrize("args, message", [
    (["--params-file", "/nonexistent.yaml"],
     "recorder_node: --params-file /nonexistent.yaml: no such readable file"),
    (["-r", "__ns:=/bad name!"], "recorder_node: Couldn't parse remap rule: "
                                 "'-r __ns:=/bad name!'"),
])
def test_bad_ros_arguments_give_one_line_and_exit_2(tmp_path, args, message):
    code, output = run_recorder(tmp_path, *args)
    assert code == 2
    assert message in output and "Traceback" not in output
    assert " at /" not in output.splitlines()[-1]


@pytest.mark.parametrize("args, start", [
    (["-r", "__ns:=/bad name!"], "gait_node: Couldn't parse remap rule: '-r __ns:=/bad name!'."),
    (["-p", "a:=[1, 2.0]"], "gait_node: Couldn't parse parameter override rule: "
                            "'-p a:=[1, 2.0]'. Error: Sequence should be of same type."),
    # rclpy raises UnknownROSArgsError, not an RCLError: it ended in a traceback, exit 1
    (["--foo"], "gait_node: unknown ROS argument(s) ['--foo'] after --ros-args; rcl takes "
                "-r, -p, --params-file, --log-level, -e and their long forms"),
])
def test_a_bad_ros_argument_prints_the_nodes_one_line_alone(args, start):
    """rcl's argument parser logged its own WARN and ERROR lines first (logging is not yet
    configured then); now they are kept quiet and the node's one line is all."""
    process = NodeProcess("gait_node", "--ros-args", *args)
    code = process.wait(timeout=30)
    output = process.output()
    process.stop()
    assert code == 2 and len(output.splitlines()) == 1, output
    assert output.startswith(start) and " at /" not in output, output


@pytest.mark.parametrize("args", [["--params-file", "/nonexistent.yaml", "-p", "period:=-1"],
                                  ["--foo"], ["extra", "--ros-args", "-p", "period:=2.0"]])
def test_arguments_outside_ros_args_are_refused_in_one_line(args):
    """A params file or -p given without --ros-args: rcl ignores them, and the node ran its
    defaults until killed, saying nothing."""
    process = NodeProcess("gait_node", *args)
    code = process.wait(timeout=30)
    output = process.output()
    process.stop()
    others = " ".join(args[:args.index("--ros-args")] if "--ros-args" in args else args)
    assert code == 2 and output.splitlines() == [
        f"gait_node: {others}: not a ROS argument; the node takes only ROS arguments, after "
        "--ros-args (--params-file FILE, -p NAME:=VALUE, -r FROM:=TO, --log-level LEVEL)"], \
        output


@pytest.mark.parametrize("node, override, line", [
    ("gait_node", "use_sim_time:=maybe",
     "gait_node: use_sim_time = 'maybe' is not allowed; expected true or false"),
    ("can_driver_node", "start_type_description_service:=1",
     "can_driver_node: start_type_description_service = '1' is not allowed; expected true "
     "or false")])
def test_a_bad_value_for_a_parameter_rclpy_declares_is_one_line(node, override, line):
    """rclpy declares use_sim_time itself, in Node.__init__: a value of the wrong type ended
    every node in rclpy's traceback, exit 1."""
    process = NodeProcess(node, "--ros-args", "-p", override)
    code = process.wait(timeout=30)
    output = process.output()
    process.stop()
    assert code == 2 and output.splitlines() == [line], output


def test_rcls_logging_is_as_asked_once_the_arguments_are_good():
    """rcl's logger is quiet only while the arguments are checked: ``--log-level
    rcl:=debug`` still shows its lines."""
    process = NodeProcess("gait_node", "--ros-args", "--log-level", "rcl:=debug", "-p",
                          "perod:=1.0")
    code = process.wait(timeout=30)
    output = process.output()
    process.stop()
    assert code == 2 and "[DEBUG]" in output and "[rcl]: Node initialized" in output, output


def test_use_sim_time_cannot_change_while_a_node_runs():
    """rclpy lets use_sim_time change live: a running gait_node's stamps jumped from the
    sim clock to the wall clock, its phase with them, without a ramp. Refused, the old
    value kept; setting the value in force is no change and passes."""
    context = Context()
    rclpy.init(context=context)
    node = Node("tiny", context=context)
    try:
        declare_parameters(node, TINY)
        [result] = node.set_parameters([Parameter("use_sim_time", value=True)])
        assert not result.successful and result.reason == (
            "use_sim_time = True is not allowed while the node runs; it is fixed at start-up "
            "(-p use_sim_time:=...)")
        assert node.get_parameter("use_sim_time").value is False
        assert node.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_ros2_param_set_with_an_integer_over_the_parameter_service():
    """What ``ros2 param set /tiny period 3`` sends: an INTEGER value to the node's
    set_parameters service, served by an executor like any node's."""
    import threading

    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor

    from test_support.ros import wait_until

    context = Context()
    rclpy.init(context=context)
    node = Node("tiny", context=context)
    declare_parameters(node, TINY)
    client_node = Node("setter", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client_node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        client = client_node.create_client(SetParameters, "/tiny/set_parameters")
        assert client.wait_for_service(timeout_sec=20)
        request = SetParameters.Request(parameters=[
            ParameterMsg(name="period", value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER, integer_value=3)),
            ParameterMsg(name="pacing", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value="slow"))])
        future = client.call_async(request)
        wait_until(future.done, 20, "the set_parameters response")
        period, pacing = future.result().results
        assert period.successful, period.reason
        assert node.get_parameter("period").value == 3.0
        assert not pacing.successful and "expected one of ['fast', 'realtime', 'lockstep']" in \
            pacing.reason
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        client_node.destroy_node()
        rclpy.shutdown(context=context)
        spinner.join(timeout=2.0)


def test_the_bridge_takes_integers_for_its_terrain_extent_at_start_up_and_live(ros_node):
    """``-p "terrain_extent:=[-2, 5, -1, 1]"`` was refused with the contradictory "... is not
    allowed; expected a list of 4 numbers", and ``ros2 param set /sim_bridge_node
    terrain_extent '[-2, 12, -3, 3]'`` (an INTEGER_ARRAY to the parameter service) with
    rclpy's "Wrong parameter type"."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    def extent():
        response = ros_node.call(GetParameters, "/sim_bridge_node/get_parameters",
                                 GetParameters.Request(names=["terrain_extent"]),
                                 idempotent=True)
        return list(response.values[0].double_array_value)

    from test_support.ros import wait_until
    with NodeProcess("sim_bridge_node", "--ros-args", "-p",
                     "terrain_extent:=[-2, 5, -1, 1]") as bridge:
        wait_until(lambda: bridge.process.poll() is not None
                   or "sim_bridge_node" in ros_node.node.get_node_names(), 30, "the bridge")
        assert bridge.process.poll() is None, bridge.output()
        assert extent() == [-2.0, 5.0, -1.0, 1.0], bridge.output()
        request = SetParameters.Request(parameters=[ParameterMsg(
            name="terrain_extent", value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER_ARRAY,
                integer_array_value=[-2, 12, -3, 3]))])
        result, = ros_node.call(SetParameters, "/sim_bridge_node/set_parameters", request,
                                idempotent=True).results
        assert result.successful, result.reason
        assert extent() == [-2.0, 12.0, -3.0, 3.0]


@pytest.mark.parametrize("node, args, line", [
    ("gait_node", ["-p", "perod:=3.0"],
     "gait_node: parameter 'perod' (did you mean 'period'?) is not a parameter of gait_node"),
    ("gait_node", ["--params-file", "SECTION:gait_node:n_module: 3"],
     "gait_node: parameter 'n_module' (did you mean 'n_modules'?)"),
    ("sim_bridge_node", ["--params-file", "SECTION:sim_bridge_node:rugosty: 0.17"],
     "sim_bridge_node: parameter 'rugosty' (did you mean 'rugosity'?) is not a parameter "
     "of sim_bridge_node"),
    ("gait_node", ["--params-file", "/nonexistent.yaml"],
     "gait_node: --params-file /nonexistent.yaml: no such readable file"),
])
def test_the_stacks_nodes_refuse_typos(tmp_path, node, args, line):
    """The examples of issue 13 on the real nodes (``SECTION:node:key: value`` stands for a
    params file with that one key in that node's section)."""
    if args[1].startswith("SECTION:"):
        _, section, entry = args[1].split(":", 2)
        args = [args[0], write_params(tmp_path, f"{section}:\n  ros__parameters:\n    "
                                                f"{entry}\n")]
    process = NodeProcess(node, "--ros-args", *args)
    code = process.wait(timeout=60)
    output = process.output()
    process.stop()
    assert code == 2 and line in output and "Traceback" not in output, output


#: A node whose main thread runs a loop of its own beside the executor (as the bridge's
#: physics loop does): the loop ends when ~/done is called, the context shuts down, or
#: after the seconds given as its argument.
LOOPING_NODE = """
import sys, time
from rclpy.node import Node
from std_srvs.srv import Trigger
from mt_robot.ros.node_support import run_node

class Looping(Node):
    def __init__(self):
        super().__init__("looping")
        self.served = False
        self.create_service(Trigger, "~/done", self.on_done)

    def on_done(self, request, response):
        self.served = response.success = True
        return response

def loop(node):
    print("loop running", flush=True)
    deadline = time.monotonic() + float(sys.argv[1])
    while node.context.ok() and not node.served and time.monotonic() < deadline:
        time.sleep(0.01)
    print("served" if node.served else "not served", flush=True)

# its first argument is its own, not a ROS argument (which a node refuses)
sys.exit(run_node("looping", Looping, sys.argv[2:], main_loop=loop))
"""


def start_looping_node() -> NodeProcess:
    import sys

    from test_support.ros import wait_until
    process = NodeProcess(sys.executable, "-c", LOOPING_NODE, "60")
    wait_until(lambda: "loop running" in process.output(), 30, "the main loop")
    return process


def test_run_node_spins_the_executor_beside_a_main_loop(ros_node):
    """The service is served while the main thread runs the loop; the loop's end ends the
    node with exit code 0."""
    from std_srvs.srv import Trigger
    with start_looping_node() as process:
        assert ros_node.call(Trigger, "/looping/done", Trigger.Request()).success
        assert process.wait(timeout=20) == 0, process.output()
        assert process.output().splitlines()[-1] == "served", process.output()


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_main_loop_and_the_node_cleanly(signal_name):
    """Ctrl-C interrupts the loop (KeyboardInterrupt), SIGTERM shuts the context down so the
    loop ends: either way exit code 0 and no traceback, with the executor thread stopped."""
    import signal
    with start_looping_node() as process:
        assert process.stop(getattr(signal, signal_name), timeout=20) == 0, process.output()
        assert "Traceback" not in process.output(), process.output()


RACED_SHUTDOWN_NODE = """
import sys
import rclpy
from rclpy.node import Node
from mt_robot.ros.node_support import run_node

try_shutdown = rclpy.try_shutdown

def lost_race():
    # rclpy's signal handler thread shuts the context down between try_shutdown's ok()
    # and its shutdown, as it did in CI: the second rcl_shutdown raises
    context = rclpy.get_default_context()
    context._Context__context.shutdown()
    context._Context__context.shutdown()

rclpy.try_shutdown = lost_race
sys.exit(run_node("raced", lambda: Node("raced"), main_loop=lambda node: None))
"""


def test_a_shutdown_that_rclpys_signal_handler_won_is_a_clean_stop():
    """Ctrl-C: rclpy's signal handler may shut the context down between run_node's check
    and its own shutdown (a CI run got 'rcl_shutdown already called', a traceback and exit
    code 1); that is still exit code 0 and no traceback."""
    import sys
    process = NodeProcess(sys.executable, "-c", RACED_SHUTDOWN_NODE)
    assert process.wait(timeout=30) == 0, process.output()
    assert "Traceback" not in process.output(), process.output()


#: A node still being built when the signal comes: its constructor waits for the context
#: to shut down, then creates a publisher, which rcl refuses ("context is invalid").
SLOW_START_NODE = """
import sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
from mt_robot.ros.node_support import run_node

class SlowStart(Node):
    def __init__(self):
        super().__init__("slow_start")
        print("constructing", flush=True)
        while rclpy.ok():
            time.sleep(0.01)
        self.create_publisher(String, "late", 10)

sys.exit(run_node("slow_start", SlowStart))
"""


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_node_is_built_is_a_clean_stop(signal_name):
    """Ctrl-C or SIGTERM before the node's constructor has returned (a bridge building its
    world, stopped at once by a test that saw the node in the graph): exit code 0 and no
    traceback, not rcl's 'context is invalid' and exit code 1."""
    import signal
    import sys

    from test_support.ros import wait_until
    with NodeProcess(sys.executable, "-c", SLOW_START_NODE) as process:
        wait_until(lambda: "constructing" in process.output(), 30, "the constructor")
        assert process.stop(getattr(signal, signal_name), timeout=20) == 0, process.output()
        assert "Traceback" not in process.output(), process.output()


#: The KeyboardInterrupt of a Ctrl-C arriving while run_node handles the RCLError of the
#: shutdown that Ctrl-C started (rcl refused a call inside the node's constructor): made
#: exact by raising it from the handler's first call, rclpy.get_default_context.
INTERRUPTED_HANDLER_NODE = """
import sys
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
from mt_robot.ros.node_support import run_node

armed = False
default_context = rclpy.get_default_context

def interrupting():
    global armed
    if armed:
        armed = False
        raise KeyboardInterrupt
    return default_context()

class Interrupted(Node):
    def __init__(self):
        global armed
        super().__init__("interrupted")
        rclpy.shutdown()   # as rclpy's signal handler does at Ctrl-C
        armed = True
        self.create_publisher(String, "late", 10)   # RCLError: context is invalid

rclpy.get_default_context = interrupting
sys.exit(run_node("interrupted", Interrupted))
"""


def test_a_ctrl_c_arriving_while_run_node_handles_the_shutdown_is_a_clean_stop():
    """A SIGINT during an rcl call of the constructor: the call fails (context invalid) and
    the pending KeyboardInterrupt lands in run_node's handler of that failure (10 of 20
    tries with a real Ctrl-C): exit code 0 and no traceback."""
    import sys
    process = NodeProcess(sys.executable, "-c", INTERRUPTED_HANDLER_NODE)
    assert process.wait(timeout=30) == 0, process.output()
    assert "Traceback" not in process.output(), process.output()


class _FailingSpin:
    """An executor whose spin fails as rclpy's does when its context is shut down under it
    (the bridge's Ctrl-C: 'failed to initialize wait set: the given context is not valid')."""

    def __init__(self, context_ok: bool):
        self.context = type("Context", (), {"ok": lambda _self: context_ok})()

    def spin(self):
        from rclpy._rclpy_pybind11 import RCLError
        raise RCLError("failed to initialize wait set: the given context is not valid")


def test_the_background_spin_ends_quietly_when_a_shutdown_fails_it():
    from rclpy._rclpy_pybind11 import RCLError
    from mt_robot.ros.node_support import _spin_until_shutdown
    assert _spin_until_shutdown(_FailingSpin(context_ok=False)) is None
    with pytest.raises(RCLError):   # with the context still up it is a failure
        _spin_until_shutdown(_FailingSpin(context_ok=True))


#: A node whose stop takes a while (as the recorder closing a large bag does): it prints
#: "closing" when its destroy_node starts and "closed" when it ends.
SLOW_STOP_NODE = """
import sys, time
from rclpy.node import Node
from mt_robot.ros.node_support import run_node

class SlowStop(Node):
    def __init__(self):
        super().__init__("slow_stop")
        print("ready", flush=True)

    def destroy_node(self):
        print("closing", flush=True)
        time.sleep(1.0)
        print("closed", flush=True)
        super().destroy_node()

sys.exit(run_node("slow_stop", SlowStop))
"""


def test_a_second_ctrl_c_does_not_cut_the_stop_short():
    """``ros2 launch`` sends a node its own SIGINT just after the terminal's: arriving
    during the stop it raised there, and the recorder's bag was left unclosed."""
    import signal
    import sys

    from test_support.ros import wait_until
    with NodeProcess(sys.executable, "-c", SLOW_STOP_NODE) as process:
        wait_until(lambda: "ready" in process.output(), 30, "the node")
        process.process.send_signal(signal.SIGINT)
        wait_until(lambda: "closing" in process.output(), 10, "its stop")
        process.process.send_signal(signal.SIGINT)
        assert process.wait(timeout=20) == 0, process.output()
        assert process.output().splitlines()[-1] == "closed", process.output()
        assert "Traceback" not in process.output(), process.output()


def test_run_node_in_a_tests_process_leaves_its_sigint_handler_as_it_was():
    """A node's ``main([...])`` run in the test process (the driver's start-up refusals)
    left SIGINT ignored there: every process the run started later inherited it, and
    ``ros2 launch`` then ignored the tests' Ctrl-C (killed after 10 s in two CI runs)."""
    import signal

    from mt_robot.ros.node_support import run_node

    def refused():
        raise StartupError("refused")
    before = signal.getsignal(signal.SIGINT)
    assert run_node("refusing", refused, ["--ros-args"]) == 2
    assert signal.getsignal(signal.SIGINT) is before
