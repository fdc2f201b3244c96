"""QoS profiles as rosbag2 stores them (metadata version 9), without rclpy.

rosbag2 keeps, for every topic, the QoS profiles its publishers offered, so ``ros2 bag play``
can offer the same (a latched ``robot_description`` stays latched). Version 9 writes the
policies as lower-case names (``keep_last``, ``reliable``, ``transient_local``,
``automatic``; ``unknown`` when the middleware does not tell, as for a remote publisher's
history) and durations as ``{sec, nsec}``; an infinite duration is
``{sec: 9223372036, nsec: 854775807}``. In ``metadata.yaml`` the profiles are a YAML
sequence under ``offered_qos_profiles``; in the MCAP channel metadata the same sequence is
stored as a YAML string (:func:`dump_profiles`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import yaml

INFINITE_NS = 9223372036854775807


@dataclass(frozen=True)
class QosTime:
    """A QoS duration as rosbag2 writes it."""

    sec: int
    nsec: int

    @classmethod
    def from_nanoseconds(cls, nanoseconds: int) -> "QosTime":
        return cls(nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000)

    def to_dict(self) -> dict[str, int]:
        return {"sec": self.sec, "nsec": self.nsec}


INFINITE = QosTime.from_nanoseconds(INFINITE_NS)


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile; the defaults are what a publisher's endpoint info reports
    for rclpy's default profile (history and depth are not discoverable)."""

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: QosTime = field(default=INFINITE)
    lifespan: QosTime = field(default=INFINITE)
    liveliness: str = "automatic"
    liveliness_lease_duration: QosTime = field(default=INFINITE)
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The profile as a rosbag2 version-9 mapping, keys in rosbag2's order."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": self.deadline.to_dict(),
            "lifespan": self.lifespan.to_dict(),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": self.liveliness_lease_duration.to_dict(),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "QosProfile":
        """Read a rosbag2 mapping: version 9's policy names, or the rmw enum codes that
        versions before it (Humble's) write, turned into those names."""
        def duration(key: str) -> QosTime:
            return QosTime(int(data[key]["sec"]), int(data[key]["nsec"]))

        def policy(key: str) -> str:
            value = data[key]
            if isinstance(value, int) and not isinstance(value, bool):
                names = POLICY_CODES[key]
                return names[value] if 0 <= value < len(names) else "unknown"
            return str(value)
        return cls(policy("history"), int(data["depth"]), policy("reliability"),
                   policy("durability"), duration("deadline"), duration("lifespan"),
                   policy("liveliness"), duration("liveliness_lease_duration"),
                   bool(data["avoid_ros_namespace_conventions"]))


#: The names of rmw's policy enum values (rmw/types.h), by code, as metadata versions
#: before 9 store them (``history: 1`` is ``keep_last``).
POLICY_CODES = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown",
                   "best_available"),
    "liveliness": ("system_default", "automatic", "manual_by_node", "manual_by_topic",
                   "unknown", "best_available"),
}


#: What a latched publisher of the stack offers (``mt_robot.ros.qos.LATCHED``), as recorded.
LATCHED = QosProfile(durability="transient_local")
#: What a publisher with rclpy's default profile offers, as recorded.
VOLATILE = QosProfile()


def profiles_to_list(profiles: list[QosProfile]) -> list[dict[str, Any]]:
    """The profiles as the YAML sequence of ``metadata.yaml``."""
    return [profile.to_dict() for profile in profiles]


def dump_profiles(profiles: list[QosProfile]) -> str:
    """The profiles as the YAML text of the ``offered_qos_profiles`` channel metadata."""
    if not profiles:
        return ""
    return yaml.safe_dump(profiles_to_list(profiles), default_flow_style=False,
                          sort_keys=False).strip()


def load_profiles(text: str) -> list[QosProfile]:
    """Parse :func:`dump_profiles` output (or rosbag2's) back into profiles."""
    if not text.strip():
        return []
    return [QosProfile.from_dict(item) for item in yaml.safe_load(text)]
