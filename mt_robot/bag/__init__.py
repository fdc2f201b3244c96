"""rosbag2-compatible MCAP bags: writer, tolerant reader, recovery, info and the recorder.

Everything but :mod:`mt_robot.bag.recorder_node` and :mod:`mt_robot.bag.bench` is
pure Python on top of ``mcap`` and ``zstandard`` (no rclpy), so offline tools and the
analysis read bags on machines without ROS. Layout and formats: docs/bags.md.
"""
