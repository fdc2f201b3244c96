"""The whole hardware chain against the simulator: gait_node -> joint_commands ->
can_driver_node -> MIT-mode frames on CAN -> emulated actuators moving the pybullet robot
-> replies -> can_driver_node -> joint_states, composed in one process on python-can's
``virtual`` interface and checked by an independent rclpy node over DDS."""
import math
import uuid

import can
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from mt_gait.gait import GaitParams
from mt_gait.gait_node import GaitNode
from mt_robot.can.driver_node import CanDriverNode
from mt_sim_bridge.standins.emulator import RobotEmulator
from mt_robot.contract.description import load_robot
from mt_sim_bridge.standins.world_plant import WorldPlant
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
from mt_sim_bridge.sim.world import World
from test_support.composed import ComposedNodes
from test_support.ros import wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


N = 3
ROBOT = load_robot(N)
GAIT = GaitParams()       # gait_node's defaults: the chain runs them
WALK_TIME = 3.0           # s of world time before the distance is judged
# at WALK_TIME the head has walked 0.24-0.26 m forward (measured, also with three chains on
# the 2 cores at once); with the body wave reversed (the yaw terms' lag sign flipped in
# mt_gait.gait) it creeps 0.06-0.07 m forward, so a creep is no proof of the direction
FORWARD_DISTANCE = 0.15
JUDGED = 300              # joint_states samples (150 Hz, the driver's cycle) per window
WINDOWS = 4               # windows tried for one in which the world was never called late
MARGIN = 30               # samples (0.2 s) before a window that must be on time as well


class Chain:
    """gait_node and can_driver_node in one context and executor; the emulated actuators
    of the robot on a private virtual CAN channel, backed by a pybullet world."""

    def __init__(self):
        channel = f"chain-{uuid.uuid4().hex}"
        self.world = World(ROBOT, Terrain.generate(TerrainSpec()))
        self.start_x = self.world.base_xy()[0]
        self.plant = WorldPlant(self.world)
        self._bus = can.Bus(interface="virtual", channel=channel)
        self.emulator = RobotEmulator(ROBOT.joints, {"can0": self._bus},
                                      plant=self.plant).start()
        self.ros = ComposedNodes()
        self.ros.add(CanDriverNode, {   # the driver's default gains
            "n_modules": N, "buses.can0.interface": "virtual", "buses.can0.channel": channel,
            "autostart": True})
        self.ros.add(GaitNode, {"n_modules": N, "rate_hz": 100.0, "ramp_time": 0.5})
        self.ros.start()

    def world_time(self) -> float:
        """Simulated time of the world (s)."""
        with self.plant.locked() as world:
            return world.time

    def contact_samples(self, count: int, spacing: float) -> list:
        """The feet's contacts at ``count`` world times ``spacing`` s apart, from now."""
        start, samples = self.world_time(), []
        for k in range(count):
            wait_until(lambda k=k: self.world_time() >= start + k * spacing, 30,
                       f"{start + k * spacing:.2f} s of world time")
            with self.plant.locked() as world:
                samples.append(world.contact_sample())
        return samples

    def close(self):
        self.ros.close()
        self.emulator.stop()
        self._bus.shutdown()
        self.world.close()


@pytest.fixture
def chain():
    composed = Chain()
    yield composed
    composed.close()


def _phase_at(times: np.ndarray, positions: np.ndarray, omega: float) -> float:
    """Phase (rad) of the sinusoid at ``omega`` that fits ``positions`` at ``times`` best."""
    basis = np.column_stack([np.sin(omega * times), np.cos(omega * times),
                             np.ones_like(times)])
    (sin_part, cos_part, _), *_ = np.linalg.lstsq(basis, positions, rcond=None)
    return math.atan2(cos_part, sin_part)


def _measured_wave_lag(states: list, omega: float) -> float:
    """Phase lag (rad, in (-pi, pi]) of the second body yaw joint behind the first in the
    measured ``joint_states``: +phase_lag for a wave travelling head -> tail."""
    times = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in states])
    times -= times[0]
    first, second = (ROBOT.joint_names.index(name) for name in ROBOT.yaw_joint_names[:2])
    positions = np.array([m.position for m in states])
    lag = _phase_at(times, positions[:, first], omega) \
        - _phase_at(times, positions[:, second], omega)
    return math.remainder(lag, 2 * math.pi)


