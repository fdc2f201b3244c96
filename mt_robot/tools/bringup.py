"""``matter-transport bringup``: start the stack's nodes as separate processes.

The Python counterpart of ``ros2 launch matter_transport ...`` for machines without the
launch system: every node gets the same params file, its output is shown with a
``[node]`` prefix (as ``ros2 launch`` does) and saved to ``<log dir>/<node>.log``, to its
last line (bring-up ends once every log has it, :data:`LOG_TIMEOUT` at most); Ctrl-C, SIGTERM
and SIGHUP (the terminal closed) are forwarded; when any node ends, the others are stopped
in reverse start order (the recorder last, so it sees everything) and the exit code
says whether every node ended cleanly (2 when a node refused its configuration). A node that
cannot be started, or a stop signal while they start, stops the ones started before it and
starts no further one. Output bring-up cannot write (``... | head``, a closed terminal) turns
the echo off and nothing else: the nodes run on, logged.

Before anything starts, the params file is checked against the nodes of the stack: a
section for no node of the stack, a key a node does not declare, or a ``/**`` key none of
the started nodes declares is refused with the closest known name. Bring-up's own settings
(``use_sim_time``, ``--n-modules``, ``--periods``, ``--record``, ``--can``) go into a params
file of its own in the log folder, passed after the user's with sections keyed by each
node's full name, so they win over anything in the user's file.
"""
from __future__ import annotations

import argparse
import datetime
import difflib
import importlib.metadata
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import yaml

from mt_robot.bag.writer import NEW_BAG_FOLDER
from mt_robot.common import checks
from mt_robot.common.argtypes import from_rule
from mt_robot.contract.description import MAX_MODULES, MIN_MODULES, N_MODULES
from mt_robot.contract.paramfile import (ConfigError, SettingError, is_shared_section,
                                         node_parameters, params_sections, read_yaml,
                                         section_node_name)
from mt_robot.contract.paths import PACKAGE, config_file
from mt_robot.ros import stack
from mt_robot.ros.stack import NODE_NAMES, node_parameter_names

#: How long a node may take to stop after SIGINT before it gets SIGTERM, then SIGKILL.
STOP_TIMEOUT = 10.0
#: How long, once the nodes have stopped, bring-up waits in all for the rest of their output
#: to reach the logs; bounded, as a node's grandchild may hold its stdout open.
LOG_TIMEOUT = 5.0
#: The recorder's node name (``--record``), which the bridge waits for.
RECORDER = "recorder_node"
#: The params file bring-up writes into the log folder (its own settings).
OVERRIDES_FILE = "bringup_overrides.yaml"
#: Exit codes of nodes bring-up stopped itself: a clean stop, not a failure.
STOPPED_CODES = (0, -signal.SIGINT, -signal.SIGTERM)
#: The signals that stop every node: Ctrl-C, ``kill``, and the terminal closing (SIGHUP; the
#: nodes, in sessions of their own, do not get it and would be left running).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class NodeLaunch:
    """One node to start: executable name, the ROS arguments it gets, and bring-up's own
    parameter values for it (written to :data:`OVERRIDES_FILE`)."""

    name: str
    ros_args: list[str] = field(default_factory=list)
    overrides: dict = field(default_factory=dict)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--params", type=Path, default=None,
                        help="params file for every node (default: the installed "
                             "config/matter_transport.yaml)")
    parser.add_argument("--sim", action="store_true",
                        help="run against the pybullet bridge on sim time")
    parser.add_argument("--can", action="store_true",
                        help="drive the real actuators: start can_driver_node, configured "
                             "and activated at start-up (autostart)")
    parser.add_argument("--record", type=Path, metavar="DIR",
                        help="also record every topic to the bag directory DIR")
    periods = periods_rule()
    parser.add_argument("--periods", type=from_rule(periods, int), metavar="N",
                        help=f"with --sim: end the trial after N gait periods of sim "
                             f"time: {periods.allowed}")
    parser.add_argument("--n-modules", type=from_rule(N_MODULES, int), metavar="N",
                        help=f"override n_modules for every node that loads the robot "
                             f"({MIN_MODULES}..{MAX_MODULES})")
    parser.add_argument("--namespace", default="", help="ROS namespace of every node")
    parser.add_argument("--log-dir", type=Path,
                        help="where node logs go (default: $ROS_LOG_DIR or ~/.ros/log, in "
                             "a bringup-<time> folder)")
    parser.add_argument("--quiet", action="store_true",
                        help="do not echo node output (it is still written to the logs)")


