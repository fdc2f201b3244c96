"""The gait drives the simulated robot: forward with direction +1, much less so with -1.

Documented figures (docs/sim.md, "Locomotion"): on flat ground, with the default gait
(``GaitParams()``), N = 3 walks 0.62 body lengths per cycle forward and N = 6 0.33; with
direction -1 the passive knees' rectification leaves N = 3 creeping forward (+0.06) and
N = 6 walking slowly backward (-0.05). The tests check the direction by the difference
forward minus backward, the flat-ground speed v_open per cycle of every N = 3..8 within
+-15 % of their mean, and a vertical body wave (CM) lowering v_open and the measured
contact.
"""
from dataclasses import replace

import numpy as np
import pytest

from mt_gait.gait import Gait, GaitParams
from mt_robot.contract.description import load_robot
from mt_sim_bridge.sim.gait_driver import GaitDriver
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
from mt_sim_bridge.sim.world import World

COMMAND_RATE = 100.0  # Hz, gait_node's default rate_hz


def walk(n_modules: int, direction: int, cycles: int = 3, rugosity: float = 0.0):
    """Body lengths per cycle over each cycle after the first, and the lateral drift."""
    robot = load_robot(n_modules)
    params = replace(GaitParams(), direction=direction)
    x_per_cycle = []
    with World(robot, Terrain.generate(TerrainSpec(rugosity=rugosity, seed=1))) as world:
        driver = GaitDriver(world, Gait(robot, params), COMMAND_RATE)
        for _ in range(cycles):
            driver.run(params.period)
            x_per_cycle.append(world.base_state().position[0])
        y = world.base_state().position[1]
    return np.diff(x_per_cycle) / robot.body_length, y


def test_default_gait_walks_forward_on_flat_ground():
    speeds, y = walk(3, direction=1)
    assert np.all((speeds > 0.45) & (speeds < 0.75)), speeds
    assert abs(y) < 0.1


@pytest.mark.parametrize("n_modules, margin", [(3, 0.3), (6, 0.25)])
def test_direction_sets_the_way_it_walks(n_modules, margin):
    forward, _ = walk(n_modules, direction=1)
    backward, _ = walk(n_modules, direction=-1)
    assert np.all(forward - backward > margin), (forward, backward)
    if n_modules == 6:
        assert np.all(backward < -0.02), backward


def test_walks_forward_on_the_roughest_terrain():
    speeds, _ = walk(3, direction=1, cycles=3, rugosity=0.32)
    assert speeds.mean() > 0.2, speeds


def v_open(n_modules: int, params: GaitParams, cycles: int = 3) -> tuple[float, float]:
    """Flat-ground speed in m per cycle over the cycles after the first, and the fraction
    of the intended stance samples (every command tick) in which the leg is in contact."""
    robot = load_robot(n_modules)
    with World(robot, Terrain.generate(TerrainSpec())) as world:
        gait = Gait(robot, params)
        driver = GaitDriver(world, gait, COMMAND_RATE)
        driver.run(params.period)
        x0, intended, touching = world.base_state().position[0], 0, 0
        for _ in range(round(cycles * params.period * COMMAND_RATE) - round(
                params.period * COMMAND_RATE)):
            driver.run(1.0 / COMMAND_RATE)
            schedule = gait.sample(world.time).contacts
            intended += schedule.sum()
            touching += (schedule & world.contact_sample().in_contact).sum()
        x1 = world.base_state().position[0]
    return (x1 - x0) / (cycles - 1), touching / intended


def test_flat_ground_speed_is_the_same_for_every_n():
    speeds = np.array([v_open(n, GaitParams())[0] for n in range(3, 9)])
    assert np.all(np.abs(speeds / speeds.mean() - 1.0) <= 0.15), speeds


def test_vertical_body_wave_shortens_contact_and_lowers_v_open():
    plain_speed, plain_contact = v_open(6, GaitParams())
    cm_speed, cm_contact = v_open(6, replace(GaitParams(), vertical_amplitude=0.3))
    assert plain_contact > 0.8                       # open loop: tau_u / tau near 1
    assert cm_contact < plain_contact - 0.2, (cm_contact, plain_contact)
    assert cm_speed < 0.8 * plain_speed, (cm_speed, plain_speed)


@pytest.mark.parametrize("n_modules", [1, 8])
def test_any_robot_size_loads_and_steps(n_modules):
    robot = load_robot(n_modules)
    with World(robot, Terrain.generate(TerrainSpec(rugosity=0.17, seed=2))) as world:
        world.step(24)
        assert world.joint_sample().position.shape == (4 * n_modules - 2,)
        assert world.contact_sample().in_contact.shape == (2 * n_modules,)
