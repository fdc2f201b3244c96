"""What every node of the stack shares: declared parameters with descriptors, one-line
start-up errors, and a ``main`` that spins and shuts down cleanly on Ctrl-C or SIGTERM.

Nodes describe their parameters as :class:`ParamSpec` tuples; rclpy then enforces ranges
and read-only flags for live changes (``ros2 param set``) with its own reason text, and the
node's own cross-parameter checks run in its ``on_set_parameters`` callback.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from mt_robot.paramfile import ConfigError


class StartupError(Exception):
    """A node cannot start with its configuration; the message is one line for the user."""


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: default (its type is the parameter's type), documentation,
    an optional inclusive range [low, high] with an optional integer step, read-only flag."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    step: int | None = None
    read_only: bool = False

    def allowed(self) -> str:
        """What values are allowed, in words."""
        kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
            type(self.default), type(self.default).__name__)
        if self.low is None:
            return kind
        if self.step:
            values = range(int(self.low), int(self.high) + 1, self.step)
            return f"one of {list(values)}" if len(values) <= 4 else \
                f"an integer from {self.low} to {self.high}"
        return f"{kind} from {self.low} to {self.high}{' ' + self.unit if self.unit else ''}"

    def descriptor(self) -> ParameterDescriptor:
        text = f"{self.description}{f' [{self.unit}]' if self.unit else ''}"
        descriptor = ParameterDescriptor(description=text, read_only=self.read_only,
                                         additional_constraints=f"allowed: {self.allowed()}")
        if self.low is not None and isinstance(self.default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.low), to_value=float(self.high), step=0.0)]
        elif self.low is not None:
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.low), to_value=int(self.high), step=self.step or 1)]
        return descriptor


def robot_parameters() -> tuple[ParamSpec, ...]:
    """The parameters that select the robot, shared by every node that loads it (usually
    set once in the params file's ``/**`` section)."""
    from mt_robot.description import MAX_MODULES, MIN_MODULES
    return (
        ParamSpec("n_modules", 6, "number of modules (leg pairs) N", "", MIN_MODULES,
                  MAX_MODULES, read_only=True),
        ParamSpec("robot_config", "", "robot description file; empty: the installed "
                  "config/robot.yaml", read_only=True),
    )


def declare_parameters(node: Node, specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their values by name.

    Raises :class:`StartupError` naming the parameter, the value and what is allowed when an
    override (params file or ``-p``) is out of range or of the wrong type.
    """
    values = {}
    for spec in specs:
        try:
            values[spec.name] = node.declare_parameter(
                spec.name, spec.default, spec.descriptor()).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as err:
            # rclpy's exceptions do not carry the rejected value; the override table does.
            override = node._parameter_overrides.get(spec.name)
            value = override.value if override is not None else spec.default
            hint = ""
            if isinstance(err, InvalidParameterTypeException) and isinstance(spec.default,
                                                                             float) \
                    and isinstance(value, int) and not isinstance(value, bool):
                hint = f" (a double parameter: write {float(value)!r}, not {value})"
            raise StartupError(f"parameter {spec.name} = {value!r} is not allowed; expected "
                               f"{spec.allowed()}{hint}") from None
    return values


def run_node(name: str, make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node with ``make_node``, spin it with a single-threaded executor until
    Ctrl-C / SIGTERM / shutdown, and return the process exit code: 0 after a clean stop (or
    the node's ``exit_code`` attribute), 2 after a start-up error (one line on stderr)."""
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (StartupError, ConfigError) as err:
        print(f"{name}: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return getattr(node, "exit_code", 0)
