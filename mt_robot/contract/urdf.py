"""URDF generation for a :class:`~mt_robot.contract.description.RobotDescription`.

Geometry: each module is a box centred on its link frame; module ``i + 1`` hangs behind
module ``i`` (towards -x) from a yaw joint and a pitch joint at the same point halfway
between their centres, joined by the bracket link ``bracket_<i>`` (mass only, no shape).
A leg's hip sits on the module's side at body mid-height; the upper leg (lift joint) and
the lower leg with its spherical foot (passive knee) each take half the leg length,
pointing down and outward at ``leg.sprawl`` from the vertical in the stance pose (the lift
joint's frame is rolled by the sprawl, so joint angle 0 is the stance).

``base_link`` carries no inertia (KDL, behind robot_state_publisher, refuses a root link
with one); pybullet takes a massless base for a fixed one, so the simulator asks for its
copy with a token ``root_mass``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from mt_robot.contract.description import SIDES, RobotDescription, leg_name

# The knee is stiff towards -fold: its lower limit is 0 (straight leg).
KNEE_EFFORT = 10.0     # N*m, the hard stop's strength as seen by the simulator
KNEE_VELOCITY = 20.0   # rad/s


def robot_urdf(robot: RobotDescription, root_mass: float = 0.0) -> str:
    """Return the URDF document of ``robot`` as a string; ``root_mass`` > 0 (kg) gives
    ``base_link`` a token inertia (for pybullet, see the module docstring)."""
    root = ET.Element("robot", name=f"matter_transport_{robot.n_modules}")
    if root_mass > 0.0:
        _link(root, "base_link", root_mass, (1e-6, 1e-6, 1e-6))
    else:
        ET.SubElement(root, "link", name="base_link")
    _joint(root, "base_joint", "fixed", "base_link", "module_0", (0.0, 0.0, 0.0))
    for i in range(robot.n_modules):
        _module(root, robot, i)
        for side in SIDES:
            _leg(root, robot, i, side)
    for joint in robot.joints:
        i = joint.module
        limits = (joint.lower, joint.upper, joint.effort, joint.velocity)
        if joint.kind == "yaw":
            _bracket(root, robot, i)
            joint_x = _centre_x(robot, i) - robot.module.length / 2
            _joint(root, joint.name, "revolute", f"module_{i}", f"bracket_{i}",
                   (joint_x, 0.0, 0.0), axis=(0, 0, 1), limits=limits)
        elif joint.kind == "pitch":
            _joint(root, joint.name, "revolute", f"bracket_{i}", f"module_{i + 1}",
                   (0.0, 0.0, 0.0), axis=(0, 1, 0), limits=limits)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True)


def _module(root: ET.Element, robot: RobotDescription, i: int) -> None:
    m = robot.module
    centre = (_centre_x(robot, i), 0.0, 0.0)
    size = (0.9 * m.length, m.width, m.height)  # a gap keeps neighbours from colliding
    _link(root, f"module_{i}", m.mass, _box_inertia(m.mass, size), centre,
          ET.Element("box", size=_fmt(size)))


def _bracket(root: ET.Element, robot: RobotDescription, i: int) -> None:
    """The bracket between module i's yaw joint and its pitch joint: a small cube of the
    bracket mass at the joints' common point, without a shape (it sits in the gap between
    the modules)."""
    mass = robot.module.bracket_mass
    side = 0.02  # m, the cube whose inertia the bracket gets
    _link(root, f"bracket_{i}", mass, _box_inertia(mass, (side, side, side)))


def _leg(root: ET.Element, robot: RobotDescription, i: int, side: str) -> None:
    leg, m = robot.leg, robot.module
    name = leg_name(i, side)
    sign = 1.0 if side == "left" else -1.0
    half = leg.length / 2
    hip = (_centre_x(robot, i), sign * (m.width / 2 + leg.radius), 0.0)
    upper_mass = leg.mass / 2
    _link(root, name, upper_mass, _rod_inertia(upper_mass, half, leg.radius), (0, 0, -half / 2),
          ET.Element("cylinder", radius=_fmt(leg.radius), length=_fmt(half)))
    lift = robot.joint(f"{name}_lift")
    _joint(root, lift.name, "revolute", f"module_{i}", name, hip, axis=(sign, 0, 0),
           limits=(lift.lower, lift.upper, lift.effort, lift.velocity),
           rpy=(sign * leg.sprawl, 0.0, 0.0))
    foot = f"foot_{i}_{side}"
    lower_mass = leg.mass / 2 + leg.foot_mass
    foot_link = _link(root, foot, lower_mass, _rod_inertia(lower_mass, half, leg.foot_radius),
                      (0, 0, -half / 2),
                      ET.Element("cylinder", radius=_fmt(leg.radius), length=_fmt(half)))
    _add_shape(foot_link, (0, 0, -half), ET.Element("sphere", radius=_fmt(leg.foot_radius)))
    _joint(root, f"{name}_knee", "revolute", name, foot, (0.0, 0.0, -half), axis=(0, 1, 0),
           limits=(0.0, leg.compliance_upper, KNEE_EFFORT, KNEE_VELOCITY))


def _centre_x(robot: RobotDescription, i: int) -> float:
    """x of module ``i``'s centre in its own link frame: module 0's frame is its centre, a
    following module's frame sits on the yaw joint half a pitch in front of its centre."""
    return 0.0 if i == 0 else -robot.module.length / 2


def _link(root: ET.Element, name: str, mass: float, inertia: tuple[float, float, float],
          origin=(0.0, 0.0, 0.0), geometry: ET.Element | None = None) -> ET.Element:
    link = ET.SubElement(root, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(origin), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_fmt(mass))
    ixx, iyy, izz = inertia
    ET.SubElement(inertial, "inertia", ixx=_fmt(ixx), ixy="0", ixz="0", iyy=_fmt(iyy),
                  iyz="0", izz=_fmt(izz))
    if geometry is not None:
        _add_shape(link, origin, geometry)
    return link


def _add_shape(link: ET.Element, origin, geometry: ET.Element) -> None:
    for tag in ("visual", "collision"):
        element = ET.SubElement(link, tag)
        ET.SubElement(element, "origin", xyz=_fmt(origin), rpy="0 0 0")
        ET.SubElement(element, "geometry").append(geometry)


def _joint(root: ET.Element, name: str, kind: str, parent: str, child: str, origin,
           axis=None, limits=None, rpy=(0.0, 0.0, 0.0)) -> None:
    joint = ET.SubElement(root, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=_fmt(origin), rpy=_fmt(rpy))
    if axis is not None:
        ET.SubElement(joint, "axis", xyz=_fmt(axis))
    if limits is not None:
        lower, upper, effort, velocity = limits
        ET.SubElement(joint, "limit", lower=_fmt(lower), upper=_fmt(upper),
                      effort=_fmt(effort), velocity=_fmt(velocity))


def _box_inertia(mass: float, size) -> tuple[float, float, float]:
    x, y, z = size
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def _rod_inertia(mass: float, length: float, radius: float) -> tuple[float, float, float]:
    across = mass * (3 * radius * radius + length * length) / 12
    return (across, across, mass * radius * radius / 2)


def _fmt(values) -> str:
    """Format a number or a sequence of numbers as URDF attribute text."""
    if isinstance(values, (int, float)):
        values = (values,)
    return " ".join(f"{float(v):.6g}" for v in values)
