"""Where a run's measurement starts: the gait's start, or the robot's exit from the start pad
(pure).

The simulator starts a robot with every foot on a flat *start pad* (``TerrainSpec.pad``:
flat blocks from behind the robot's tail to 0.2 m ahead of its head by default). A trial
measured from the gait's start (``gait_start``) counts the bacs of the legs still on the
pad and the distance walked off it: for the long robots, whose rear legs are on the pad
for most of 60 cm, that is most of the bacs (docs/experiments.md). ``pad_exit`` starts the
*measured stretch* once no foot can be on the pad any more, so that every bac, cycle and
transport time measured is one on the terrain:

* the **feet's reach** (:func:`foot_reach`) is the length of the kinematic chain from the
  head (``base_link``, the odometry's frame) to the far side of a foot's sphere: the sum of
  the joint offsets on the way (the URDF's joint origins), the sphere's offset in its link
  and its radius. However the joints turn, no foot is farther from the head than that (a
  chain is never longer than its links laid end to end). The zero pose's distance is not a
  bound: in pybullet the yaw wave, the passive knees' fold and the lifted legs put feet up
  to 3.9 cm behind it (a review, 2026-12-25, for N = 3..8 on the three rugosities).
* the **start line** (:func:`pad_exit_distance`) is the head's displacement from its
  position at the gait's start at which it is the feet's reach past the far edge of the
  pad's flat blocks (``x_max`` walking forward, ``x_min`` walking backward, rounded out to
  the block grid: every block the pad overlaps is flat): from there on every foot is beyond
  that edge along x. A robot that leaves the pad sideways is not caught.

:mod:`mt_robot.analysis.report` finds the time the head crosses the start line in the
odometry, linear between samples as the transport times are, and measures from there.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET


GAIT_START, PAD_EXIT = "gait_start", "pad_exit"
#: Where the measured stretch may start (``--measure-from``, a spec's ``measure_from``).
MEASURE_FROM = (GAIT_START, PAD_EXIT)


def foot_reach(urdf: str, legs: tuple[str, ...]) -> float:
    """The largest length (m) of the chain from ``base_link``'s origin to the far side of a
    sphere on a link below each leg's lift joint ``<leg>_lift`` (:func:`_chain_lengths`).
    ValueError names what the URDF lacks or gets wrong (XML, a lift joint, a foot sphere,
    a number)."""
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as err:
        raise ValueError(f"robot_description is not XML ({err})") from None
    joints = {joint.get("name"): joint for joint in root.iter("joint")}
    by_parent: dict[str, list[ET.Element]] = {}
    for joint in joints.values():
        by_parent.setdefault(_link_of(joint, "parent"), []).append(joint)
    by_child = {_link_of(joint, "child"): joint for joint in joints.values()}
    links = {link.get("name"): link for link in root.iter("link")}
    reach = 0.0
    for leg in legs:
        lift = joints.get(f"{leg}_lift")
        if lift is None:
            raise ValueError(f"robot_description has no joint {leg}_lift")
        spheres = [(length + _length(collision.find("origin")) + _number(sphere, "radius"))
                   for name, length in _chain_lengths(lift, by_parent, by_child).items()
                   for collision in links.get(name, ET.Element("link")).iter("collision")
                   for sphere in collision.iter("sphere")]
        if not spheres:
            raise ValueError(f"robot_description has no foot sphere below {leg}_lift")
        reach = max(reach, *spheres)
    return reach


def pad_exit_distance(pad: tuple[float, float, float, float], reach: float, x_start: float,
                      direction: float) -> float:
    """The head's displacement (m) along ``direction`` (+1 towards +x, -1 towards -x) from
    ``x_start`` at which it is ``reach`` past the far edge of ``pad`` (x_min, x_max, y_min,
    y_max); 0 if it starts there already."""
    edge = pad[1] - x_start if direction > 0 else x_start - pad[0]
    return max(edge + reach, 0.0)


def flat_pad(terrain: dict | None) -> tuple[float, float, float, float] | None:
    """The flat blocks of a terrain's start pad (``x_min, x_max, y_min, y_max``): its
    settings' ``pad`` rounded out to the block grid of ``extent`` and ``block_size``
    (every block the pad overlaps is flat, :class:`~mt_sim_bridge.sim.terrain.Terrain`);
    None when ``terrain`` (a bag's ``sim_settings["terrain"]``) does not say (not a
    simulator's bag, or an older one)."""
    if not isinstance(terrain, dict):
        return None
    pad, extent, size = terrain.get("pad"), terrain.get("extent"), terrain.get("block_size")
    if not (_numbers(pad, 4) and _numbers(extent, 4) and _numbers([size], 1) and size > 0):
        return None
    tolerance = 1e-9   # of a block, as Terrain's mask has it: a block edge is a sum of floats
    x0, y0 = extent[0], extent[2]
    return (x0 + size * math.floor((pad[0] - x0) / size + tolerance),
            x0 + size * math.ceil((pad[1] - x0) / size - tolerance),
            y0 + size * math.floor((pad[2] - y0) / size + tolerance),
            y0 + size * math.ceil((pad[3] - y0) / size - tolerance))


def _numbers(values, count: int) -> bool:
    return isinstance(values, list) and len(values) == count and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for v in values)


def _chain_lengths(lift: ET.Element, by_parent: dict, by_child: dict) -> dict[str, float]:
    """Each link at or below ``lift``'s child, with the summed length of the joint offsets
    from ``base_link`` to it (``by_parent``: the joints below each link; ``by_child``: the
    joint above each)."""
    above, parent = 0.0, _link_of(lift, "parent")
    while parent in by_child:   # up to the root
        joint = by_child[parent]
        above += _length(joint.find("origin"))
        parent = _link_of(joint, "parent")
    lengths, stack = {}, [(lift, above)]
    while stack:
        joint, length = stack.pop()
        child, length = _link_of(joint, "child"), length + _length(joint.find("origin"))
        lengths[child] = length
        stack.extend((below, length) for below in by_parent.get(child, []))
    return lengths


def _link_of(joint: ET.Element, role: str) -> str:
    element = joint.find(role)
    if element is None or not element.get("link"):
        raise ValueError(f"robot_description: joint {joint.get('name')} has no {role} link")
    return element.get("link")


def _length(origin: ET.Element | None) -> float:
    """The length of a URDF ``origin``'s translation (0 without one)."""
    text = origin.get("xyz") if origin is not None else None
    try:
        return math.hypot(*(float(v) for v in text.split())) if text else 0.0
    except ValueError:
        raise ValueError(f"robot_description: origin xyz {text!r} is not three numbers") \
            from None


def _number(element: ET.Element, name: str) -> float:
    try:
        return float(element.get(name))
    except (TypeError, ValueError):
        raise ValueError(f"robot_description: {element.tag} {name} {element.get(name)!r} is "
                         "not a number") from None