def run(args: argparse.Namespace) -> int:
    params = args.params or config_file("matter_transport.yaml")
    log_dir = args.log_dir or default_log_dir()
    try:
        launches = plan_launches(params, sim=args.sim, can=args.can, record=args.record,
                                 periods=args.periods, n_modules=args.n_modules,
                                 namespace=args.namespace)
        check_params_file(params, [launch.name for launch in launches])
        prepare_log_dir(log_dir, launches, args.namespace, params)
    except ConfigError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2
    return Supervisor(launches, log_dir, echo=not args.quiet).run()


def plan_launches(params: Path, sim: bool, record: Path | None, periods: int | None,
                  n_modules: int | None, namespace: str, can: bool = False) -> list[NodeLaunch]:
    """The nodes to start, in start order, with their ROS arguments and bring-up's own
    parameter values for each (only those the node declares)."""
    if periods is not None and not sim:
        raise ConfigError("--periods needs --sim: only the simulator can end a trial")
    if sim and can:
        raise ConfigError("--sim and --can exclude each other: the simulator replaces the "
                          "actuators")
    common = ["--params-file", str(params)]
    if namespace:
        absolute = check_namespace(namespace)
        common += ["-r", f"__ns:={absolute}"]
        if sim:   # each simulated robot its own sim time: /clock is absolute in ROS 2
            common += ["-r", f"/clock:={absolute}/clock"]
    launches = []
    if record is not None:
        # the recorder's own rule for its output, checked before any node starts rather
        # than by the recorder once the others run
        NEW_BAG_FOLDER.check("--record", str(record), SettingError)
        launches.append(NodeLaunch(RECORDER, overrides={"output": str(record)}))
    if sim:
        bridge = NodeLaunch("sim_bridge_node")
        if periods is not None:
            bridge.overrides["max_sim_time"] = trial_duration(params, periods)
        if record is not None:   # sim time stays 0 until the recorder has every topic
            bridge.overrides["wait_for_recorder"] = RECORDER
        launches.append(bridge)
    if can:
        launches.append(NodeLaunch("can_driver_node", overrides={"autostart": True}))
    launches.append(NodeLaunch("gait_node"))
    for launch in launches:
        if sim:
            launch.overrides["use_sim_time"] = True
        if n_modules is not None and "n_modules" in node_parameter_names(launch.name):
            launch.overrides["n_modules"] = n_modules
        launch.ros_args = ["--ros-args", *common]
    return launches


