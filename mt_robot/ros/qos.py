"""The stack's two publisher QoS profiles.

Topics that describe a state rather than a stream (``robot_description``,
``gait_parameters``, ``sim_settings``, ``trial_summary``) are published :data:`LATCHED`:
reliable and transient-local with depth 1, so a subscriber that joins late still receives
the last message; its subscribers must ask for the same durability.

Streams (``/clock``, ``joint_states``, ``contacts/measured``, ``odom``,
``joint_commands``, ``contacts/intended``, ``feedback/state``) are published
:data:`STREAM`: reliable, volatile, keeping the last :data:`STREAM_HISTORY` messages. A
reliable writer resends to a reader only what its history still holds, so the history is
how long a reader may lag and still miss nothing: a lock-step run publishes each state
topic at about 180 Hz of wall time, so 10 messages were 55 ms of it, and a recorder frozen
for 1 s lost 54 of 254 ``contacts/measured`` messages (``test_bag_recorder.py``). The
reader gets what it missed at the writer's next heartbeat (Fast DDS: every 3 s). The depth
asks nothing of a subscriber, whose own depth decides what it keeps.
"""
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)

#: Messages a stream's writer keeps for readers that lag: 1000 is 3 s of a state topic
#: of a lock-step run at 5 times real time (60 Hz of sim time), a few MB per writer.
STREAM_HISTORY = 1000
STREAM = QoSProfile(depth=STREAM_HISTORY, reliability=ReliabilityPolicy.RELIABLE)
