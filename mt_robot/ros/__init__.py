"""ROS plumbing shared by the nodes: parameter declaration and checks, the stack's node table,
the lock-step clock ticker, serialized takes and hand-made wire codecs for the hot paths."""
