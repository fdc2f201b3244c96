"""The open-loop centipede gait as a pure function of time (numpy, no rclpy).

Equations (symbols as in README.md, "Gait"): with period tau, omega = 2 pi / tau, direction
d = +1 (forward) or -1 (backward), and the gait phase psi(t) = d omega t,

* body yaw joint j (module j to j+1), a lateral wave travelling from head to tail::

      theta_j(t) = A_b sin(psi - j dphi)

* leg of module i on side s (s = 0 left, 1 right) has the leg phase::

      phi_is(t) = (psi - i dphi + phi_0 + s pi) mod 2 pi

  and is in stance (lowered, one basic active contact) while ``phi_is in [0, 2 pi D)``: a
  bac of duration ``D tau``. Left and right legs of a module alternate (half a period
  apart).
* body pitch joint j, the vertical body wave of the contact-modulation (CM) gait::

      beta_j(t) = A_v sin(2 (psi - j dphi) + phi_v)

  at twice the stepping frequency, because each module's two legs change over twice per
  period (phase 0 and pi): bending the body there lifts the modules whose legs are about to
  lift off or have just touched down, so their bacs are shortened by the body itself while
  the intended schedule stays ``D tau`` (docs/sim.md, "Contact modulation", gives the
  measured effect and how phi_v was chosen). A_v = 0 is the plain open-loop gait.
* during swing the lift joint follows a raised cosine, zero with zero slope at touch-down
  and lift-off::

      q_lift = A_l (1 - cos 2 pi u) / 2,   u = (phi_is - phi_end) / (2 pi - stance width)

Backward (d = -1) is the forward gait played backward in time, so the body wave travels
from tail to head. With a fixed inter-module phase lag dphi every module repeats the same
motion, delayed by dphi per module, so the thrust profile of one module does not depend on
N. Alternatively ``body_waves`` k > 0 sets dphi = 2 pi k / N.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from mt_robot.common import checks
from mt_robot.contract.description import RobotDescription

TWO_PI = 2.0 * math.pi
#: The gait's directions d: backward, forward.
DIRECTIONS = (-1, 1)


@dataclass(frozen=True)
class GaitParams:
    """Gait parameters in SI units (REP-103); see the module docstring for their roles."""

    period: float = 2.0             # tau, s
    body_amplitude: float = 0.35    # A_b, rad
    phase_lag: float = math.pi / 2  # dphi, rad between consecutive modules
    body_waves: float = 0.0         # k; > 0 overrides phase_lag with 2 pi k / N
    duty_factor: float = 0.5        # D, fraction of the period in stance
    lift_amplitude: float = 0.8     # A_l, rad at mid-swing
    vertical_amplitude: float = 0.0  # A_v, rad: the CM gait's vertical body wave
    vertical_phase: float = math.pi  # phi_v, rad: its phase against the stepping
    direction: int = 1              # d, +1 forward, -1 backward
    leg_phase_offset: float = math.pi  # phi_0, rad between body wave and stepping
    ramp_time: float = 1.0          # s, blend from/to the neutral pose and between gaits

    def as_dict(self) -> dict:
        """The parameters as a plain dict (for JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class GaitSample:
    """Setpoints at one instant: joint positions (rad) and velocities (rad/s) in the robot
    description's joint order, and the intended contacts (bac schedule X^m) in leg order."""

    positions: np.ndarray
    velocities: np.ndarray
    contacts: np.ndarray


class Gait:
    """The steady-state gait of ``params`` for ``robot``; :meth:`sample` evaluates it."""

    def __init__(self, robot: RobotDescription, params: GaitParams):
        self.robot = robot
        self.params = params
        n = robot.n_modules
        self.phase_lag = TWO_PI * params.body_waves / n if params.body_waves > 0 \
            else params.phase_lag
        index = {name: k for k, name in enumerate(robot.joint_names)}
        modules = np.repeat(np.arange(n), 2)
        sides = np.tile([0.0, 1.0], n)
        self._leg_phase0 = -modules * self.phase_lag + params.leg_phase_offset + sides * math.pi
        self.stance_end = TWO_PI * params.duty_factor
        swing_rate = TWO_PI / (TWO_PI - self.stance_end)
        # sample() works in plain floats: for a few dozen joints numpy's per-call cost is
        # most of the work (36 against 15 us for N = 8), and the node ticks at up to 500 Hz
        self._body_terms = [(index[name], -k * self.phase_lag)
                            for k, name in enumerate(robot.yaw_joint_names)]
        self._pitch_terms = [] if params.vertical_amplitude == 0.0 else [
            (index[name], 2.0 * -k * self.phase_lag + params.vertical_phase)
            for k, name in enumerate(robot.pitch_joint_names)]
        self._lift_terms = [(index[name], float(phase0))
                            for name, phase0 in zip(robot.lift_joint_names, self._leg_phase0)]
        self._body_gains = (params.body_amplitude, params.body_amplitude * self.omega)
        self._pitch_gains = (params.vertical_amplitude,
                             2.0 * params.vertical_amplitude * self.omega)
        self._lift_gains = (0.5 * params.lift_amplitude,
                            0.5 * params.lift_amplitude * self.omega * swing_rate, swing_rate)

    @property
    def omega(self) -> float:
        """Signed angular gait frequency d * 2 pi / tau in rad/s."""
        return self.params.direction * TWO_PI / self.params.period

    @property
    def bac_duration(self) -> float:
        """Intended duration tau_bac of every bac in seconds: D tau."""
        return self.params.duty_factor * self.params.period

    def leg_phases(self, t: float) -> np.ndarray:
        """Leg phases phi_is in [0, 2 pi), in leg order."""
        return np.mod(self.omega * t + self._leg_phase0, TWO_PI)

    def sample(self, t: float) -> GaitSample:
        """Setpoints and intended contacts at gait time ``t`` (s since the gait's origin)."""
        n_joints = len(self.robot.joints)
        positions, velocities, contacts = [0.0] * n_joints, [0.0] * n_joints, []
        wt = self.omega * t
        amplitude, rate = self._body_gains
        for j, phase0 in self._body_terms:
            phase = wt + phase0
            positions[j] = amplitude * math.sin(phase)
            velocities[j] = rate * math.cos(phase)
        amplitude, rate = self._pitch_gains
        for j, phase0 in self._pitch_terms:
            phase = 2.0 * wt + phase0
            positions[j] = amplitude * math.sin(phase)
            velocities[j] = rate * math.cos(phase)
        lift, lift_rate, swing_rate = self._lift_gains
        end = self.stance_end
        for j, phase0 in self._lift_terms:
            phase = (wt + phase0) % TWO_PI
            stance = phase < end
            contacts.append(stance)
            if not stance:  # raised cosine over the swing, angle 0 at lift-off
                angle = ((phase - end) % TWO_PI) * swing_rate
                positions[j] = lift * (1.0 - math.cos(angle))
                velocities[j] = lift_rate * math.sin(angle)
        return GaitSample(np.array(positions), np.array(velocities), np.array(contacts))


def smoothstep(x: float) -> tuple[float, float]:
    """C1 blend weight 3x^2 - 2x^3 on [0, 1] and its derivative with respect to x."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


class _Blend:
    """A cross-fade from ``old`` to ``new`` starting at gait time ``start``; sampled like a
    :class:`Gait`. Intended contacts switch to the new gait's halfway through."""

    def __init__(self, old, new: Gait, start: float, duration: float):
        self.old, self.new, self.start, self.duration = old, new, start, duration

    def done(self, gait_time: float) -> bool:
        return gait_time >= self.start + self.duration

    def sample(self, gait_time: float) -> GaitSample:
        if self.done(gait_time):
            return self.new.sample(gait_time)
        w, dw = smoothstep((gait_time - self.start) / self.duration)
        a, b = self.old.sample(gait_time), self.new.sample(gait_time)
        return GaitSample(
            (1 - w) * a.positions + w * b.positions,
            (1 - w) * a.velocities + w * b.velocities
            + dw / self.duration * (b.positions - a.positions),
            a.contacts if w < 0.5 else b.contacts)


class GaitRunner:
    """Starts, stops and re-parametrizes a gait without setpoint jumps.

    Times are the caller's clock in seconds (the node passes its ROS clock, so sim time
    works). The gait's phase origin is the start time, so a late evaluation never shifts
    the gait. Start and stop scale the gait from / back to the neutral pose (every leg down,
    body straight) with a C1 ramp over ``ramp_time``; a parameter change while active
    cross-fades from the old gait to the new one over the new ``ramp_time``.
    """

    def __init__(self, robot: RobotDescription, params: GaitParams):
        self.robot = robot
        self._gait = Gait(robot, params)
        self._steady: Gait | _Blend = self._gait  # what the envelope scales
        self._origin: float | None = None         # clock time of the gait's phase zero
        self._ramp_from = 0.0                     # envelope value when the last ramp began
        self._ramp_start = 0.0
        self._ramp_time = params.ramp_time        # its duration: ramp_time when it began
        self._running = False

    @property
    def params(self) -> GaitParams:
        return self._gait.params

    @property
    def gait(self) -> Gait:
        """The gait in force (the target of any ongoing cross-fade)."""
        return self._gait

    @property
    def start_time(self) -> float | None:
        """Clock time of the gait's phase zero (its last start from rest), None before."""
        return self._origin

    @property
    def running(self) -> bool:
        """True from :meth:`start` until :meth:`stop`."""
        return self._running

    def parameters_document(self) -> dict:
        """What gait_node latches on ``gait_parameters`` (JSON-ready): every gait parameter
        in force, the effective phase lag, the bac duration, whether it runs and since when,
        and the robot's names, so a bag is self-describing."""
        robot = self.robot
        return {**self.params.as_dict(), "n_modules": robot.n_modules,
                "phase_lag_effective": self.gait.phase_lag,
                "bac_duration": self.gait.bac_duration, "running": self.running,
                "start_time": self.start_time, "joint_names": robot.joint_names,
                "leg_names": robot.leg_names}

    def active(self, t: float) -> bool:
        """True while the gait moves the robot: running, or ramping down after a stop."""
        return self._running or (self._origin is not None and self._envelope(t)[0] > 0.0)

    def start(self, t: float) -> bool:
        """Start the gait at time ``t``; returns False if it was already running."""
        if self._running:
            return False
        if not self.active(t):
            self._origin, self._steady = t, self._gait
        self._begin_ramp(t, running=True)
        return True

    def stop(self, t: float) -> bool:
        """Ramp back to the neutral pose from time ``t``; False if it was not running."""
        if not self._running:
            return False
        self._begin_ramp(t, running=False)
        return True

    def set_params(self, t: float, params: GaitParams) -> None:
        """Switch to ``params`` at time ``t``, cross-fading while the gait is active."""
        self._gait = Gait(self.robot, params)
        if not self.active(t):
            self._steady = self._gait
            return
        gait_time = t - self._origin
        old = self._steady.new if isinstance(self._steady, _Blend) \
            and self._steady.done(gait_time) else self._steady
        self._steady = _Blend(old, self._gait, gait_time, params.ramp_time) \
            if params.ramp_time > 0 else self._gait

    def fades(self, t: float) -> int:
        """Cross-fades under way at clock time ``t``: each change made before the last one's
        fade ended blends over it, and a sample evaluates every gait of the chain."""
        if self._origin is None:
            return 0
        count, blend, gait_time = 0, self._steady, t - self._origin
        while isinstance(blend, _Blend):
            count += not blend.done(gait_time)
            blend = blend.old
        return count

    def sample(self, t: float) -> GaitSample:
        """Setpoints and intended contacts at clock time ``t``."""
        if not self.active(t):
            n_joints, n_legs = len(self.robot.joints), 2 * self.robot.n_modules
            return GaitSample(np.zeros(n_joints), np.zeros(n_joints), np.ones(n_legs, bool))
        steady = self._steady.sample(t - self._origin)
        e, de = self._envelope(t)
        if e == 1.0 and de == 0.0:  # the steady gait, most of the time
            return steady
        return GaitSample(e * steady.positions, e * steady.velocities + de * steady.positions,
                          steady.contacts)

    def _begin_ramp(self, t: float, running: bool) -> None:
        self._ramp_from, self._ramp_start = self._envelope(t)[0], t
        self._ramp_time, self._running = self.params.ramp_time, running

    def _envelope(self, t: float) -> tuple[float, float]:
        """Envelope e(t) in [0, 1] scaling the gait, and de/dt, of the last start or stop
        over the ramp_time in force when it began (a later ramp_time applies to the next:
        rescaling a ramp under way, or one done, would jump the setpoints)."""
        ramp = self._ramp_time
        target = 1.0 if self._running else 0.0
        if ramp <= 0.0:
            return target, 0.0
        w, dw = smoothstep((t - self._ramp_start) / ramp)
        return (self._ramp_from + (target - self._ramp_from) * w,
                (target - self._ramp_from) * dw / ramp)


def check_gait_params(params: GaitParams, robot: RobotDescription) -> None:
    """Reject parameters the robot cannot follow, and a direction other than +-1 (the node's
    descriptors hold the other single-parameter ranges; an in-process trial, which has no
    descriptors, gets its values from a spec checked against them); ValueError names
    parameter, value and limit.
    """
    for name, kind, value in (("body_amplitude", "yaw", params.body_amplitude),
                              ("vertical_amplitude", "pitch", params.vertical_amplitude)):
        limit = min((min(j.upper, -j.lower) for j in robot.joints if j.kind == kind),
                    default=math.inf)
        if value > limit:
            raise ValueError(f"{name}: {value} rad exceeds the body {kind} joint limit "
                             f"{limit} rad")
    if params.lift_amplitude > robot.leg.lift_upper:
        raise ValueError(f"lift_amplitude: {params.lift_amplitude} rad exceeds the lift "
                         f"joint limit {robot.leg.lift_upper} rad")
    checks.one_of(DIRECTIONS).check("direction", params.direction)
