"""Gait math: the equations of mt_gait.gait (written out here, independently of the code),
periodicity, duty factor, alternation, the vertical wave, ramps, direction, N-invariance."""
import math
from dataclasses import replace

import numpy as np
import pytest

from mt_gait.gait import Gait, GaitParams, GaitRunner, check_gait_params
from mt_robot.contract.description import load_robot

ROBOT = load_robot(6)


def contact_fractions(gait, samples=10000):
    """Fraction of one period each leg spends in stance, sampled every tau / samples."""
    t = np.linspace(0, gait.params.period, samples, endpoint=False)
    return np.mean([gait.sample(x).contacts for x in t], axis=0)


def test_periodic():
    gait = Gait(ROBOT, GaitParams(period=1.7))
    for t in (0.0, 0.31, 1.23):
        a, b = gait.sample(t), gait.sample(t + 3 * 1.7)
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
        np.testing.assert_array_equal(a.contacts, b.contacts)


@pytest.mark.parametrize("duty", [0.3, 0.5, 0.7])
def test_duty_factor_exact_to_one_percent_of_the_period(duty):
    gait = Gait(ROBOT, GaitParams(duty_factor=duty))
    assert np.all(np.abs(contact_fractions(gait) - duty) < 0.01)


def test_stance_means_leg_down():
    gait = Gait(ROBOT, GaitParams())
    lift = [ROBOT.joint_names.index(n) for n in ROBOT.lift_joint_names]
    for t in np.linspace(0, 2.0, 400):
        sample = gait.sample(t)
        down = np.isclose(sample.positions[lift], 0.0)
        assert np.all(down[sample.contacts])
        assert np.all(sample.positions[lift][~sample.contacts] >= 0.0)
    highest = max(np.max(gait.sample(t).positions[lift]) for t in np.linspace(0, 2.0, 2001))
    assert highest == pytest.approx(GaitParams().lift_amplitude, rel=1e-4)


def test_left_and_right_alternate():
    gait = Gait(ROBOT, GaitParams(duty_factor=0.5))
    t = np.linspace(0, 2.0, 800, endpoint=False)
    contacts = np.array([gait.sample(x).contacts for x in t])
    # exactly one leg of each module is down at any time with D = 0.5
    assert np.all(contacts[:, 0::2] != contacts[:, 1::2])
    phases = gait.leg_phases(0.37)
    np.testing.assert_allclose(np.mod(phases[1::2] - phases[0::2], 2 * math.pi), math.pi)


def _indices(names):
    return [ROBOT.joint_names.index(n) for n in names]


TIMES = np.linspace(0.0, 4.0, 97)


def test_body_wave_travels_from_head_to_tail():
    """theta_j(t) = A_b sin(omega t - j dphi): joint j repeats joint 0 delayed by
    j dphi / omega (d = +1), so the crest runs head to tail."""
    params = GaitParams(body_amplitude=0.3, phase_lag=0.7, period=2.0)
    gait, omega = Gait(ROBOT, params), 2 * math.pi / 2.0
    yaw = _indices(ROBOT.yaw_joint_names)
    for t in TIMES:
        positions = gait.sample(t).positions[yaw]
        expected = [0.3 * math.sin(omega * t - j * 0.7) for j in range(len(yaw))]
        np.testing.assert_allclose(positions, expected, atol=1e-12)
        delayed = [gait.sample(t - j * 0.7 / omega).positions[yaw[0]] for j in range(len(yaw))]
        np.testing.assert_allclose(positions, delayed, atol=1e-12)


