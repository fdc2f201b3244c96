"""The stack's one latched QoS profile.

Topics that describe a state rather than a stream (``robot_description``,
``gait_parameters``, ``sim_settings``, ``trial_summary``) are published reliable and
transient-local with depth 1, so a subscriber that joins late still receives the last
message; its subscribers must ask for the same durability.
"""
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