def test_joint_states_follow_the_gait_through_can_and_the_simulator(chain, ros_node):
    commands = ros_node.collect("joint_commands", JointState)
    states = ros_node.collect("joint_states", JointState)
    wait_until(lambda: len(states) > 300 and len(commands) > 300, 60,
               "2 s of joint_states from the driver")
    # Tracking is judged over a window of JUDGED samples in which the machine kept the
    # world on time: in a window where the emulator called the world late (a thread held
    # off for over 17 ms: WorldPlant.LATE_TIME) the joints lag by what the stall took
    # (p95 0.051 and 0.056 rad in 2 of the 5 such windows in 26 runs, every other window
    # at most 0.037; earlier runs that judged whatever came gave 0.15 and 0.72), and
    # for a while after it: MARGIN samples before the window must be on time too
    late_windows = []
    for _ in range(WINDOWS):
        late, first = chain.plant.late_calls, len(states) + MARGIN
        wait_until(lambda: len(states) > first + JUDGED, 60,
                   f"{MARGIN + JUDGED} joint_states samples more")
        window = [m for _, m in states[first:first + JUDGED]]
        if chain.plant.late_calls == late:
            break
        late_windows.append(chain.plant.late_calls - late)
    else:
        pytest.fail(f"the world was called late in each of {WINDOWS} windows of {JUDGED} "
                    f"samples ({late_windows} times): the machine did not keep the chain on "
                    "time")
    assert list(window[-1].name) == ROBOT.joint_names
    # only this chain's gait: a node leaked into this domain by another run may publish too
    commands = [(t, m) for t, m in commands if list(m.name) == ROBOT.joint_names]
    # match each measured state with the command of the same instant (stamps)
    command_at = {(m.header.stamp.sec, m.header.stamp.nanosec // 10_000_000): m
                  for _, m in commands}
    errors, motion = [], []
    for state in window:
        command = command_at.get((state.header.stamp.sec,
                                  state.header.stamp.nanosec // 10_000_000))
        if command is not None:
            errors.append(np.abs(np.subtract(state.position, command.position)))
            motion.append(np.abs(command.position))
    errors, motion = np.array(errors), np.array(motion)
    assert len(errors) > JUDGED / 2
    # the simulated joints really move with the gait and follow it as README promises
    # (measured: median 0.009-0.010 rad, p95 0.029-0.035 rad; beside three busy loops
    # 0.010-0.012 and 0.035-0.044. With each command held, not carried along its velocity
    # from its stamp (max_extrapolation 0), 0.011-0.013 and 0.036-0.047, beside the loops
    # 0.012-0.013 and 0.043-0.047, and a CI run on a slow VM 0.013 and 0.063; without the
    # velocity feed-forward in the MIT frames 0.020 and 0.098)
    assert np.max(motion) > 0.3
    assert np.median(errors) < 0.02 and np.percentile(errors, 95) < 0.05
    # the measured body wave travels head -> tail (a reversed wave lags by -phase_lag)
    lag = _measured_wave_lag([m for _, m in states[-300:]], 2 * math.pi / GAIT.period)
    assert abs(lag - GAIT.phase_lag) < 0.5, f"measured yaw wave lag {lag:.2f} rad"
    # the world ran with the chain, the robot walked forward on its feet, and the motors'
    # torques (reported through CAN) carry it
    wait_until(lambda: chain.world_time() >= WALK_TIME, 30, f"{WALK_TIME} s of world time")
    with chain.plant.locked() as world:
        walked = world.base_xy()[0] - chain.start_x
        assert walked > FORWARD_DISTANCE, f"the head walked {walked:.3f} m in {world.time:.2f} s"
    # on its feet: the median over a gait period of the feet in contact and of their load
    # (at a single instant the feet carried under 5 N in 2.3 % of the steps of a servo
    # walk of this robot, mid-step: a CI run caught one, 3.7 N on two feet)
    contacts = chain.contact_samples(10, GAIT.period / 10)
    with chain.plant.locked() as world:   # if not: upside down, or down on its belly?
        pose = (f"feet in contact {[int(c.in_contact.sum()) for c in contacts]}, modules' "
                f"up z {np.round(world.module_up_z(), 2).tolist()}, base height "
                f"{world.base_state().position[2]:.3f} m at {world.time:.2f} s")
    assert np.median([c.in_contact.sum() for c in contacts]) >= 2, pose
    assert np.median([c.normal_force.sum() for c in contacts]) > 5.0, pose
    efforts = np.array([s.effort for _, s in states[-100:]])
    assert np.max(np.abs(efforts)) > 0.05
