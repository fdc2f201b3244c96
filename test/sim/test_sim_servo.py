"""The MIT-mode motor law in the simulator: the stable step law and the world's servo mode."""
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

from mt_gait.gait import GaitParams, GaitRunner
from mt_sim_bridge.standins.plant import ServoPlant
from mt_robot.can.protocol import Command
from mt_robot.contract.description import load_robot
from mt_robot.contract.motors import load_motor_table
from mt_sim_bridge.sim.servo import ServoLaw, StableServo
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
from mt_sim_bridge.sim.world import World

DT = 1.0 / 240.0
LEG_INERTIA = 1e-4  # kg*m^2, about a leg's hip


def one_joint(kp, kd, target, torque=0.0, velocity=0.0):
    return ServoLaw(*(np.array([v], dtype=float) for v in (kp, kd, target, velocity, torque)))


def integrate(law, inertia, steps, t_max=100.0, stable=True, load=0.0, stop=np.inf):
    """An inertia under ``law`` and a constant ``load`` torque, blocked at ``stop`` rad:
    the stable step law, or the law applied explicitly. Rows: position, velocity, torque."""
    servo = StableServo(np.array([t_max]), DT)
    servo.set_mass_matrix(np.array([[inertia]]), np.array([0]))
    p, v, trace = np.zeros(1), np.zeros(1), []
    for _ in range(steps):
        if stable:
            tau = servo.torques(law, p, v)
        else:
            tau = np.clip(law.kp * (law.position - p) + law.kd * (law.velocity - v)
                          + law.torque, -t_max, t_max)
        v = v + DT * (tau + load) / inertia
        p = p + DT * v
        if p[0] >= stop:    # a rigid stop: the joint cannot pass it
            p, v = np.array([stop]), np.zeros(1)
        trace.append((p[0], v[0], tau[0]))
    return np.array(trace)


def test_one_joint_is_exactly_the_servo_plants_semi_implicit_step():
    motor = load_motor_table()["AK60-6"]
    command = Command(position=0.5, velocity=0.2, kp=20.0, kd=0.5, torque=0.1)
    # max_step a hair over DT: one plant step per sample despite rounding in k * DT
    plant = ServoPlant({"j": motor}, inertia=LEG_INERTIA, damping=0.0,
                       max_step=DT * (1 + 1e-6))
    plant.command("j", command, 0.0)
    law = one_joint(command.kp, command.kd, command.position, command.torque,
                    command.velocity)
    trace = integrate(law, LEG_INERTIA, 50, t_max=motor.t_max)
    for k, (p, v, tau) in enumerate(trace, start=1):
        sample = plant.sample("j", k * DT)
        assert sample.position == pytest.approx(p, abs=1e-12)
        assert sample.velocity == pytest.approx(v, abs=1e-9)
        assert sample.torque == pytest.approx(tau, abs=1e-9)


def test_many_joints_match_the_direct_formula_of_the_step():
    rng = np.random.default_rng(7)
    root = rng.normal(size=(9, 9))
    mass = root @ root.T * 1e-3 + np.eye(9) * 1e-4     # an SPD mass matrix, 9 DOF
    actuated = np.array([1, 2, 4, 5, 7])               # 4 unactuated, like base and knees
    law = ServoLaw(*(rng.uniform(0.1, 20.0, 5) if k < 2 else rng.normal(size=5)
                     for k in range(5)))
    position, velocity = rng.normal(size=5), rng.normal(size=5)
    servo = StableServo(np.full(5, 1e3), DT)
    servo.set_mass_matrix(mass, actuated)
    torque = servo.torques(law, position, velocity)
    system = mass.copy()
    system[actuated, actuated] += DT * DT * law.kp + DT * law.kd
    gain = DT * np.linalg.inv(system)[np.ix_(actuated, actuated)]
    explicit = (law.kp * (law.position - position - DT * velocity)
                + law.kd * (law.velocity - velocity) + law.torque)
    expected = explicit - (DT * law.kp + law.kd) * (gain @ explicit)
    np.testing.assert_allclose(torque, expected, rtol=1e-9, atol=1e-12)


def test_stable_where_the_explicit_law_diverges():
    law = one_joint(kp=20.0, kd=0.5, target=0.3)   # kd dt / I = 21
    explicit = integrate(law, LEG_INERTIA, 200, stable=False)
    stable = integrate(law, LEG_INERTIA, 480)
    assert np.max(np.abs(explicit[:, 1])) > 1e3            # rad/s: it blew up
    assert np.max(np.abs(stable[:, 1])) < 10.0
    assert stable[-1, 0] == pytest.approx(0.3, abs=1e-6)   # settles on the target


