"""The robot description: the single source of truth for a robot of N modules.

Each module carries a left and a right leg with one actuated lift joint each; consecutive
modules are joined by an actuated body yaw joint followed by an actuated body pitch joint
(through a small bracket link), so a robot of N modules has 4N - 2 actuated joints. Every
leg also has a passive, spring-loaded knee that lets the foot fold backward only (the
directional compliance of the paper's robots). The legs are sprawled: in the stance pose
each leg points down and outward at ``leg.sprawl`` from the vertical, so lifting it (an
abduction about the body's x axis) swings the foot up and out, as on centipede robots.

Names and order (used by every topic that carries per-joint or per-leg arrays):

* modules ``i = 0 .. N-1`` from head (front, +x) to tail;
* legs ``leg_<i>_left``, ``leg_<i>_right`` in module order, left first;
* actuated joints, module by module: ``leg_<i>_left_lift``, ``leg_<i>_right_lift``, then
  ``body_<i>_yaw`` and ``body_<i>_pitch`` (module i to module i+1) for every module but the
  last;
* passive joints ``leg_<i>_<side>_knee``; links ``base_link`` (root, rigidly fixed to
  ``module_0``), ``module_<i>``, ``bracket_<i>`` (between the yaw and pitch joints behind
  module i), ``leg_<i>_<side>`` (upper leg), ``foot_<i>_<side>``.

Sign conventions (REP-103): x forward, y left, z up; a positive lift angle raises the foot
on either side; a positive body yaw turns the following module counter-clockwise (seen from
above); a positive body pitch (about +y) raises the following module; a positive knee angle
folds the foot backward.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from mt_robot.common import checks
from mt_robot.contract.motors import MotorModel, load_motor_table
from mt_robot.contract.paramfile import (ConfigError, SettingError, checked, node_parameters,
                                         positive_number, require)
from mt_robot.contract.paths import config_file

MIN_MODULES = 1
MAX_MODULES = 16
MAX_MOTOR_ID = 127
SIDES = ("left", "right")
#: The module counts N a robot may have.
N_MODULES = checks.integer(MIN_MODULES, MAX_MODULES)
#: The actuators' buses.
BUSES = checks.Rule("a non-empty list of distinct bus names", lambda buses: isinstance(
    buses, list) and bool(buses) and all(isinstance(bus, str) and bus for bus in buses)
    and len(set(buses)) == len(buses))


@dataclass(frozen=True)
class ModuleGeometry:
    length: float  # m, pitch between body yaw joints
    width: float   # m
    height: float  # m
    mass: float    # kg
    bracket_mass: float  # kg, the bracket between a yaw and a pitch joint (pitch servo housing)


@dataclass(frozen=True)
class LegGeometry:
    length: float                # m, hip axis to foot centre
    sprawl: float                # rad, the leg's outward angle from vertical in stance
    radius: float                # m
    mass: float                  # kg (upper and lower leg together)
    foot_radius: float           # m
    foot_mass: float             # kg
    lift_lower: float            # rad
    lift_upper: float            # rad
    lift_velocity: float         # rad/s
    compliance_upper: float      # rad, maximal backward fold of the knee
    compliance_stiffness: float  # N*m/rad


@dataclass(frozen=True)
class BodyJointLimits:
    lower: float     # rad
    upper: float     # rad
    velocity: float  # rad/s


@dataclass(frozen=True)
class Actuator:
    """Where a joint's motor is: its model (value ranges, torque limit), bus and CAN id."""

    motor: MotorModel
    bus: str
    motor_id: int


@dataclass(frozen=True)
class Joint:
    """One actuated joint: name, kind (``lift``, ``yaw`` or ``pitch``), module, limits and
    actuator."""

    name: str
    kind: str
    module: int
    lower: float     # rad
    upper: float     # rad
    velocity: float  # rad/s
    actuator: Actuator

    @property
    def effort(self) -> float:
        """Torque limit in N*m: the actuator model's peak torque."""
        return self.actuator.motor.t_max


