"""matter_transport robot layer, the bottom of the stack (README, "Layout"): the robot
contract, ROS plumbing, the CAN hardware, recording, the transport model and the bac
analysis, and the whole-stack tools."""