def test_each_side_steps_against_the_body_wave():
    """Leg (i, s) is in stance while (omega t - i dphi + phi_0 + s pi) mod 2 pi < 2 pi D,
    s = 0 left, 1 right: left and right legs of a module are swapped half a period."""
    params = GaitParams(phase_lag=0.9, duty_factor=0.5, leg_phase_offset=math.pi)
    gait, omega = Gait(ROBOT, params), math.pi
    for t in TIMES:
        contacts = gait.sample(t).contacts
        for i in range(ROBOT.n_modules):
            for s, side in enumerate(("left", "right")):
                phase = (omega * t - i * 0.9 + math.pi + s * math.pi) % (2 * math.pi)
                assert contacts[ROBOT.leg_names.index(f"leg_{i}_{side}")] == \
                    (phase < math.pi), (t, i, side)


def test_vertical_wave_follows_its_equation():
    """beta_j(t) = A_v sin(2 (omega t - j dphi) + phi_v) on the pitch joints; the bac
    schedule stays D tau."""
    params = GaitParams(vertical_amplitude=0.25, vertical_phase=0.4, phase_lag=0.6)
    gait, omega = Gait(ROBOT, params), math.pi
    pitch = _indices(ROBOT.pitch_joint_names)
    plain = Gait(ROBOT, GaitParams(phase_lag=0.6))
    for t in TIMES:
        sample = gait.sample(t)
        expected = [0.25 * math.sin(2 * (omega * t - j * 0.6) + 0.4) for j in range(len(pitch))]
        np.testing.assert_allclose(sample.positions[pitch], expected, atol=1e-12)
        np.testing.assert_array_equal(sample.contacts, plain.sample(t).contacts)
    assert gait.bac_duration == plain.bac_duration == pytest.approx(0.5 * 2.0)


def test_open_loop_gait_holds_the_pitch_joints_straight():
    pitch = _indices(ROBOT.pitch_joint_names)
    gait = Gait(ROBOT, GaitParams())
    assert all(np.all(gait.sample(t).positions[pitch] == 0.0) for t in TIMES)


def test_backward_reverses_the_body_wave():
    forward = Gait(ROBOT, GaitParams(direction=1))
    backward = Gait(ROBOT, GaitParams(direction=-1))
    body = _indices(ROBOT.yaw_joint_names)
    for t in (0.1, 0.7, 1.3):
        np.testing.assert_allclose(backward.sample(t).positions[body],
                                   forward.sample(-t).positions[body], atol=1e-12)
    # the wave crest moves head -> tail forward, tail -> head backward
    def crest_speed(gait):
        dt = 1e-3
        a, b = (gait.sample(x).positions[body] for x in (0.5, 0.5 + dt))
        slope = np.gradient(a)
        return -np.mean((b - a) / dt / np.where(np.abs(slope) > 1e-3, slope, np.nan),
                        where=~np.isnan(slope))
    assert np.sign(crest_speed(forward)) != np.sign(crest_speed(backward))


def test_velocities_are_the_time_derivative():
    gait = Gait(ROBOT, GaitParams(vertical_amplitude=0.3))
    dt = 1e-6
    for t in (0.13, 0.77, 1.51):
        numeric = (gait.sample(t + dt).positions - gait.sample(t - dt).positions) / (2 * dt)
        np.testing.assert_allclose(gait.sample(t).velocities, numeric, atol=1e-4)


def test_fixed_phase_lag_keeps_each_module_motion_independent_of_n():
    params = GaitParams(phase_lag=0.8)
    small, large = Gait(load_robot(3), params), Gait(load_robot(8), params)
    for t in (0.2, 0.9):
        np.testing.assert_allclose(small.sample(t).positions[:6],
                                   large.sample(t).positions[:6])
    assert Gait(load_robot(4), replace(params, body_waves=1.0)).phase_lag == \
        pytest.approx(2 * math.pi / 4)


def max_step(runner, t0, t1, dt=0.001):
    """Largest setpoint change between consecutive samples, per second of clock."""
    times = np.arange(t0, t1, dt)
    positions = np.array([runner.sample(t).positions for t in times])
    return np.max(np.abs(np.diff(positions, axis=0))) / dt