@dataclass(frozen=True)
class RobotDescription:
    """A robot of ``n_modules`` modules; build it with :func:`load_robot`."""

    n_modules: int
    module: ModuleGeometry
    leg: LegGeometry
    joints: tuple[Joint, ...]

    @property
    def joint_names(self) -> list[str]:
        """Actuated joint names in description order (the order of every JointState)."""
        return [joint.name for joint in self.joints]

    @property
    def leg_names(self) -> list[str]:
        """Leg names in description order (the order of every per-leg array)."""
        return [leg_name(i, side) for i in range(self.n_modules) for side in SIDES]

    @property
    def lift_joint_names(self) -> list[str]:
        """The lift joint of each leg, in leg order."""
        return [f"{leg}_lift" for leg in self.leg_names]

    @property
    def yaw_joint_names(self) -> list[str]:
        """Body yaw joints from head to tail (N - 1 of them)."""
        return [f"body_{i}_yaw" for i in range(self.n_modules - 1)]

    @property
    def pitch_joint_names(self) -> list[str]:
        """Body pitch joints from head to tail (N - 1 of them)."""
        return [f"body_{i}_pitch" for i in range(self.n_modules - 1)]

    @property
    def knee_joint_names(self) -> list[str]:
        """The passive compliant knee of each leg, in leg order."""
        return [f"{leg}_knee" for leg in self.leg_names]

    @property
    def foot_link_names(self) -> list[str]:
        """The link that touches the ground for each leg, in leg order."""
        return [f"foot_{i}_{side}" for i in range(self.n_modules) for side in SIDES]

    @property
    def mass(self) -> float:
        """Total mass of the robot, kg (modules, brackets, legs and feet)."""
        m, leg = self.module, self.leg
        return self.n_modules * (m.mass + 2 * (leg.mass + leg.foot_mass)) \
            + (self.n_modules - 1) * m.bracket_mass

    @property
    def stance_height(self) -> float:
        """Height of the hip axes (and of ``base_link``) above flat ground in the stance
        pose, m: the sprawled leg's vertical reach plus the foot radius."""
        return self.leg.length * math.cos(self.leg.sprawl) + self.leg.foot_radius

    def foot_rise(self, lift: float) -> float:
        """How far the foot centre rises above its stance height at lift angle ``lift``
        (rad), m (the knee straight)."""
        sprawl = self.leg.sprawl
        return self.leg.length * (math.cos(sprawl) - math.cos(sprawl + lift))

    @property
    def body_length(self) -> float:
        """Length of the body from head to tail in metres (N module pitches)."""
        return self.n_modules * self.module.length

    def joint(self, name: str) -> Joint:
        """Return the actuated joint called ``name``; KeyError names the unknown joint."""
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise KeyError(f"unknown joint {name!r}; joints: {self.joint_names}")

    def to_urdf(self, root_mass: float = 0.0) -> str:
        """Return the URDF of this robot (for robot_state_publisher; pybullet needs a token
        ``root_mass``, see :mod:`mt_robot.contract.urdf`)."""
        from mt_robot.contract.urdf import robot_urdf
        return robot_urdf(self, root_mass)


def leg_name(module: int, side: str) -> str:
    """Name of the leg of ``module`` on ``side`` (``left`` or ``right``)."""
    return f"leg_{module}_{side}"


def load_robot(n_modules: int, path: str | Path | None = None,
               motors_path: str | Path | None = None) -> RobotDescription:
    """Load ``config/robot.yaml`` (or ``path``) and build the robot of ``n_modules`` modules.

    Raises :class:`ConfigError` with the offending key, value and rule when the file or
    ``n_modules`` is invalid.
    """
    N_MODULES.check("n_modules", n_modules, SettingError)
    path = Path(path) if path is not None else config_file("robot.yaml")
    where = f"{path}: robot"
    robot = require(node_parameters(path), "robot", str(path))
    _check_keys(robot, ("module", "leg", "body_yaw", "body_pitch", "actuators"), where)
    module = _geometry(ModuleGeometry, require(robot, "module", where), f"{where}.module")
    leg = _leg(require(robot, "leg", where), f"{where}.leg")
    limits = {kind: _body_limits(require(robot, f"body_{kind}", where), f"{where}.body_{kind}")
              for kind in ("yaw", "pitch")}
    motors = load_motor_table(motors_path)
    joints = _joints(n_modules, leg, limits, require(robot, "actuators", where), motors,
                     f"{where}.actuators")
    return RobotDescription(n_modules, module, leg, joints)


