"""CAN layer of the robot: MIT-mode protocol, bus configuration, the driver core and its
managed node (see docs/can.md). The actuator emulator that answers it in tests and benches
is a hardware stand-in: :mod:`mt_sim_bridge.standins`.

Modules: :mod:`~mt_robot.can.protocol` (codec interface, MIT mode), :mod:`~mt_robot.can.bus`
(opening python-can buses, error frames), :mod:`~mt_robot.can.link` (one bus with counters
and back-off recovery), :mod:`~mt_robot.can.driver` (the cycle, limits, watchdog, E-stop),
:mod:`~mt_robot.can.diagnostics`, :mod:`~mt_robot.can.runner` (fixed-rate thread) and
:mod:`~mt_robot.can.driver_node` (``can_driver_node``, the only module importing rclpy).
"""
