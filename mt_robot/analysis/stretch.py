"""Where a run's measurement starts: the gait's start, or the robot's exit from the start pad
(pure).

The simulator starts a robot with every foot on a flat *start pad* (``TerrainSpec.pad``:
flat blocks from behind the robot's tail to 0.2 m ahead of its head by default). A trial
measured from the gait's start (``gait_start``) counts the bacs of the legs still on the
pad and the distance walked off it: for the long robots, whose rear legs are on the pad
for most of 60 cm, that is most of the bacs (docs/experiments.md). ``pad_exit`` starts the
*measured stretch* once no foot can be on the pad any more, so that every bac, cycle and
transport time measured is one on the terrain:

* the **foot reach** (:func:`foot_reach`) is the largest horizontal distance from the head
  (``base_link``, the odometry's frame) to the far side of a foot's sphere in the URDF's
  zero pose (a straight body in the stance pose). However the body turns as one piece, no
  foot is farther from the head than that; the body's wave bends it, which brings the rear
  feet closer to the head along the heading, so the bound holds while the head swings.
* the **start line** (:func:`pad_exit_distance`) is the head's displacement from its
  position at the gait's start at which it is the foot reach past the pad's far edge
  (``x_max`` walking forward, ``x_min`` walking backward): from there on every foot is
  beyond the pad's edge along x. A robot that leaves the pad sideways is not caught.

:mod:`mt_robot.analysis.report` finds the time the head crosses the start line in the
odometry, linear between samples as the transport times are, and measures from there.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

GAIT_START, PAD_EXIT = "gait_start", "pad_exit"
#: Where the measured stretch may start (``--measure-from``, a spec's ``measure_from``).
MEASURE_FROM = (GAIT_START, PAD_EXIT)


def foot_reach(urdf: str, legs: tuple[str, ...]) -> float:
    """The largest horizontal distance (m) from ``base_link``'s origin to the far side of a
    sphere of the links below each leg's lift joint ``<leg>_lift``, in the zero pose.
    ValueError names what the URDF lacks (a lift joint, a foot sphere)."""
    root = ET.fromstring(urdf)
    joints = {joint.get("name"): joint for joint in root.iter("joint")}
    by_parent: dict[str, list[ET.Element]] = {}
    for joint in joints.values():
        by_parent.setdefault(joint.find("parent").get("link"), []).append(joint)
    links = {link.get("name"): link for link in root.iter("link")}
    poses = _link_poses("base_link", np.eye(4), by_parent)
    reach = 0.0
    for leg in legs:
        lift = joints.get(f"{leg}_lift")
        if lift is None:
            raise ValueError(f"robot_description has no joint {leg}_lift")
        spheres = [(poses[name] @ _origin(collision.find("origin")), float(sphere.get("radius")))
                   for name in _below(lift.find("child").get("link"), by_parent)
                   for collision in links[name].iter("collision")
                   for sphere in collision.iter("sphere")]
        if not spheres:
            raise ValueError(f"robot_description has no foot sphere below {leg}_lift")
        reach = max(reach, *(math.hypot(pose[0, 3], pose[1, 3]) + radius
                             for pose, radius in spheres))
    return reach


def pad_exit_distance(pad: tuple[float, float, float, float], reach: float, x_start: float,
                      direction: float) -> float:
    """The head's displacement (m) along ``direction`` (+1 towards +x, -1 towards -x) from
    ``x_start`` at which it is ``reach`` past the far edge of ``pad`` (x_min, x_max, y_min,
    y_max); 0 if it starts there already."""
    edge = pad[1] - x_start if direction > 0 else x_start - pad[0]
    return max(edge + reach, 0.0)


def settings_pad(sim_settings: dict | None) -> tuple[float, float, float, float] | None:
    """The start pad of a bag's ``sim_settings`` (``terrain.pad``), or None when it has none
    (not a simulator's bag, or an older one)."""
    terrain = (sim_settings or {}).get("terrain")
    pad = terrain.get("pad") if isinstance(terrain, dict) else None
    if not isinstance(pad, list) or len(pad) != 4 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in pad):
        return None
    return tuple(float(v) for v in pad)


def _link_poses(link: str, pose: np.ndarray, by_parent: dict) -> dict[str, np.ndarray]:
    """Each link's pose in ``link``'s frame ``pose``, every joint at 0."""
    poses = {link: pose}
    for joint in by_parent.get(link, []):
        child = joint.find("child").get("link")
        poses.update(_link_poses(child, pose @ _origin(joint.find("origin")), by_parent))
    return poses


def _below(link: str, by_parent: dict) -> list[str]:
    """``link`` and every link below it."""
    names = [link]
    for joint in by_parent.get(link, []):
        names.extend(_below(joint.find("child").get("link"), by_parent))
    return names


def _origin(origin: ET.Element | None) -> np.ndarray:
    """The 4 x 4 transform of a URDF ``origin`` (xyz, then roll-pitch-yaw about fixed axes:
    R = Rz(yaw) Ry(pitch) Rx(roll))."""
    def values(key: str) -> list[float]:
        text = origin.get(key) if origin is not None else None
        return [float(v) for v in text.split()] if text else [0.0, 0.0, 0.0]

    (x, y, z), (roll, pitch, yaw) = values("xyz"), values("rpy")
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, x],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, y],
                     [-sp, cp * sr, cp * cr, z],
                     [0.0, 0.0, 0.0, 1.0]])