def _check_keys(mapping: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    unknown = sorted(set(mapping) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {list(allowed)}")


def _geometry(cls, fields: Mapping[str, Any], where: str):
    names = list(cls.__dataclass_fields__)
    _check_keys(fields, tuple(names), where)
    return cls(*(positive_number(fields, name, where) for name in names))


def _leg(fields: Mapping[str, Any], where: str) -> LegGeometry:
    names = list(LegGeometry.__dataclass_fields__)
    _check_keys(fields, tuple(names), where)
    signed = ("lift_lower", "sprawl")
    values = {name: positive_number(fields, name, where)
              for name in names if name not in signed}
    values["lift_lower"] = float(checked(fields, "lift_lower", where, checks.number(
        high=0).explained("0 is the stance pose")))
    values["sprawl"] = float(checked(fields, "sprawl", where, _sprawl(values["lift_lower"])))
    return LegGeometry(**values)


def _sprawl(lift_lower: float) -> checks.Rule:
    """The leg's sprawl: from vertical (0) to below horizontal (pi/2), and at least
    -lift_lower, so that a lowered foot stays on its side of the body."""
    lowest = 0.0 - lift_lower   # 0.0, not -0.0, for a lift_lower of 0
    return checks.number(lowest, math.pi / 2, open_high=True, low_name="-lift_lower",
                         high_name="pi/2").explained("0 is vertical legs; at least "
                                                     "-lift_lower keeps a lowered foot on its "
                                                     "side")


def _body_limits(fields: Mapping[str, Any], where: str) -> BodyJointLimits:
    _check_keys(fields, ("lower", "upper", "velocity"), where)
    straight = "0 is the straight body"
    lower = checked(fields, "lower", where, checks.number(high=0, open_high=True)
                    .explained(straight))
    upper = checked(fields, "upper", where, checks.POSITIVE.explained(straight))
    return BodyJointLimits(float(lower), float(upper), positive_number(fields, "velocity",
                                                                       where))


def _joints(n_modules: int, leg: LegGeometry, body: dict[str, BodyJointLimits],
            actuators: Mapping[str, Any], motors: dict[str, MotorModel],
            where: str) -> tuple[Joint, ...]:
    _check_keys(actuators, ("leg_motor", "yaw_motor", "pitch_motor", "buses",
                            "joints_per_bus", "first_motor_id"), where)
    motor_of = {kind: _motor(actuators, f"{kind}_motor", motors, where)
                for kind in ("leg", "yaw", "pitch")}
    buses = checked(actuators, "buses", where, BUSES)
    specs = []
    for i in range(n_modules):
        specs += [(f"{leg_name(i, side)}_lift", "lift", i, motor_of["leg"]) for side in SIDES]
        if i < n_modules - 1:
            specs += [(f"body_{i}_{kind}", kind, i, motor_of[kind]) for kind in ("yaw", "pitch")]
    fewest = -(-len(specs) // len(buses))   # ceil: the joints must fit on the buses
    per_bus = checked(actuators, "joints_per_bus", where, checks.integer(
        fewest, MAX_MOTOR_ID).explained(f"{len(specs)} joints on {len(buses)} bus(es); or "
                                        "add buses"))
    on_one_bus = min(per_bus, len(specs))
    first_id = checked(actuators, "first_motor_id", where, checks.integer(
        1, MAX_MOTOR_ID - on_one_bus + 1).explained(f"the ids of {on_one_bus} joints on one "
                                                    f"bus stay <= {MAX_MOTOR_ID}"))
    joints = []
    for index, (name, kind, module, motor) in enumerate(specs):
        bus, slot = divmod(index, per_bus)
        limits = (leg.lift_lower, leg.lift_upper, leg.lift_velocity) if kind == "lift" \
            else (body[kind].lower, body[kind].upper, body[kind].velocity)
        joints.append(Joint(name, kind, module, *limits,
                            Actuator(motor, buses[bus], first_id + slot)))
    return tuple(joints)


def _motor(actuators: Mapping[str, Any], key: str, motors: dict[str, MotorModel],
           where: str) -> MotorModel:
    return motors[checked(actuators, key, where, checks.one_of(sorted(motors)))]