def test_a_joint_held_against_a_load_gets_the_motor_laws_torque():
    law = one_joint(kp=20.0, kd=0.5, target=0.3)
    blocked = integrate(law, LEG_INERTIA, 120, stop=0.1)    # an obstacle at 0.1 rad
    assert blocked[-1, 0] == 0.1
    # the load estimate closes on kp * error by a factor (dt kp + kd) dt / (I + dt^2 kp +
    # dt kd) = 0.96 per step here: 1 % left after half a second
    assert blocked[-1, 2] == pytest.approx(20.0 * (0.3 - 0.1), rel=0.01)
    loaded = integrate(law, LEG_INERTIA, 480, load=-1.0)    # a constant 1 N*m load
    assert loaded[-1, 0] == pytest.approx(0.3 - 1.0 / 20.0, abs=1e-6)     # kp's sag
    assert loaded[-1, 2] == pytest.approx(1.0, abs=1e-6)


def test_feed_forward_and_the_torque_limit():
    trace = integrate(one_joint(kp=0.0, kd=0.0, target=0.0, torque=2.0), 0.01, 10, t_max=0.5)
    assert np.all(trace[:, 2] == 0.5)                      # limited
    held = integrate(one_joint(kp=0.0, kd=0.0, target=0.0, torque=0.2), 0.01, 10)
    assert np.allclose(held[:, 2], 0.2)                    # no gains: pure feed-forward


def gait_laws(robot, seconds, kp=20.0, kd=0.5):
    runner = GaitRunner(robot, GaitParams())
    runner.start(0.0)
    n = len(robot.joints)
    for k in range(round(seconds / DT)):
        setpoint = runner.sample(k * DT)
        yield setpoint, ServoLaw(np.full(n, kp), np.full(n, kd), setpoint.positions,
                                 setpoint.velocities, np.zeros(n))


def walk_on_the_motor_law(n_modules, rugosity, seconds=6.0):
    """A robot walking ``seconds`` on the motor law: its final world, the joints' errors
    from their setpoints and torques after the first second (rows: steps), their speeds,
    the largest commanded speed and the head's x displacement."""
    robot = load_robot(n_modules)
    with World(robot, Terrain.generate(TerrainSpec(rugosity=rugosity))) as world:
        x0 = world.base_xy()[0]
        errors, torques, speeds, commanded = [], [], [], []
        for setpoint, law in gait_laws(robot, seconds):
            world.servo(law)
            world.step()
            sample = world.joint_sample()
            errors.append(sample.position - setpoint.positions)
            torques.append(sample.effort)
            speeds.append(np.abs(sample.velocity))
            commanded.append(np.max(np.abs(setpoint.velocities)))
        return (robot, np.array(errors[240:]), np.array(torques[240:]), np.array(speeds),
                max(commanded), world.base_xy()[0] - x0)


@pytest.mark.parametrize("n_modules", [3, 8])
def test_the_motor_law_tracks_the_gait_on_flat_ground(n_modules):
    *_, errors, _, _, _, advance = walk_on_the_motor_law(n_modules, 0.0)
    errors = np.abs(errors)
    assert np.median(errors) < 0.01 and np.percentile(errors, 95) < 0.06
    assert advance > 0.25


@pytest.mark.parametrize("n_modules", [3, 8])
def test_the_world_walks_on_the_motor_law_over_blocks(n_modules):
    robot, errors, torques, speeds, commanded, advance = walk_on_the_motor_law(n_modules,
                                                                               0.17)
    assert np.median(np.abs(errors)) < 0.01
    # over blocks a leg can carry much of the robot's weight: with kp = 20 N*m/rad its lift
    # joint sags by load / kp (N = 3 holds two lifts 0.2 rad low under 4.4 N*m for 0.8 s,
    # so 5 % of its errors exceed 0.06 rad). A joint that lags that far is held against a
    # load by its motor, not let go: the torque pushes back towards the setpoint.
    lagging = np.abs(errors) > 0.06
    assert np.mean(np.sign(torques[lagging]) == -np.sign(errors[lagging])) > 0.95
    # nothing blew up: a light leg whose foot slips off a block edge kicks to tens of
    # rad/s for a step (its load estimate lags a step), rarely, and nothing more (measured:
    # 0.35 % of the samples above 3 times the commanded speed, 64 rad/s at most, N = 3)
    assert np.mean(speeds > 3 * commanded) < 0.01 and speeds.max() < 100.0
    # it walks forward, as fast as in position control (a reversed wave creeps 0.07 m)
    assert advance > 0.25
    efforts = np.array([j.effort for j in robot.joints])
    assert np.all(np.abs(torques) <= efforts + 1e-9)
    assert np.any(np.abs(torques[-1]) > 0.01)


