"""What every node of the stack shares: declared parameters with descriptors, one-line
start-up errors, a refusal of parameters a node does not know, and a ``main`` that spins
(or runs the node's own main loop beside a spinning executor thread) and shuts down cleanly
on Ctrl-C or SIGTERM.

Nodes describe their parameters as :class:`ParamSpec` tuples; rclpy then enforces ranges
and read-only flags for live changes (``ros2 param set``) with its own reason text, and the
node's own cross-parameter checks run in its ``on_set_parameters`` callback.

Unknown parameters (README.md, "Parameters"): after a node is built, :func:`run_node`
compares the overrides it was given with the parameters it declared. A name from the
node's own params-file section or from ``-p`` that it does not declare is a typo: the node
ends with exit code 2 and one line naming the closest known parameter. A ``/**`` key
applies to every node, so a node ignores one that another node of the stack declares
(``n_modules`` reaches the recorder too) and refuses one that no node of the stack declares.
"""
from __future__ import annotations

import difflib
import re
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterable

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import (ExternalShutdownException, ShutdownException,
                              SingleThreadedExecutor)
from rclpy.node import Node
from rclpy.parameter import Parameter

from mt_robot.common.checks import not_allowed
from mt_robot.contract.parameters import ParamSpec
from mt_robot.contract.paramfile import (ConfigError, RosArguments, parse_ros_arguments,
                                         shared_parameter_names)

#: The ROS arguments :func:`init_ros` started this process's node with.
_process_arguments: RosArguments | None = None

#: Parameters rclpy declares on every node itself, and prefixes of those it declares on
#: demand (QoS overrides of publishers and subscriptions).
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
RCLPY_PREFIXES = ("qos_overrides.",)
#: Wall seconds :func:`run_node` waits for a background executor thread to end.
SPINNER_JOIN_TIMEOUT = 2.0
#: The type an integer (a list of integers) is taken as when a double (list of doubles)
#: parameter is given it.
_DOUBLE_OF = {Parameter.Type.INTEGER: Parameter.Type.DOUBLE,
              Parameter.Type.INTEGER_ARRAY: Parameter.Type.DOUBLE_ARRAY}


