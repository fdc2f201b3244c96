"""SimSession: a trial ends at max_sim_time, or earlier when the robot rolls over or leaves
the terrain, and says which (pure: the session without the bridge node)."""
import math

import numpy as np
import pytest

from mt_gait.gait import Gait, GaitParams
from mt_robot.contract.description import load_robot
from mt_sim_bridge.sim.commands import JointTargets
from mt_sim_bridge.sim.config import config_from_values, defaults
from mt_sim_bridge.sim.session import SimSession
from mt_sim_bridge.sim.state_frames import StateFrames, reading_values


def session(n_modules=3, extent=(-1.3, 4.8, -0.8, 0.8), max_sim_time=0.0):
    config = config_from_values({**defaults(), "max_sim_time": max_sim_time,
                                 "terrain_extent": list(extent),
                                 "start_pad": [extent[0], min(extent[1], 0.2),
                                               max(extent[2], -0.3), min(extent[3], 0.3)]})
    return SimSession(load_robot(n_modules), config, config.load_terrain())


def walk(sim, gait, seconds):
    """Advance the session with ``gait`` commanded at every control step; stop early once
    the trial has ended."""
    n = len(sim.robot.joints)
    while sim.time < seconds and not sim.finished():
        sample = gait.sample(sim.time)
        sim.advance(JointTargets(sample.positions, sample.velocities, sim.time_ns))
    assert len(sample.positions) == n


def test_the_trial_is_complete_at_max_sim_time():
    sim = session(max_sim_time=0.5)
    walk(sim, Gait(sim.robot, GaitParams()), 10.0)
    assert sim.finished() and sim.trial_outcome() == "completed"
    assert sim.time == pytest.approx(0.5)
    assert sim.summary(2.0).outcome == "completed"
    sim.close()


def test_walking_off_the_blocks_ends_the_trial_at_the_edge():
    sim = session(extent=(-1.3, 0.15, -0.8, 0.8))
    walk(sim, Gait(sim.robot, GaitParams()), 20.0)
    assert sim.trial_outcome() == "left_terrain" and sim.finished()
    x, _ = sim.world.base_xy()
    assert 0.15 < x < 0.25        # caught within a publish period of crossing x = 0.15
    assert "trial left_terrain" in sim.summary(2.0).line()
    sim.close()


def test_a_robot_on_its_back_has_rolled_over():
    sim = session()
    walk(sim, Gait(sim.robot, GaitParams()), 0.1)
    assert sim.trial_outcome() == "running" and not sim.finished()
    # turn the robot upside down (pybullet directly: no gait rolls it on flat ground)
    world = sim.world
    world._call("resetBasePositionAndOrientation", world._body, (0.0, 0.0, 0.3),
                (1.0, 0.0, 0.0, 0.0))
    walk(sim, Gait(sim.robot, GaitParams()), 0.3)
    assert sim.trial_outcome() == "rolled_over" and sim.finished()
    assert sim.outcome.time == pytest.approx(sim.time, abs=1 / 60 + 1e-9)
    assert min(world.module_up_z()) < -0.9 and not math.isnan(sim.summary(2.0).distance)
    sim.close()


def test_watching_an_arrival_ends_the_trial_as_reached():
    sim = session()
    walk(sim, Gait(sim.robot, GaitParams()), 0.1)
    x0 = sim.world.base_xy()[0]
    sim.watch_arrival(0.05, x0)
    walk(sim, Gait(sim.robot, GaitParams()), 20.0)
    assert sim.trial_outcome() == "reached" and sim.finished()
    assert 0.05 <= sim.world.base_xy()[0] - x0 < 0.1
    sim.close()


def test_state_messages_laid_out_at_once_are_the_published_ones():
    """An experiment trial keeps the state samples' values, a row each, and packs their
    messages later, all at once (StateFrames.pack_readings): the bytes the bridge publishes
    at each sample."""
    sim = session(n_modules=2)
    frames, gait = StateFrames(sim.robot), Gait(sim.robot, GaitParams())
    stamps, samples, published = [], [], []
    while len(stamps) < 12:
        sample = gait.sample(sim.time)
        if sim.advance(JointTargets(sample.positions, sample.velocities, sim.time_ns)):
            stamps.append(sim.time_ns)
            samples.append(reading_values(sim.world.state_reading()))
            published.append(frames.state_messages(sim.world, sim.time_ns))
    assert stamps == [round(k * 4 / 240 * 1e9) for k in range(1, 13)]   # 60 Hz of 240 Hz
    tables = frames.pack_readings(stamps, np.array(samples))
    assert [[row.tobytes() for row in table] for table in tables] \
        == list(map(list, zip(*published)))
    sim.close()


@pytest.mark.parametrize("change", [-1, 1])
def test_state_rows_of_the_wrong_width_are_refused(change):
    """A row of values one too short or too long for a reading of this robot is refused,
    not packed into shifted fields."""
    sim = session(n_modules=2)
    frames = StateFrames(sim.robot)
    row = reading_values(sim.world.state_reading())
    values = np.array([row + [0.0]] if change > 0 else [row[:-1]])
    with pytest.raises(ValueError, match="expected"):
        frames.pack_readings([0], values)
    sim.close()