def test_limp_motors_let_the_legs_splay_and_position_control_takes_over_again():
    robot = load_robot(3)
    n = len(robot.joints)
    legs = [k for k, joint in enumerate(robot.joints) if joint.kind == "lift"]
    # (the weight of a standing robot splays its sprawled legs further; held, they stay)
    with World(robot, Terrain.generate(TerrainSpec())) as world:
        world.servo(ServoLaw(np.full(n, 20.0), np.full(n, 0.5), *(np.zeros(n),) * 3))
        world.step(240)
        assert np.all(np.abs(world.joint_sample().position[legs]) < 0.01)   # held upright
        world.servo(ServoLaw.limp(n))
        world.step(240)
        sample = world.joint_sample()
        assert np.all(sample.effort == 0.0)
        assert np.all(sample.position[legs] > 0.05)   # the weight splays them outward
        world.command(np.zeros(n))
        world.step(480)
        assert np.all(np.abs(world.joint_sample().position) < 0.02)


@pytest.mark.parametrize("field, value", [("kp", -1.0), ("kd", -0.1), ("position", np.nan),
                                          ("torque", np.inf)])
def test_bad_servo_laws_are_refused_and_the_old_one_stays(field, value):
    robot = load_robot(2)
    n = len(robot.joints)
    with World(robot, Terrain.generate(TerrainSpec())) as world:
        good = ServoLaw(np.full(n, 20.0), np.full(n, 0.5), np.full(n, 0.2), np.zeros(n),
                        np.zeros(n))
        world.servo(good)
        values = {name: getattr(good, name).copy() for name in ServoLaw.__dataclass_fields__}
        values[field][0] = value
        with pytest.raises(ValueError, match="servo"):
            world.servo(ServoLaw(**values))
        with pytest.raises(ValueError, match="servo"):
            world.servo(ServoLaw(*(np.zeros(n + 1) for _ in range(5))))
        world.step(240)
        assert np.allclose(world.joint_sample().position, 0.2, atol=0.02)


# Prints, as hex, numpy's own inverse of a fixed matrix (BLAS's bits) and a servo-mode
# world's joint positions and base pose after 2 s of walking over blocks (the world's).
SERVO_WORLD_BITS = """
import numpy as np
from mt_gait.gait import GaitParams, GaitRunner
from mt_robot.contract.description import load_robot
from mt_sim_bridge.sim.servo import ServoLaw
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
from mt_sim_bridge.sim.world import World
matrix = np.random.default_rng(1).standard_normal((40, 40)) + 40 * np.eye(40)
print("blas", np.linalg.inv(matrix).tobytes().hex())
robot = load_robot(3)
n = len(robot.joints)
runner = GaitRunner(robot, GaitParams())
runner.start(0.0)
with World(robot, Terrain.generate(TerrainSpec(rugosity=0.17))) as world:
    for k in range(480):
        setpoint = runner.sample(k / 240.0)
        world.servo(ServoLaw(np.full(n, 20.0), np.full(n, 0.5), setpoint.positions,
                             setpoint.velocities, np.zeros(n)))
        world.step()
    state = world.base_state()
    print("world", np.concatenate([world.joint_sample().position, state.position,
                                   state.orientation]).tobytes().hex())
"""


@pytest.mark.ros   # starts processes
@pytest.mark.skipif(platform.machine() != "x86_64",
                    reason="the check chooses among OpenBLAS's x86-64 kernels")
def test_a_servo_world_takes_the_same_steps_whichever_blas_kernel_runs():
    """OpenBLAS picks its kernels for the CPU (OPENBLAS_CORETYPE overrides it); the servo
    law's algebra is numpy's own, so the world's steps must not depend on the choice."""
    bits = {}
    for kernel in ("Haswell", "Sandybridge"):
        done = subprocess.run([sys.executable, "-c", SERVO_WORLD_BITS], capture_output=True,
                              text=True, timeout=120,
                              env={**os.environ, "OPENBLAS_CORETYPE": kernel})
        assert done.returncode == 0, done.stderr
        bits[kernel] = dict(line.split() for line in done.stdout.splitlines()
                            if line.startswith(("blas ", "world ")))
    # the check has teeth: numpy's BLAS itself gives other bits with the two kernels
    assert bits["Haswell"]["blas"] != bits["Sandybridge"]["blas"]
    assert bits["Haswell"]["world"] == bits["Sandybridge"]["world"]
