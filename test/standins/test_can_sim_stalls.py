"""The hardware chain against the simulator on simulated time, through the stalls a loaded
machine deals it: gait commands -> the CAN driver core -> MIT-mode frames on a ``virtual``
bus -> emulated actuators moving the pybullet robot (``WorldPlant``) -> replies.

On a busy machine the chain's threads stop for tens to hundreds of milliseconds; then the
world catches up and the driver walks its setpoints to the gait at its rate limit, a fast
move of every joint at once. The servo law's mass matrix must keep up with such moves: when
it was refreshed only every 0.2 s, five of these twelve stall patterns blew the robot up
(joints at or near pybullet's 100 rad/s cap, twice the body thrown up to 0.8 and 5 m), as
one run of test_can_sim_chain in about seven did in CI (the body 78 m up).
"""
import random
import uuid

import can
import numpy as np
import pytest

from mt_gait.gait import GaitParams, GaitRunner
from mt_robot.can.bus import BusConfig
from mt_robot.can.driver import Driver
from mt_robot.contract.description import load_robot
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
from mt_sim_bridge.sim.world import World
from mt_sim_bridge.standins.emulator import RobotEmulator
from mt_sim_bridge.standins.world_plant import WorldPlant
from test_support.simtime import SimTime

N = 3
WALK_TIME = 6.0         # s of simulated time per stall pattern
GAIT_PERIOD = 0.01      # s between joint_commands (gait_node at 100 Hz, as in the chain)
STALL_CHANCE = 0.05     # that the process stops before an event...
LONGEST_STALL = 0.3     # ...for up to this long, s (uniformly)
# a light leg whose foot slips off a block kicks to tens of rad/s for a step (docs/sim.md);
# a blow-up drives joints to pybullet's 100 rad/s cap. Stall-free this walk peaks near 26,
# through these stalls at 19 to 49.
TOP_SPEED = 60.0        # rad/s
# the robot stands about 0.12 m tall; blown up, it flew 0.35 to 2.4 m high
TOP_HEIGHT = 0.25       # m
# 6 s of the default gait carry it 0.48 m without stalls and 0.42 to 0.49 m with them
# (the world skips the time of a stall longer than WorldPlant.MAX_CATCH_UP steps)
WALKED = 0.35           # m


def walk_through_stalls(seed: int) -> tuple[float, float, float]:
    """The chain walking the default gait for WALK_TIME s of simulated time, stalled at
    random (``seed``): the fastest joint speed (rad/s), the highest base height (m) and
    the head's forward travel (m)."""
    rng = random.Random(seed)
    robot = load_robot(N)
    clock = SimTime()
    channel = f"stalls-{uuid.uuid4().hex}"
    world = World(robot, Terrain.generate(TerrainSpec()))
    emulator_bus = can.Bus(interface="virtual", channel=channel)
    plant = WorldPlant(world)
    emulator = RobotEmulator(robot.joints, {"can0": emulator_bus}, plant=plant, clock=clock)
    clock.pollers.append(emulator.poll)
    driver = Driver(robot.joints, {"can0": BusConfig("can0", "virtual", channel)},
                    clock=clock, sleep=clock.sleep)
    try:
        driver.open()
        assert driver.enable(0.1) == []
        gait = GaitRunner(robot, GaitParams())
        gait.start(clock.now)
        start_x, end = world.base_xy()[0], clock.now + WALK_TIME
        cycle_period = 1.0 / driver.settings.rate_hz
        next_command, next_cycle = clock.now, clock.now
        top_speed = top_height = 0.0
        while clock.now < end:
            event = min(next_command, next_cycle)
            if rng.random() < STALL_CHANCE:
                event += rng.uniform(0.0, LONGEST_STALL)
            clock.now = max(clock.now, event)
            if clock.now >= next_command:   # a late timer fires once, then keeps its rate
                setpoint = gait.sample(clock.now)
                driver.set_commands(robot.joint_names, setpoint.positions.tolist(),
                                    setpoint.velocities.tolist())
                next_command = max(next_command + GAIT_PERIOD, clock.now)
            if clock.now >= next_cycle:
                driver.cycle()
                clock.sleep(0.0002)         # the frames' way to the emulator's thread
                next_cycle = max(next_cycle + cycle_period, clock.now)
            with plant.locked() as locked:
                top_speed = max(top_speed, float(np.max(np.abs(locked.joint_sample().velocity))))
                top_height = max(top_height, float(locked.base_state().position[2]))
        return top_speed, top_height, world.base_xy()[0] - start_x
    finally:
        driver.close()
        emulator_bus.shutdown()
        world.close()


@pytest.mark.parametrize("seed", range(12))
def test_the_simulated_robot_survives_the_chains_stalls(seed):
    top_speed, top_height, walked = walk_through_stalls(seed)
    assert top_speed < TOP_SPEED and top_height < TOP_HEIGHT, \
        f"blown up: joints at {top_speed:.1f} rad/s, body {top_height:.2f} m high"
    assert walked > WALKED


def test_the_plant_counts_the_calls_that_came_late_and_the_time_it_skipped():
    """A user running the chain in real time learns from these whether the machine kept
    the world on time (actuator_emulator prints them; test_can_sim_chain judges tracking
    only while there were none)."""
    from mt_robot.can.protocol import Command
    from mt_sim_bridge.standins.world_plant import LATE_TIME, MAX_CATCH_UP
    robot = load_robot(N)
    with World(robot, Terrain.generate(TerrainSpec())) as world:
        plant = WorldPlant(world)
        step, joint = world.settings.time_step, robot.joint_names[0]
        on_time = int(LATE_TIME / step)   # steps: 4 at 240 Hz
        plant.command(joint, Command(0.0, 0.0, 20.0, 1.0, 0.0), 10.0)   # the clock starts
        plant.sample(joint, 10.0 + (on_time + 0.5) * step)    # on time: LATE_TIME owed
        assert (plant.late_calls, plant.skipped) == (0, 0.0)
        plant.sample(joint, 10.0 + (2 * on_time + 1.5) * step)   # one step more owed
        assert (plant.late_calls, plant.skipped) == (1, 0.0)
        before = world.step_count
        plant.sample(joint, 11.0)                             # a stall: the rest of 1 s
        assert plant.late_calls == 2 and world.step_count - before == MAX_CATCH_UP
        owed = round(1.0 / step) - before
        assert plant.skipped == pytest.approx((owed - MAX_CATCH_UP) * step, abs=step)