class StartupError(Exception):
    """A node cannot start with its configuration; the message is one line for the user."""


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The rclpy descriptor of ``spec``: its text, read-only flag and range, which rclpy
    enforces for live changes."""
    text = f"{spec.description}{f' [{spec.unit}]' if spec.unit else ''}"
    also = f"; also {spec.also}" if spec.also else ""
    described = ParameterDescriptor(description=text, read_only=spec.read_only,
                                    additional_constraints=f"allowed: {spec.allowed()}{also}")
    if spec.low is not None and isinstance(spec.default, float):
        described.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.low is not None and isinstance(spec.default, int):
        described.integer_range = [IntegerRange(
            from_value=int(spec.low), to_value=int(spec.high), step=spec.step or 1)]
    return described


def robot_parameters() -> tuple[ParamSpec, ...]:
    """The parameters that select the robot, shared by every node that loads it (usually
    set once in the params file's ``/**`` section)."""
    from mt_robot.contract.description import MAX_MODULES, MIN_MODULES
    return (
        ParamSpec("n_modules", 6, "number of modules (leg pairs) N", "", MIN_MODULES,
                  MAX_MODULES, read_only=True),
        ParamSpec("robot_config", "", "robot description file; empty: the installed "
                  "config/robot.yaml", read_only=True),
    )


def declare_parameters(node: Node, specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their values by name.

    Raises :class:`StartupError` naming the parameter, the value and what is allowed when an
    override (params file or ``-p``) is out of range, of the wrong type or not one of the
    ``choices``. An integer given to a double parameter is taken as that number, and a list
    of integers given to a list-of-doubles parameter as those numbers, at start-up and live
    (rclpy alone refuses ``ros2 param set /node period 3``), and a live value outside
    ``choices`` is refused with the same words.
    """
    values = {}
    for spec in specs:
        values[spec.name] = _declare(node, spec)
    _LiveChecks.of(node).add(specs)
    return values


class _LiveChecks:
    """The live-change checks of one node's declared specs. One instance per node, since
    rclpy concatenates what its pre-set callbacks return (two would set a value twice)."""

    def __init__(self, node: Node):
        self.doubles: dict[str, Parameter.Type] = {}
        self.choices: dict[str, ParamSpec] = {}
        self.node = node
        node.add_pre_set_parameters_callback(
            lambda params: integers_as_doubles(params, self.doubles))
        node.add_on_set_parameters_callback(self.check)

    @classmethod
    def of(cls, node: Node) -> "_LiveChecks":
        if not hasattr(node, "_mt_live_checks"):
            node._mt_live_checks = cls(node)
        return node._mt_live_checks

    def add(self, specs: tuple[ParamSpec, ...]) -> None:
        self.doubles.update((spec.name, kind) for spec in specs
                            if (kind := _double_type(spec)))
        self.choices.update((spec.name, spec) for spec in specs if spec.choices)

    def check(self, params: list[Parameter]) -> SetParametersResult:
        """A live change's refusal: a value outside its choices, or use_sim_time changed."""
        for param in params:
            spec = self.choices.get(param.name)
            refusal = spec.refusal(param.value) if spec else None
            if param.name == "use_sim_time" and \
                    param.value != self.node.get_parameter("use_sim_time").value:
                # rclpy lets it change live: a running gait's stamps and phase would jump
                # between the sim clock and the wall clock without a ramp
                refusal = (f"use_sim_time = {param.value} is not allowed while the node "
                           "runs; it is fixed at start-up (-p use_sim_time:=...)")
            if refusal:
                return SetParametersResult(successful=False, reason=refusal)
        return SetParametersResult(successful=True)


def _declare(node: Node, spec: ParamSpec) -> Any:
    overrides = node._parameter_overrides
    kind = _double_type(spec)
    if spec.name in overrides and kind:
        # -p period:=3 means 3.0 (and -p extent:=[-2, 5] [-2.0, 5.0]), as a live
        # ``ros2 param set`` does (integers_as_doubles).
        overrides[spec.name], = integers_as_doubles([overrides[spec.name]], {spec.name: kind})
    try:
        value = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
    except (InvalidParameterValueException, InvalidParameterTypeException):
        # rclpy's exceptions do not carry the rejected value; the override table does.
        value = overrides[spec.name].value if spec.name in overrides else spec.default
        raise StartupError(f"parameter {not_allowed(spec.name, value, spec.allowed())}") \
            from None
    refusal = spec.refusal(value)
    if refusal:
        raise StartupError(refusal)
    return value


def _double_type(spec: ParamSpec) -> Parameter.Type | None:
    """DOUBLE or DOUBLE_ARRAY, the type of a parameter of doubles; None for any other."""
    kind = Parameter.Type.from_parameter_value(spec.default)
    return kind if kind in _DOUBLE_OF.values() else None


def integers_as_doubles(params: list[Parameter],
                        doubles: dict[str, Parameter.Type]) -> list[Parameter]:
    """``params`` with the integers (list of integers) given to a parameter that ``doubles``
    types as a double (list of doubles) turned into the same numbers as doubles, so a live
    ``ros2 param set ... 3`` means 3.0 as on the command line."""
    return [_as_doubles(p) if p.name in doubles and _DOUBLE_OF.get(p.type_) == doubles[p.name]
            else p for p in params]


def _as_doubles(param: Parameter) -> Parameter:
    kind = _DOUBLE_OF[param.type_]
    value = float(param.value) if kind == Parameter.Type.DOUBLE else \
        [float(x) for x in param.value]
    return Parameter(param.name, kind, value)


def unknown_parameter_error(node_name: str, unknown: Iterable[str], known: Iterable[str],
                            where: str) -> str | None:
    """The one-line refusal of parameters ``unknown`` given to ``node_name`` (from
    ``where``), each with the closest ``known`` name; None when there are none."""
    unknown = sorted(unknown)
    if not unknown:
        return None
    known = sorted(known)
    parts = []
    for name in unknown:
        close = difflib.get_close_matches(name, known, n=1)
        parts.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
    return (f"{'parameter' if len(parts) == 1 else 'parameters'} {', '.join(parts)} "
            f"{'is' if len(parts) == 1 else 'are'} not a parameter of {node_name} ({where})")


def refuse_unknown_parameters(node: Node) -> None:
    """Raise :class:`StartupError` when ``node`` was given a parameter it does not declare
    (see the module docstring for ``/**`` keys). Call it once every parameter is declared;
    :func:`run_node` does after building the node, and a node that acts while it is built
    (makes a bag folder, publishes, starts a tick thread) calls it before. ROS arguments:
    those :func:`init_ros` was given, or sys.argv."""
    if getattr(node, "_mt_names_checked", False):
        return
    node._mt_names_checked = True
    arguments = _process_arguments or parse_ros_arguments(sys.argv)
    declared = set(node._parameters)
    unknown = {name for name in node._parameter_overrides
               if name not in declared and not name.startswith(RCLPY_PREFIXES)}
    shared = set().union(*(shared_parameter_names(path) for path in arguments.params_files))
    own = arguments.own_parameter_names(node.get_name(), node.get_namespace())
    # Only a key that came from /** alone may be meant for another node of the stack.
    from_shared_only = unknown & shared - own
    others = stack_parameter_names() if from_shared_only else set()
    typos = unknown - (from_shared_only & others)
    error = unknown_parameter_error(node.get_name(), typos, declared | others,
                                    "from its params-file section, /** or -p")
    if error:
        raise StartupError(error)


def stack_parameter_names() -> set[str]:
    """Every parameter name some node of the stack declares (for ``/**`` keys)."""
    from mt_robot.ros.stack import NODE_NAMES, node_parameter_names
    return set().union(*(node_parameter_names(name) for name in NODE_NAMES))


def run_node(name: str, make_node: Callable[[], Node], args: list[str] | None = None,
             main_loop: Callable[[Node], None] | None = None) -> int:
    """Create the node with ``make_node``, refuse parameters it does not know, spin it with
    a single-threaded executor until Ctrl-C / SIGTERM / shutdown, and return the process
    exit code: 0 after a clean stop (or the node's ``exit_code`` attribute), 2 after a
    start-up error (one line on stderr: bad parameter, unreadable params file, bad ROS
    argument).

    With ``main_loop`` the executor spins in a background thread while the main thread runs
    ``main_loop(node)`` (the bridge's physics loop); the node stops when it returns. A
    publication (or, while the node is being built, a publisher's creation) that fails
    because Ctrl-C / SIGTERM shut the context down meanwhile ("context is invalid") is a
    clean stop too."""
    from rclpy._rclpy_pybind11 import RCLError
    node = None
    spinner = None
    try:
        try:
            init_ros(args)
            try:
                node = make_node()
            except InvalidParameterTypeException as err:   # rclpy's own parameters
                raise StartupError(_type_refusal(err)) from None
            refuse_unknown_parameters(node)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            if main_loop is None:
                executor.spin()
            else:
                spinner = threading.Thread(target=_spin_until_shutdown, args=(executor,),
                                           daemon=True)
                spinner.start()
                main_loop(node)
        except RCLError:
            # a signal while the node was still being built shut the default context down
            if (node.context if node is not None else rclpy.get_default_context()).ok():
                raise   # not a shutdown: a failure
    except (StartupError, ConfigError) as err:
        print(f"{name}: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass   # also a Ctrl-C's KeyboardInterrupt arriving in the RCLError handler above
    finally:
        with _second_ctrl_c_ignored():
            if node is not None:
                node.destroy_node()
            _shutdown()
            if spinner is not None:
                spinner.join(timeout=SPINNER_JOIN_TIMEOUT)
    return getattr(node, "exit_code", 0)


#: rclpy's words for an override of the wrong type given to a parameter it declares.
_RCLPY_TYPE_ERROR = re.compile(r"Trying to set parameter '(?P<name>[^']*)' to '(?P<value>.*)' "
                               r"of type '\w+', expecting type '(?P<expected>\w+)'")


def _type_refusal(err: Exception) -> str:
    """The vocabulary's one line for rclpy's refusal of an override of one of the
    parameters rclpy declares itself (``-p use_sim_time:=maybe``: a traceback, exit 1)."""
    match = _RCLPY_TYPE_ERROR.match(str(err))
    if match is None:
        return str(err)
    expected = match["expected"]
    allowed = "true or false" if expected == "BOOL" else f"a value of type {expected.lower()}"
    return f"{match['name']} = {match['value']!r} is not allowed; expected {allowed}"


@contextmanager
def _second_ctrl_c_ignored():
    """SIGINT ignored while the node stops: a second Ctrl-C would interrupt the stop half
    way (``ros2 launch`` sends each node a SIGINT of its own 3 ms after the terminal's; the
    recorder's bag closing was cut short, left without summary and metadata.yaml). SIGTERM
    is not ignored: ``ros2 launch`` escalates to it when a stop outlasts its timeout (5 s).
    The handler in force before comes back afterwards: run in a test's process
    (``main([...])`` of a node), an ignored SIGINT was inherited by every process the test
    run started later, and ``ros2 launch`` then ignored the tests' Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)


def _shutdown() -> None:
    """Shut rclpy down if it is not already. Ctrl-C also makes rclpy's signal handler shut
    the context down, in its own thread and without the context's Python lock, so it can
    come between try_shutdown's ok() and its shutdown ("rcl_shutdown already called": a
    traceback and exit code 1 in two clean-clone CI runs, after plain ok() and shutdown
    and again with try_shutdown): an error with the context down means the handler won."""
    from rclpy._rclpy_pybind11 import RCLError
    try:
        rclpy.try_shutdown()
    except RCLError:
        if rclpy.ok():
            raise


def _spin_until_shutdown(executor: SingleThreadedExecutor) -> None:
    """``executor.spin()`` in a background thread, ending quietly at shutdown: also when
    the spin fails because Ctrl-C / SIGTERM shut its context down meanwhile ("failed to
    initialize wait set: the given context is not valid" ended the bridge's stop with a
    traceback), as :func:`run_node` takes a failed publication then."""
    from rclpy._rclpy_pybind11 import RCLError
    try:
        executor.spin()
    except (ExternalShutdownException, ShutdownException):
        pass
    except RCLError:
        if executor.context.ok():
            raise   # not a shutdown: a failure


def init_ros(args: list[str] | None) -> None:
    """``rclpy.init`` for a node's process: remembers its ROS arguments (for
    :func:`refuse_unknown_parameters`), and turns an unreadable params file or rcl's refusal
    of a ROS argument (bad remap, namespace) into a :class:`StartupError` of one line,
    without rcl's source locations or its own log lines. A node with a ``main`` of its own
    calls this instead of ``rclpy.init``."""
    from rclpy._rclpy_pybind11 import RCLError, UnknownROSArgsError
    global _process_arguments
    argv = sys.argv if args is None else args
    _process_arguments = parse_ros_arguments(argv)
    _process_arguments.check_files()
    try:
        # sys.argv starts with the program; a list given to main() holds arguments only
        others = _parse_quietly(argv)[1 if args is None else 0:]
        if others:   # a params file given without --ros-args was ignored: the defaults ran
            raise StartupError(
                f"{' '.join(others)}: not a ROS argument; the node takes only ROS arguments, "
                "after --ros-args (--params-file FILE, -p NAME:=VALUE, -r FROM:=TO, "
                "--log-level LEVEL)")
        rclpy.init(args=args)
    except RCLError as err:
        text = re.sub(r",? at /\S+:\d+", "", str(err))
        for prefix in ("failed to initialize rcl: ", "Failed to parse ROS arguments: "):
            text = text.removeprefix(prefix)
        raise StartupError(text) from None
    except UnknownROSArgsError as err:   # its text is the list alone: ['--foo']
        raise StartupError(f"unknown ROS argument(s) {err} after --ros-args; rcl takes -r, "
                           "-p, --params-file, --log-level, -e and their long forms") from None


def _parse_quietly(argv: list[str]) -> list[str]:
    """Parse ``argv``'s ROS arguments with rcl's own parser, its logger quiet meanwhile, and
    raise its refusal: left to rclpy.init, a bad argument also printed rcl's own WARN and
    ERROR lines before the node's one line (logging is not configured yet then). Good ones
    are parsed again by rclpy.init, which logs as usual. Returns the arguments that are not
    ROS arguments (``argv[0]`` among them unless it is ``--ros-args``)."""
    from rclpy.logging import LoggingSeverity, get_logger_level, set_logger_level
    from rclpy.utilities import remove_ros_args
    level = get_logger_level("rcl")
    set_logger_level("rcl", LoggingSeverity.FATAL)
    try:
        return remove_ros_args(argv)
    finally:
        set_logger_level("rcl", level)
