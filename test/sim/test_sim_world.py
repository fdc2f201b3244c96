"""The pybullet world: determinism, actuators, passive knees, contacts, friction."""
import math

import numpy as np
import pybullet
import pytest
import yaml

from mt_gait.gait import Gait, GaitParams
from mt_robot.contract.description import load_robot
from mt_robot.contract.paths import config_file
from mt_sim_bridge.sim.terrain import SettingError, Terrain, TerrainSpec
from mt_sim_bridge.sim.world import GRAVITY, World, WorldSettings, contact_hysteresis

FLAT = Terrain.generate(TerrainSpec())
SMALL_RUGOSE = TerrainSpec(rugosity=0.32, seed=3, extent=(-0.6, 1.0, -0.4, 0.4),
                           pad=(-0.4, 0.1, -0.2, 0.2))


def wave(robot, t):
    """A travelling body wave with alternating leg lifts (a stand-in gait)."""
    positions, velocities = [], []
    for joint in robot.joints:
        phase = 2 * math.pi * t - joint.module
        if joint.kind == "yaw":
            positions.append(0.4 * math.sin(phase))
            velocities.append(0.4 * 2 * math.pi * math.cos(phase))
        else:
            side = 1.0 if "left" in joint.name else -1.0
            positions.append(0.4 * max(0.0, side * math.cos(phase)))
            velocities.append(0.0)
    return positions, velocities


def drive(world, seconds, control_steps=2):
    """Run ``wave`` for ``seconds``, commanding every ``control_steps`` physics steps."""
    trace = []
    for _ in range(round(seconds / world.settings.time_step / control_steps)):
        world.command(*wave(world.robot, world.time))
        world.step(control_steps)
        base = world.base_state()
        trace.append(np.concatenate([base.position, base.orientation, base.linear_velocity,
                                     world.joint_sample().position]))
    return np.array(trace)


def test_same_inputs_give_the_same_trajectory_bit_for_bit():
    robot = load_robot(3)
    terrain = Terrain.generate(SMALL_RUGOSE)
    with World(robot, terrain) as a, World(robot, terrain) as b:
        first, second = drive(a, 1.0), drive(b, 1.0)
    assert first.tobytes() == second.tobytes()
    with World(robot, Terrain.generate(TerrainSpec(**{**SMALL_RUGOSE.__dict__, "seed": 4}))) \
            as other:
        assert not np.array_equal(drive(other, 1.0)[-1], first[-1])


def test_standing_robot_carries_its_weight_on_all_feet():
    robot = load_robot(3)
    with World(robot, FLAT) as world:
        world.step(240)
        contacts = world.contact_sample()
        base = world.base_state()
        feet, body = world.vertical_load()
    mass = robot.n_modules * (robot.module.mass + 2 * (robot.leg.mass + robot.leg.foot_mass)) \
        + (robot.n_modules - 1) * robot.module.bracket_mass
    assert robot.mass == pytest.approx(mass)
    assert contacts.in_contact.all()
    assert contacts.normal_force.sum() == pytest.approx(mass * GRAVITY, rel=0.03)
    assert base.position[2] == pytest.approx(robot.stance_height, abs=3e-3)
    # flat ground: the normals are vertical but where a foot touches a seam of two blocks
    assert feet == pytest.approx(contacts.normal_force.sum(), rel=0.01)
    assert body == 0.0   # nothing but the feet touches the ground


def test_a_robot_with_every_foot_raised_rests_on_its_body():
    """The load off the feet: with every lift at its upper limit the feet are off the
    ground and the modules carry the weight."""
    robot = load_robot(3)
    lifted = np.array([robot.joints[k].upper if name.endswith("_lift") else 0.0
                       for k, name in enumerate(robot.joint_names)])
    with World(robot, FLAT) as world:
        world.step(120)
        world.command(lifted)
        world.step(480)
        feet, body = world.vertical_load()
        touching = world.contact_sample().normal_force.sum()
    assert feet == touching == 0.0
    assert body == pytest.approx(robot.mass * GRAVITY, rel=0.05)


