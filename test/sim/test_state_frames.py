"""The bridge's state frames (mt_sim_bridge.sim.state_frames): the odometry twist in base_link."""
import numpy as np

from mt_sim_bridge.sim.state_frames import in_body_frame


def test_odometry_twist_is_rotated_into_base_link():
    """``in_body_frame`` against the rotation of an axis and angle (Rodrigues' formula)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(-np.pi, np.pi)
        quaternion = [*(axis * np.sin(angle / 2)), np.cos(angle / 2)]
        cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]],
                          [-axis[1], axis[0], 0]])
        rotation = np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross
        vector = rng.normal(size=3)
        np.testing.assert_allclose(in_body_frame(quaternion, vector.tolist()),
                                   rotation.T @ vector, atol=1e-12)
    yawed_left = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]   # heading +y
    np.testing.assert_allclose(in_body_frame(yawed_left, [0.0, 1.0, 0.0]), [1.0, 0.0, 0.0],
                               atol=1e-12)
