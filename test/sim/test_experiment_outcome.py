"""The trial outcome monitor at its exact boundaries (mt_sim_bridge.sim.outcome)."""
import pytest

from mt_sim_bridge.sim.outcome import (LEFT_TERRAIN, REACHED, ROLLED_OVER, STALLED,
                                   OutcomeMonitor)

EXTENT = (-1.0, 2.0, -0.5, 0.5)
UPRIGHT = [1.0, 1.0, 1.0]


def monitor(**kwargs) -> OutcomeMonitor:
    return OutcomeMonitor(EXTENT, **{"distance": 0.6, "deadline": 10.0, "x0": 0.1, **kwargs})


def test_nothing_decided_inside_the_limits():
    m = monitor()
    assert m.update(0.0, 0.1, 0.0, UPRIGHT) is None
    assert m.outcome is None and m.time is None


@pytest.mark.parametrize("up_z, outcome", [([1.0, 0.0, 0.5], None),
                                           ([1.0, -1e-12, 0.5], ROLLED_OVER),
                                           ([-1.0], ROLLED_OVER)])
def test_rolled_over_strictly_below_horizontal(up_z, outcome):
    assert monitor().update(1.0, 0.1, 0.0, up_z) == outcome


@pytest.mark.parametrize("x, y, outcome", [
    (-1.0, 0.0, None), (-1.0000001, 0.0, LEFT_TERRAIN),
    (0.0, 0.5, None), (0.0, 0.5000001, LEFT_TERRAIN),
    (0.0, -0.5, None), (0.0, -0.5000001, LEFT_TERRAIN),
    (2.0, 0.0, REACHED), (2.0000001, 0.0, LEFT_TERRAIN)])
def test_left_terrain_strictly_outside_the_extent(x, y, outcome):
    assert monitor(distance=1.9).update(1.0, x, y, UPRIGHT) == outcome


def test_reached_at_the_distance_from_x0():
    assert monitor().update(1.0, 0.1 + 0.6 - 1e-9, 0.0, UPRIGHT) is None
    assert monitor().update(1.0, 0.7, 0.0, UPRIGHT) == REACHED   # 0.7 - 0.1 >= 0.6


def test_stalled_at_the_deadline():
    assert monitor().update(10.0 - 1e-9, 0.1, 0.0, UPRIGHT) is None
    assert monitor().update(10.0, 0.1, 0.0, UPRIGHT) == STALLED


def test_precedence_and_the_outcome_is_kept():
    m = monitor()
    # off the terrain, upside down, far enough and late: rolled over wins
    assert m.update(12.0, 5.0, 0.0, [-0.5]) == ROLLED_OVER
    assert m.update(13.0, 0.1, 0.0, UPRIGHT) == ROLLED_OVER and m.time == 12.0
    assert monitor().update(12.0, 0.7, 0.0, UPRIGHT) == REACHED   # reached before stalled


def test_without_distance_or_deadline_only_failures_end_it():
    m = OutcomeMonitor(EXTENT)
    assert m.update(1e6, 1.9, 0.0, UPRIGHT) is None
    assert m.update(1e6 + 1, 2.5, 0.0, UPRIGHT) == LEFT_TERRAIN