def test_a_push_against_a_blocks_face_is_no_load():
    """Pushed by 15 N into a wall of blocks 0.3 m high just ahead of its head, the robot
    presses the wall with its head module (about 15 N of normal force, all horizontal)
    while its feet carry its weight and what the wall's friction adds to it: the body
    carries none."""
    spec = TerrainSpec(extent=(-0.6, 0.6, -0.4, 0.4), pad=(-0.6, 0.1, -0.3, 0.3))
    heights = np.zeros(spec.shape)
    heights[round((0.1 - spec.extent[0]) / spec.block_size):, :] = 0.3   # from x = 0.1 m
    robot = load_robot(3)
    with World(robot, Terrain(spec, heights)) as world:
        world.step(240)
        world.set_base_force((15.0, 0.0, 0.0))
        world.step(480)
        feet, body = world.vertical_load()
        head_x = world.base_xy()[0]
    assert head_x + robot.module.length / 2 == pytest.approx(0.1, abs=0.01)   # at the wall
    assert body == pytest.approx(0.0, abs=0.1)
    assert feet > 0.95 * robot.mass * GRAVITY


def test_a_lifted_leg_leaves_contact_with_hysteresis():
    robot = load_robot(3)
    lift = robot.joint_names.index("leg_1_left_lift")
    settings = WorldSettings(contact_on_force=0.3, contact_off_force=0.1)
    with World(robot, FLAT, settings) as world:
        world.step(120)
        command = np.zeros(len(robot.joints))
        command[lift] = 0.6
        world.command(command)
        world.step(120)
        lifted = world.contact_sample()
        world.command(np.zeros(len(robot.joints)))
        world.step(120)
        lowered = world.contact_sample()
    leg = robot.leg_names.index("leg_1_left")
    assert not lifted.in_contact[leg] and lifted.normal_force[leg] == 0.0
    assert lifted.in_contact.sum() == len(robot.leg_names) - 1
    assert lowered.in_contact.all()


def test_contact_hysteresis():
    states, trace = [False], []
    for force in (0.2, 0.35, 0.2, 0.1, 0.05, 0.2, 0.31):
        states = contact_hysteresis(states, [force], on=0.3, off=0.1)
        trace.append(states[0])
    assert trace == [False, True, True, True, False, False, True]


def test_position_tracking_time_constant_is_in_seconds_whatever_the_step():
    """pybullet's position gain is per step; scaled by the time step the lift follows a
    step command with the same first-order time constant at 1/240 s and 1/480 s."""
    robot = load_robot(2)
    lift = robot.joint_names.index("leg_0_left_lift")
    reached = []
    for step in (1 / 240, 1 / 480):
        settings = WorldSettings(time_step=step, tracking_time_constant=0.05)
        with World(robot, FLAT, settings) as world:
            world.step(round(0.5 / step))
            command = np.zeros(len(robot.joints))
            command[lift] = 0.5
            world.command(command)
            world.step(round(0.05 / step))
            reached.append(world.joint_sample().position[lift] / 0.5)
    assert reached[0] == pytest.approx(1 - math.exp(-1), abs=0.08)
    assert reached[0] == pytest.approx(reached[1], abs=0.05)


def test_torque_is_limited_to_the_actuator_model(tmp_path):
    document = yaml.safe_load(config_file("motors.yaml").read_text())
    motors = document["/**"]["ros__parameters"]["motors"]
    leg_motor = yaml.safe_load(config_file("robot.yaml").read_text())[
        "/**"]["ros__parameters"]["robot"]["actuators"]["leg_motor"]
    motors[leg_motor]["t_max"] = 0.004   # N*m, less than the leg's weight torque when raised
    weak = tmp_path / "motors.yaml"
    weak.write_text(yaml.safe_dump(document))
    results = {}
    for name, robot in (("strong", load_robot(2)), ("weak", load_robot(2, motors_path=weak))):
        lift = robot.joint_names.index("leg_0_left_lift")
        with World(robot, FLAT) as world:
            command = np.zeros(len(robot.joints))
            command[lift] = 1.0
            world.command(command)
            world.step(240)
            sample = world.joint_sample()
        results[name] = (sample.position[lift], abs(sample.effort[lift]),
                         robot.joint(robot.joint_names[lift]).effort)
    assert results["strong"][0] == pytest.approx(1.0, abs=0.02)
    position, effort, limit = results["weak"]
    assert position < 0.5
    assert effort == pytest.approx(limit, rel=1e-6)


