"""matter_transport gait layer: the open-loop gait, contact feedback and the gait node."""
