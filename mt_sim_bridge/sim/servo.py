"""The MIT-mode motor law applied to simulated joints, stably (numpy only, no pybullet).

A motor in MIT mode produces ``tau = kp (p_des - p) + kd (v_des - v) + tau_ff``, limited to
its peak torque. Applied explicitly at a physics step ``dt`` this diverges as soon as
``kd dt / I`` or ``kp dt^2 / I`` grows past about 2, and the legs of this small robot have
``I`` near 1e-4 kg*m^2 about their hips: the driver's default kd = 0.5 N*m*s/rad at 240 Hz
gives ``kd dt / I`` of about 20.

So the law is evaluated at the *end* of the step (Tan, Liu and Turk, "Stable
proportional-derivative controllers", IEEE CG&A 2011). With ``G = dt (M + dt^2 Kp +
dt Kd)^-1`` over the actuated joints (``M`` the joint-space mass matrix of the whole
floating-base robot, ``Kp``, ``Kd`` diagonal) and ``f`` the load on the joints from
everything else (gravity, contacts, the passive knees), the step's velocity change and the
torque it takes are::

    dv  = G (Kp (p_des - p - dt v) + Kd (v_des - v) + tau_ff + f)
    tau = Kp (p_des - p - dt (v + dv)) + Kd (v_des - v - dv) + tau_ff

``f`` is not known in advance; it is estimated from the last step, whose velocity change
the torques alone would have made ``G0 tau`` (``G0 = dt M^-1``): ``f = G0^-1 dv_measured -
tau_last`` (a disturbance observer). Without it a joint held against a load (a leg in
stance) would get only ``I / (I + dt kd + dt^2 kp)`` of its torque, about 4 % here; with it
the held torque converges to the motor's law in a few steps, and a free joint, whose load
is zero, is unaffected. With one free degree of freedom this is exactly the semi-implicit
integration of :class:`mt_sim_bridge.standins.plant.ServoPlant`.

The products and inverses are :mod:`mt_sim_bridge.sim.linalg`'s, not BLAS's, so a
servo-mode world takes the same steps on every CPU.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mt_sim_bridge.sim.linalg import inverse, matmul, matvec


@dataclass(frozen=True)
class ServoLaw:
    """The servo command of every actuated joint (arrays in description order): gains
    ``kp`` (N*m/rad) and ``kd`` (N*m*s/rad), targets ``position`` (rad) and ``velocity``
    (rad/s), feed-forward ``torque`` (N*m). A joint with all zeros is limp."""

    kp: np.ndarray
    kd: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray

    @classmethod
    def limp(cls, n: int) -> "ServoLaw":
        """No torque on any of ``n`` joints (motors at rest)."""
        return cls(*(np.zeros(n) for _ in range(5)))


class StableServo:
    """Step-by-step torques of a :class:`ServoLaw` on joints with peak torques ``t_max``
    over steps of ``dt`` (see the module docstring).

    Call :meth:`set_mass_matrix` whenever the configuration has changed enough, then
    :meth:`torques` once per physics step with the joints' state at its start. "Enough" is
    tight: the load estimate takes ``(G0^-1 G0_true - 1) tau_last`` for load, and once the
    true inverse inertia outgrows the matrix's by a factor near 1.5 (2 for one joint) the
    torques alternate in sign and grow every step (docs/sim.md).

    Matrix inverses are few: two per new mass matrix, one per change of gains.
    """

    def __init__(self, t_max: np.ndarray, dt: float):
        self.t_max = np.asarray(t_max, dtype=float)
        self.dt = dt
        n = len(self.t_max)
        self._free: np.ndarray | None = None        # G0 = dt M^-1 over the actuated joints
        self._free_inverse = np.zeros((n, n))      # G0^-1
        self._gain: np.ndarray | None = None       # G for the gains in _gains
        self._gains: tuple[np.ndarray, np.ndarray] | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # velocity, torque
        self.load = np.zeros(n)                    # f, N*m

    def set_mass_matrix(self, mass_matrix: np.ndarray, actuated: np.ndarray) -> None:
        """The joint-space mass matrix of the whole robot and the rows of the actuated
        joints in it (description order)."""
        rows = np.asarray(actuated)
        self._free = self.dt * inverse(mass_matrix)[np.ix_(rows, rows)]
        self._gains = None

    def torques(self, law: ServoLaw, position: np.ndarray,
                velocity: np.ndarray) -> np.ndarray:
        """The torques to apply over the next step, from the joints' ``position`` and
        ``velocity`` now."""
        if self._free is None:
            raise RuntimeError("set_mass_matrix() first")
        dt = self.dt
        if self._gains is None or not (np.array_equal(self._gains[0], law.kp)
                                       and np.array_equal(self._gains[1], law.kd)):
            self._update_gain(law.kp, law.kd, new_matrix=self._gains is None)
        if self._last is not None:
            last_velocity, last_torque = self._last
            self.load = matvec(self._free_inverse, velocity - last_velocity) - last_torque
        explicit = (law.kp * (law.position - position - dt * velocity)
                    + law.kd * (law.velocity - velocity) + law.torque)
        dv = matvec(self._gain, explicit + self.load)
        torque = np.clip(explicit - (dt * law.kp + law.kd) * dv, -self.t_max, self.t_max)
        self._last = (np.array(velocity, dtype=float), torque)
        return torque

    def _update_gain(self, kp: np.ndarray, kd: np.ndarray, new_matrix: bool) -> None:
        """``G = G0 (I + K G0 / dt)^-1`` with ``K = dt^2 Kp + dt Kd`` (the actuated block of
        ``dt (M + K)^-1``, by the Woodbury identity); with a new ``G0``, ``G0^-1`` too."""
        free = self._free
        system = np.eye(len(free)) + ((self.dt * kp + kd)[:, None] * free)
        if new_matrix:
            self._free_inverse = inverse(free)
        self._gain = matmul(free, inverse(system))
        self._gains = (kp.copy(), kd.copy())