def test_ramps_have_no_jump():
    runner = GaitRunner(ROBOT, GaitParams(ramp_time=0.5))
    np.testing.assert_array_equal(runner.sample(0.0).positions, 0.0)
    runner.start(1.0)
    runner.stop(3.2)
    limit = max(GaitParams().body_amplitude, GaitParams().lift_amplitude) * 40
    assert max_step(runner, 0.9, 4.0) < limit
    assert not runner.active(3.8)
    np.testing.assert_array_equal(runner.sample(3.8).positions, 0.0)
    assert runner.sample(3.8).contacts.all()


def test_stop_during_start_ramp_has_no_jump():
    runner = GaitRunner(ROBOT, GaitParams(ramp_time=1.0))
    runner.start(0.0)
    runner.stop(0.4)
    assert max_step(runner, 0.0, 1.6) < 20.0


@pytest.mark.parametrize("at", [0.5, 3.0, 12.0], ids=["start ramp", "walking", "stopped"])
def test_a_new_ramp_time_leaves_the_ramp_it_finds_alone(at):
    """A start or stop ramp runs over the ramp_time in force when it began: a new one
    rescaled it, jumping the setpoints (walking: the envelope fell from 1 to 0.22) and
    waking a gait that had stopped."""
    runner = GaitRunner(ROBOT, GaitParams(ramp_time=1.0))
    runner.start(0.0)
    if at > 10.0:
        runner.stop(10.0)
    runner.set_params(at, replace(runner.params, ramp_time=10.0))
    assert max_step(runner, at - 0.1, at + 2.0) < 20.0
    assert runner.active(at + 1.0) == (at < 10.0)
    assert not runner.active(at) or runner._envelope(at + 1.0) == (1.0, 0.0)


def test_fades_counts_the_cross_fades_under_way():
    runner = GaitRunner(ROBOT, GaitParams(ramp_time=1.0))
    assert runner.fades(0.0) == 0
    runner.start(0.0)
    for k, t in enumerate((2.0, 2.3, 2.6)):
        runner.set_params(t, replace(runner.params, body_amplitude=0.3 + 0.01 * k))
    assert (runner.fades(2.7), runner.fades(3.1), runner.fades(3.7)) == (3, 2, 0)


def test_live_change_cross_fades():
    runner = GaitRunner(ROBOT, GaitParams(ramp_time=0.5))
    runner.start(0.0)
    runner.set_params(2.0, replace(runner.params, period=1.0, body_amplitude=0.6))
    runner.set_params(2.2, replace(runner.params, lift_amplitude=0.8))  # mid-blend
    assert max_step(runner, 1.9, 3.5) < 40.0
    steady = Gait(ROBOT, runner.params).sample(5.0 - 0.0)
    np.testing.assert_allclose(runner.sample(5.0).positions, steady.positions)


def test_phase_comes_from_the_clock_not_from_ticks():
    runner = GaitRunner(ROBOT, GaitParams())
    runner.start(10.0)
    late = runner.sample(14.25)
    runner2 = GaitRunner(ROBOT, GaitParams())
    runner2.start(10.0)
    for t in np.arange(10.0, 14.25, 0.01):
        runner2.sample(t)
    np.testing.assert_allclose(runner2.sample(14.25).positions, late.positions)


@pytest.mark.parametrize("change, message", [
    (dict(body_amplitude=1.0), "body_amplitude: 1.0 rad exceeds"),
    (dict(lift_amplitude=1.3), "lift_amplitude: 1.3 rad exceeds"),
    (dict(vertical_amplitude=0.7), "vertical_amplitude: 0.7 rad exceeds the body pitch joint"),
    (dict(direction=0), r"direction = 0 is not allowed; expected one of \[-1, 1\]"),
])
def test_parameters_beyond_the_robot_are_rejected(change, message):
    with pytest.raises(ValueError, match=message):
        check_gait_params(replace(GaitParams(), **change), ROBOT)