def test_knees_fold_backward_only():
    """Pushing the standing robot forward drags its feet back: the knees fold. Pushing it
    backward presses the feet forward against the hard stop at 0: the knees stay straight."""
    robot = load_robot(3)
    folds = {}
    for direction in (+1.0, -1.0):
        with World(robot, FLAT, WorldSettings(friction=1.0)) as world:
            world.step(120)
            world.set_base_force((direction * 3.0, 0.0, 0.0))
            world.step(60)
            folds[direction] = world.knee_positions()
    assert folds[+1.0].mean() > 0.05
    assert np.all(folds[-1.0] < 0.02) and np.all(folds[-1.0] > -0.05)
    assert np.all(folds[+1.0] <= robot.leg.compliance_upper + 0.02)


def test_the_knee_stop_holds_while_walking_on_rough_ground():
    """Feet landing on block edges load the knees against their stop at 0 hard and often;
    the stop must hold there as on flat ground. With split impulse (world.SOLVER before
    the fix) the knees sat past it in half the samples of this walk, up to 0.51 rad."""
    robot = load_robot(3)
    with World(robot, Terrain.generate(SMALL_RUGOSE)) as world:
        deepest = []
        for _ in range(round(4.0 / world.settings.time_step / 2)):
            world.command(*wave(robot, world.time))
            world.step(2)
            deepest.append(world.knee_positions().min())
    deepest = np.array(deepest)
    assert np.mean(deepest < -0.05) < 0.1
    assert deepest.min() > -0.3


@pytest.mark.parametrize("friction, slides", [(1.0, False), (0.1, True)])
def test_friction_is_configurable(friction, slides):
    robot = load_robot(3)
    mass = robot.n_modules * (robot.module.mass + 2 * (robot.leg.mass + robot.leg.foot_mass))
    with World(robot, FLAT, WorldSettings(friction=friction)) as world:
        world.step(120)
        world.set_base_force((-0.3 * mass * GRAVITY, 0.0, 0.0))
        world.step(240)
        x = world.base_state().position[0]
    assert (x < -0.05) == slides


def test_pinned_base_reports_the_holding_force():
    robot = load_robot(3)
    with World(robot, FLAT) as world:
        world.step(120)
        x_before = world.base_state().position[0]
        world.pin_base()
        world.set_base_force((2.0, 0.0, 0.0))
        world.step(240)
        x_after = world.base_state().position[0]
        force = world.holding_force()
        ground = sum(world.foot_forces_x())
    # at rest the pin and the feet's friction share the push: the pin's force is what the
    # ground does not take (the thrust when walking); 2 N on the 2000 N/m spring is 1 mm
    assert abs(x_after - x_before) < 2e-3
    assert force[0] < -1.0
    assert force[0] + ground + 2.0 == pytest.approx(0.0, abs=0.05)


class _ForceLog:
    """pybullet with every applyExternalForce call logged (args and the base position at
    that moment), all else passed through."""

    def __init__(self, world):
        self._p, self._world, self.calls = world._p, world, []

    def applyExternalForce(self, body, link, force, position, frame, physicsClientId):
        base = self._p.getBasePositionAndOrientation(body, physicsClientId=physicsClientId)[0]
        self.calls.append((link, force, position, frame, base))
        return self._p.applyExternalForce(body, link, force, position, frame,
                                          physicsClientId=physicsClientId)

    def __getattr__(self, name):
        return getattr(self._p, name)


@pytest.mark.parametrize("hold", ["base_force", "pin"])
def test_base_forces_act_at_base_link_not_at_the_world_origin(hold):
    """pybullet takes a WORLD_FRAME force's position in world coordinates: a force "at
    (0, 0, 0)" acts at the world origin and adds a torque (position - base) x force."""
    robot = load_robot(3)
    with World(robot, FLAT) as world:
        world.step(60)
        log = world._p = _ForceLog(world)
        if hold == "pin":
            world.pin_base()
            world.set_base_force(None)
        else:
            world.set_base_force((-2.0, 0.0, 0.0))
        world.step(3)
    assert len(log.calls) == 3
    for link, force, position, frame, base in log.calls:
        assert link == -1 and frame == pybullet.WORLD_FRAME
        assert np.allclose(position, base, atol=1e-12), (position, base)