def check_namespace(namespace: str) -> str:
    """The absolute form of ``namespace``, or :class:`ConfigError` if ROS refuses it."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    absolute = "/" + namespace.strip("/")
    try:
        validate_namespace(absolute)
    except InvalidNamespaceException as err:
        reason = str(err).splitlines()[0].split(": ", 1)[-1]
        raise SettingError("--namespace", namespace, f"a ROS namespace ({reason})") from None
    return absolute


def check_params_file(params: Path, started: list[str]) -> None:
    """Refuse (:class:`ConfigError`) a section of ``params`` for no node of the stack, a key
    its node does not declare, and a ``/**`` key no node in ``started`` declares.

    Sections of stack nodes that are not started are checked too but allowed: one file
    configures every mode (the stack's own has a can_driver_node section used with
    ``--can`` only)."""
    from mt_robot.ros.node_support import unknown_parameter_error
    sections = params_sections(params)
    robot = _robot_of(params)
    shared = set()
    for section, values in sections.items():
        if is_shared_section(section):
            shared.update(values)
            continue
        node = section_node_name(section)
        if node not in NODE_NAMES:
            close = difflib.get_close_matches(node, NODE_NAMES, n=1)
            raise ConfigError(f"{params}: section '{section}' is for no node of the stack "
                              f"({', '.join(NODE_NAMES)})"
                              + (f"; did you mean '{close[0]}'?" if close else ""))
        known = node_parameter_names(node, robot)
        error = unknown_parameter_error(node, set(values) - known, known,
                                        f"section '{section}' of {params}")
        if error:
            raise ConfigError(error)
    known = set().union(*(node_parameter_names(node, robot) for node in started))
    error = unknown_parameter_error(" or ".join(started), shared - known, known,
                                    f"section '/**' of {params}")
    if error:
        raise ConfigError(error)


def _robot_of(params: Path):
    """The robot the file's ``/**`` section selects (the CAN driver's bus parameters)."""
    from mt_robot.contract.description import load_robot
    shared = node_parameters(params, "")
    n_modules = shared.get("n_modules", stack.DEFAULT_MODULES)
    if not N_MODULES.test(n_modules):
        n_modules = stack.DEFAULT_MODULES  # the node itself refuses it, naming the value
    return load_robot(n_modules, shared.get("robot_config") or None)


def prepare_log_dir(log_dir: Path, launches: list[NodeLaunch], namespace: str,
                    params: Path) -> None:
    """Create the log folder and write bring-up's own params file into it, keyed by each
    node's full name and passed after the user's file, so its values win. Under a
    namespace it also carries the user's own section of each node (``gait_node:`` does not
    name ``/r1/gait_node``, so rcl would not apply it), below bring-up's values."""
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SettingError("--log-dir", str(log_dir), f"a folder that can be created "
                           f"({err.strerror})") from None
    prefix = check_namespace(namespace) if namespace else ""
    sections = {launch.name: {**(own_section(params, launch.name) if prefix else {}),
                              **launch.overrides} for launch in launches}
    document = {f"{prefix}/{name}": {"ros__parameters": values}
                for name, values in sections.items() if values}
    if not document:
        return
    path = log_dir / OVERRIDES_FILE
    path.write_text("# Written by matter-transport bringup: its own settings, which win over "
                    "the params file.\n" + yaml.safe_dump(document, sort_keys=False))
    for launch in launches:
        if sections[launch.name]:
            launch.ros_args += ["--params-file", str(path)]


def own_section(params: Path, node_name: str) -> dict:
    """The ``ros__parameters`` of the params file's section for ``node_name`` alone (not
    ``/**``, which reaches a namespaced node anyway)."""
    document = read_yaml(params) or {}
    merged: dict = {}
    for section, body in document.items():
        if str(section).strip("/") == node_name and isinstance(body, dict):
            merged.update(body.get("ros__parameters") or {})
    return merged


def trial_duration(params: Path, periods: int) -> float:
    """Sim seconds for ``periods`` gait periods after the start ramp, from the params file
    and, for what it does not set, gait_node's declared defaults (the node table: bring-up
    does not import the gait); :class:`ConfigError` past the bridge's longest trial (its
    ``max_sim_time`` range)."""
    gait = node_parameters(params, "gait_node")
    specs = {spec.name: spec for spec in stack.node_parameters("gait_node")}
    period, ramp = (_gait_setting(params, gait, specs[name]) for name in ("period", "ramp_time"))
    longest = longest_trial()
    duration = round(ramp + periods * period, 6)
    checks.integer(1, int((longest - ramp) // period)).explained(
        f"{periods} periods of {period} s after a {ramp} s ramp make {duration:g} s of sim "
        f"time; the longest trial is {longest:g} s").check("--periods", periods, SettingError)
    return duration


def longest_trial() -> float:
    """The bridge's longest trial in sim seconds: the top of sim_bridge_node's declared
    ``max_sim_time`` range, read through the node table (mt_robot lies below the bridge's
    package in the layout)."""
    return next(spec.high for spec in stack.node_parameters("sim_bridge_node")
                if spec.name == "max_sim_time")


def periods_rule() -> checks.Rule:
    """``--periods`` as the command line checks it: an integer >= 1. Its upper end depends on
    the params file's gait timing, so :func:`trial_duration` checks that once the file is
    read; the rule says where it comes from (the bridge's longest trial)."""
    return checks.integer(1).explained(
        f"at most as many as fit, after gait_node's ramp_time, in the bridge's longest "
        f"trial: max_sim_time {longest_trial():g} s")


def _gait_setting(params: Path, values: dict, spec) -> float:
    """gait_node's ``spec`` setting from the params file's ``values``, else its default;
    checked against its declared range, as the node will check it."""
    rule = checks.number(spec.low, spec.high, unit=spec.unit)
    name = f"{params}: gait_node.{spec.name}"
    return float(rule.check(name, values.get(spec.name, spec.default), SettingError))


def default_log_dir() -> Path:
    root = Path(os.environ.get("ROS_LOG_DIR") or Path.home() / ".ros" / "log")
    return root / datetime.datetime.now().strftime("bringup-%Y%m%d-%H%M%S")


def node_command(name: str) -> list[str]:
    """The command that runs executable ``name`` of this package with this interpreter."""
    entry = {ep.name: ep for ep in importlib.metadata.distribution(PACKAGE).entry_points}
    if name not in entry:
        raise ConfigError(f"{PACKAGE} has no executable {name!r}")
    return [sys.executable, "-m", entry[name].module]


class Supervisor:
    """Runs the node processes, echoes and logs their output, and stops them together."""

    def __init__(self, launches: list[NodeLaunch], log_dir: Path, echo: bool = True):
        self.launches = launches
        self.log_dir = log_dir
        self.echo = echo
        self.processes: list[tuple[str, subprocess.Popen]] = []
        self._pumps: list[threading.Thread] = []
        self._stop_requested = threading.Event()
        self._print_lock = threading.Lock()

    def run(self) -> int:
        """Start the nodes, wait for one to end or a stop signal, stop them all and return
        the exit code; whatever goes wrong on the way, no node is left running."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._print(f"bringup: logs in {self.log_dir}")
        previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}
        try:
            failure = self._start_all()
            first = None if failure else self._wait_for_first_exit()
        finally:
            codes = self._stop_all()
            self._finish_logs()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if failure:
            self._print(failure + (f"; stopped {', '.join(codes)}" if codes else ""), sys.stderr)
            return 1
        return self._report(first, codes)

    def _on_signal(self, signum, _frame) -> None:
        self._stop_requested.set()

    def _start_all(self) -> str | None:
        """Start the nodes in order, none once a stop is requested (run stops those already
        started); the error line if one cannot be started (run stops those started before
        it)."""
        for launch in self.launches:
            try:
                command = node_command(launch.name) + launch.ros_args
                if self._stop_requested.is_set():   # after the lookup: a stop during it too
                    return None
                self._start(launch.name, command)
            except Exception as err:   # any: a half-started stack must not be left running
                return f"bringup: could not start {launch.name} ({err or type(err).__name__})"
        return None

    def _start(self, name: str, command: list[str]) -> None:
        env = {**os.environ, "ROS_LOG_DIR": str(self.log_dir), "PYTHONUNBUFFERED": "1"}
        # A session of its own: the terminal's Ctrl-C reaches only us, and we forward it.
        process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, start_new_session=True)
        self.processes.append((name, process))
        pump = threading.Thread(target=self._pump, args=(name, process), daemon=True)
        self._pumps.append(pump)
        pump.start()
        self._print(f"bringup: started {name} (pid {process.pid})")

    def _pump(self, name: str, process: subprocess.Popen) -> None:
        """Write the node's output to its log and echo it; the log first, so that a failing
        echo cannot cost a line of it."""
        with open(self.log_dir / f"{name}.log", "wb") as log:
            for line in process.stdout:
                log.write(line)
                log.flush()
                if self.echo:
                    self._print(f"[{name}] {line.decode(errors='replace')}", end="")

    def _print(self, text: str, stream: TextIO | None = None, end: str = "\n") -> None:
        """Write ``text`` to ``stream`` (stdout by default). A stream that fails must neither
        end the supervision (the nodes would be left running) nor a node's log writer: a
        broken stream is pointed at devnull, and a failing stdout turns the echo off."""
        stream = stream or sys.stdout
        with self._print_lock:
            try:
                stream.write(text + end)
                stream.flush()
                return
            except OSError as err:   # the reader went away (`| head`), the terminal closed
                _discard(stream)
                failure = err
            except ValueError as err:   # a character the stream's encoding lacks
                failure = err
            note = stream is sys.stdout and self.echo
            self.echo = self.echo and stream is not sys.stdout
        if note:
            self._print(f"bringup: stopped echoing node output ({failure!r}); the logs in "
                        f"{self.log_dir} have it all", sys.stderr)

    def _wait_for_first_exit(self) -> tuple[str, int] | None:
        """Block until a node exits (returns its name and code) or a signal arrives (None)."""
        while not self._stop_requested.is_set():
            for name, process in self.processes:
                if process.poll() is not None:
                    return name, process.returncode
            time.sleep(0.05)
        return None

    def _stop_all(self) -> dict[str, int]:
        """Stop every node, last started first, and return each exit code."""
        codes = {}
        for name, process in reversed(self.processes):
            codes[name] = stop_process(process)
        return codes

    def _finish_logs(self) -> None:
        """Wait, :data:`LOG_TIMEOUT` at most, for every log writer to reach the end of its
        node's output: a node's last lines (a traceback, its shutdown summary) may still be
        in its pipe when it ends, and the daemon writers die with bring-up."""
        deadline = time.monotonic() + LOG_TIMEOUT
        for pump in self._pumps:
            pump.join(max(0.0, deadline - time.monotonic()))

    def _report(self, first: tuple[str, int] | None, codes: dict[str, int]) -> int:
        """Print how the run ended; the exit code: 0 clean, 2 a node refused its
        configuration (its own line says why), 1 another failure."""
        if first is not None:
            self._print(f"bringup: {first[0]} exited with code {first[1]}; stopped the others")
        stopped_by_us = {name for name, _ in self.processes} - {first[0] if first else None}
        failed = {name: code for name, code in codes.items()
                  if code not in (STOPPED_CODES if name in stopped_by_us else (0,))}
        for name, code in failed.items():
            self._print(f"bringup: {name} failed with code {code}; see {self.log_dir}/{name}.log",
                        sys.stderr)
        if not failed:
            return 0
        return 2 if 2 in failed.values() else 1


def _discard(stream: TextIO) -> None:
    """Point ``stream``'s file descriptor at devnull, so that what it still buffers for a
    reader that went away (Python flushes stdout once more at exit) and what is written
    later cannot fail again."""
    try:
        fd = stream.fileno()
    except OSError:   # not a file (io.UnsupportedOperation): nothing of ours to redirect
        return
    with open(os.devnull, "wb") as devnull:
        os.dup2(devnull.fileno(), fd)


def stop_process(process: subprocess.Popen) -> int:
    """SIGINT, then SIGTERM, then SIGKILL, each after :data:`STOP_TIMEOUT`; return the
    exit code (a negative signal number if a signal killed it)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        process.send_signal(sig)
        try:
            process.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            continue
    return process.wait()
