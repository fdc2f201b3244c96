"""rosbag2-compatible MCAP bags: writer, tolerant reader, recovery, info and the recorder.

Everything but :mod:`mt_robot.bag.recorder_node` and :mod:`mt_robot.bag.bench` is plain
Python on ``mcap``, ``zstandard`` and ``lz4`` (no rclpy), so offline tools and the analysis
can read bags on machines without ROS. Layout and formats: docs/bags.md.

Reading is hand-made. :mod:`mt_robot.bag.reader` parses the MCAP records itself, because
with mcap's ``StreamReader`` behind the thinnest layer that gives the same messages the
analysis (``load_run`` + ``analyze``) was slower by more than the 10 % that issue 14 allows.
The one-off comparison measured 1.17 to 1.24 times the time, and reading alone 2.4 to 4
times. ``matter-transport bench analyze`` measures this again in every run and checks that
both readers give the same messages. Its first run gave 1.11, just over the limit: one run
of three does not decide much at that margin (docs/bags.md, "The reader").

Writing uses mcap's record classes. :mod:`mt_robot.bag.writer` writes the header, schemas,
channels, chunks, indexes and summary with them, but it lays out the messages and chunks
itself, because mcap's ``Writer`` spent about 5 us per message. The file is the same as the
one mcap's ``Writer`` writes, byte for byte (``test_bag_writer``).
"""