def test_the_pin_holds_only_the_heads_x():
    """A pin that held the head's height made it a lever for the lift motors: pulled up,
    the pinned head must rise (the robot turning about its feet)."""
    robot = load_robot(3)
    with World(robot, FLAT) as world:
        world.step(120)
        start = world.base_state().position
        world.pin_base()
        world.set_base_force((0.0, 0.0, 0.6 * robot.mass * GRAVITY))
        world.step(60)
        end = world.base_state().position
    assert end[2] - start[2] > 0.01


def test_commands_are_clamped_and_checked():
    robot = load_robot(2)
    with World(robot, FLAT) as world:
        with pytest.raises(ValueError, match="finite"):
            world.command([math.nan] * len(robot.joints))
        with pytest.raises(ValueError):
            world.command([0.0] * (len(robot.joints) + 1))
        world.command([5.0] * len(robot.joints))
        world.step(480)
        positions = world.joint_sample().position
    uppers = np.array([joint.upper for joint in robot.joints])
    assert np.all(positions <= uppers + 0.02)


@pytest.mark.parametrize("field, value, allowed", [
    ("time_step", 0.0, "a number in (0, 0.01] s"),
    ("friction", -1.0, "a number in (0, 10]"),
    ("tracking_time_constant", 0.001, "a finite number >= time_step (0.00416667) s"),
    ("knee_damping", float("inf"), "a finite number >= 0 N*m*s/rad"),
    ("contact_on_force", 0.05, "a finite number > contact_off_force (0.1) N"),
])
def test_invalid_settings_name_the_field(field, value, allowed):
    with pytest.raises(SettingError) as info:
        World(load_robot(1), FLAT, WorldSettings(**{field: value}))
    assert info.value.name == field
    assert str(info.value) == f"{field} = {value!r} is not allowed; expected {allowed}"


def test_a_robot_off_the_blocks_lands_on_the_floor():
    """Beyond the terrain's edge there is a floor 5 cm below the lowest block top: a robot
    standing over the edge comes to rest on it instead of falling forever."""
    robot = load_robot(3)
    tiny = Terrain.generate(TerrainSpec(rugosity=0.0, extent=(-0.05, 0.05, -0.05, 0.05),
                                        pad=(-0.05, 0.05, -0.05, 0.05)))
    with World(robot, tiny) as world:
        assert world.floor_height == pytest.approx(-0.05)
        world.step(480)
        base = world.base_state()
    assert base.position[2] > world.floor_height
    assert np.linalg.norm(base.linear_velocity) < 0.01


def command_wave(world, mode):
    """Command ``wave`` now, in position control (``mode`` "position") or as the servo law
    of every joint ("servo")."""
    from mt_sim_bridge.sim.servo import ServoLaw
    positions, velocities = wave(world.robot, world.time)
    if mode == "position":
        world.command(positions, velocities)
        return
    n = len(positions)
    world.servo(ServoLaw(np.full(n, 8.0), np.full(n, 0.2), np.array(positions),
                         np.array(velocities), np.zeros(n)))


def test_a_state_reading_holds_the_separate_samples_values_bit_for_bit():
    """``World.state_reading`` (the state messages' one read) against joint_sample,
    knee_sample, contact_sample and base_state, in position and in servo mode, read anew
    after each step and change of mode."""
    robot = load_robot(3)
    n = len(robot.joints)
    with World(robot, Terrain.generate(SMALL_RUGOSE)) as world:
        for mode in ("position", "servo"):
            for _ in range(30):
                command_wave(world, mode)
                world.step(4)
                reading = world.state_reading()
                joints, knees = world.joint_sample(), world.knee_sample()
                contacts, base = world.contact_sample(), world.base_state()
                for field in ("position", "velocity", "effort"):
                    expected = np.concatenate((getattr(joints, field), getattr(knees, field)))
                    assert np.array(getattr(reading, field)).tobytes() == expected.tobytes()
                assert np.array_equal(reading.in_contact, contacts.in_contact)
                assert np.array(reading.normal_force).tobytes() == \
                    contacts.normal_force.tobytes()
                for field, value in (("base_position", base.position),
                                     ("base_orientation", base.orientation),
                                     ("base_linear", base.linear_velocity),
                                     ("base_angular", base.angular_velocity)):
                    assert np.array(getattr(reading, field)).tobytes() == value.tobytes()
            assert np.any(np.array(reading.effort[:n]) != 0.0)   # torques, not a default
        # read once per state: a step or a change of control mode reads anew
        assert world.state_reading() is reading
        world.command(*wave(robot, world.time))   # position control's torques from now on
        assert np.array(world.state_reading().effort[:n]).tobytes() == \
            world.joint_sample().effort.tobytes() != np.array(reading.effort[:n]).tobytes()


@pytest.mark.parametrize("mode", ["position", "servo"])
def test_reading_the_state_between_steps_leaves_the_trajectory_bit_for_bit(mode):
    """A state reading hands its knee spring torques to the next step, which then does not
    read the knees itself: the same torques, so the same trajectory as a world never read
    between its steps (several steps per call, and a command between reading and step)."""
    robot = load_robot(3)
    terrain = Terrain.generate(SMALL_RUGOSE)
    finals = []
    for read in (False, True):
        with World(robot, terrain) as world:
            for k in range(120):
                if read and k % 2:
                    world.state_reading()   # then a command
                command_wave(world, mode)
                if read and not k % 2:
                    world.state_reading()
                world.step(1 + k % 3)
            base = world.base_state()
            finals.append(np.concatenate([base.position, base.orientation,
                                          world.knee_sample().position]))
    assert finals[0].tobytes() == finals[1].tobytes()
    assert np.any(finals[0][-6:] != 0.0)   # the knees moved: their torques mattered


def test_the_lowest_up_z_comes_from_the_state_reading_while_the_robot_is_upright():
    """Walking the stack's gait on R_g = 0.32 blocks, the bound needs no link read and stays
    below every module's up z (within the step by which pybullet's link frames lag the
    joints); tilted beyond UPRIGHT_TILT, the modules' own values are read."""
    robot = load_robot(5)
    gait = Gait(robot, GaitParams())
    with World(robot, Terrain.generate(SMALL_RUGOSE), WorldSettings()) as world:
        calls, call = [], world._call

        def counted(name, *args, **kwargs):
            calls.append(name)
            return call(name, *args, **kwargs)

        world._call = counted
        lowest = []
        for _ in range(300):
            sample = gait.sample(world.time)
            world.command(sample.positions, sample.velocities)
            world.step(4)
            calls.clear()
            lowest.append(world.lowest_up_z())
            assert "getLinkStates" not in calls
            assert 0.0 < lowest[-1] <= min(world.module_up_z()) + 0.02
        assert min(lowest) < 0.99   # the blocks tilt it: the bound is not trivially 1
        world._p.resetBasePositionAndOrientation(world._body, (0.0, 0.0, 0.3),
                                                 (math.sin(0.7), 0.0, 0.0, math.cos(0.7)),
                                                 physicsClientId=world._client)
        world.step(1)
        calls.clear()
        assert world.lowest_up_z() == min(world.module_up_z()) and "getLinkStates" in calls


def test_the_lowest_up_z_counts_each_body_pitch_ahead_of_a_module():
    """Head level, the two body pitches bent the same way: the tail module is tilted by
    their sum, and the bound says so."""
    robot = load_robot(3)
    with World(robot, FLAT, WorldSettings()) as world:
        p, body, client = world._p, world._body, world._client
        p.resetBasePositionAndOrientation(body, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0),
                                          physicsClientId=client)
        joints = {p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                  for j in range(p.getNumJoints(body, physicsClientId=client))}
        for name in robot.pitch_joint_names:
            p.resetJointState(body, joints[name], 0.45, physicsClientId=client)
        targets = [0.45 if name in robot.pitch_joint_names else 0.0
                   for name in robot.joint_names]
        world.command(targets, [0.0] * len(targets))
        world.step(1)   # in the air, falling
        tail = world.module_up_z()[-1]
        assert tail == pytest.approx(math.cos(0.9), abs=0.01)
        assert world.lowest_up_z() == pytest.approx(tail, abs=0.01)
