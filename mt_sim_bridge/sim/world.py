"""The pybullet world: the robot on block terrain (pybullet DIRECT, no rclpy).

One :class:`World` owns one private pybullet client. It is built in a fixed order (solver
settings, terrain blocks, robot) from a :class:`~mt_robot.contract.description.RobotDescription`, a
:class:`~mt_sim_bridge.sim.terrain.Terrain` and :class:`WorldSettings`, so the same inputs and
the same sequence of :meth:`World.command` / :meth:`World.step` calls give the same
trajectory bit for bit.

Physics, in brief (docs/sim.md has the details):

* **Time step** fixed (default 1/240 s), no sub-steps, solver settings frozen in
  :data:`SOLVER`; gravity -9.81 m/s^2 along z. Every setting is applied explicitly, so a
  change of pybullet's defaults cannot change a trajectory silently.
* **Terrain**: one static box per block, all sharing one collision shape (a heightfield
  would be triangulated and turn block edges into ramps), on a floor plane 5 cm below the
  lowest block top that reaches beyond the terrain's edges. The blocks are put to sleep:
  static bodies never move, and pybullet otherwise updates each one every step.
* **Actuated joints** (lift, body yaw): pybullet position control with the torque limit of
  each joint's actuator model (``Joint.effort``). pybullet's position gain is the fraction of
  the position error removed per step, so it is set to ``time_step / tracking_time_constant``
  (the same first-order tracking in seconds whatever the step); the velocity gain is 1 (the
  commanded velocity is fed forward).
  Or, for emulated MIT-mode actuators, torque control: :meth:`World.servo` sets each
  joint's motor law ``kp (p_des - p) + kd (v_des - v) + tau_ff``, which every step applies
  stably through the robot's mass matrix (:mod:`mt_sim_bridge.sim.servo`).
* **Passive knees** (directional compliance): the default velocity motor is disabled and a
  spring torque ``-k q - c dq/dt`` (``k`` = ``leg.compliance_stiffness``, ``c`` =
  ``knee_damping``) is applied every step; the joint limits ``[0, compliance_upper]`` make the
  knee rigid when the foot pushes backward and compliant when an obstacle pushes it back.
* **Friction**: the robot's links get ``friction`` and the blocks 1.0; Bullet multiplies the
  two, so ``friction`` is the Coulomb coefficient of every robot-terrain contact.
  Restitution, rolling and spinning friction and pybullet's default body damping are 0.
* **Contacts**: the summed normal force of each foot link (lower leg and foot) on the
  terrain, with a hysteresis: a leg goes into contact above ``contact_on_force`` and out of
  it below ``contact_off_force``. Sampled at the end of each :meth:`World.step` call.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from mt_robot.common import checks
from mt_robot.contract.description import RobotDescription
from mt_robot.contract.paramfile import SettingError
from mt_sim_bridge.sim.commands import all_finite
from mt_sim_bridge.sim.servo import ServoLaw, StableServo
from mt_sim_bridge.sim.terrain import Terrain

GRAVITY = 9.81  # m/s^2
DEFAULT_TIME_STEP = 1.0 / 240.0
# Height of the foot's lowest point above the pad when the robot is placed, m.
START_CLEARANCE = 0.001
# base_link's mass in the simulator's URDF, kg: pybullet takes a massless base for a fixed one.
ROOT_MASS = 1e-3
# Depth of every block below the lowest block top, m (the blocks are columns).
BLOCK_BASE_DEPTH = 0.05
# In servo mode, the mass matrix behind the stable motor law is refreshed as soon as an
# actuated joint has moved SERVO_MATRIX_MOVE rad from where it was computed, and at least
# every SERVO_MATRIX_PERIOD s (for the passive knees). A stale matrix makes the servo's load
# estimate oscillate once it is off by a factor of about 1.5 (mt_sim_bridge.sim.servo): with
# the period alone, a fast move (the driver catching up after a stall) took it to 1.76 and
# the CAN chain's robot blew up; with the move limit it stayed within 1.21. A refresh costs
# a fifth of a physics step plus three small matrix inverses; the gait needs one every 13
# steps or so (N = 3).
SERVO_MATRIX_MOVE = 0.1
SERVO_MATRIX_PERIOD = 0.2
# World.lowest_up_z reads the modules' link frames only at a tilt bound of this many rad or
# more: below it every module's up axis is at least 0.25 rad above the horizontal. The link
# frames pybullet keeps lag the joint readings by up to a step (15 mrad at most in nine
# trials of N = 3, 5 and 8 on R_g = 0.32), and the bound there reached 1.16 rad at most.
UPRIGHT_TILT = math.pi / 2 - 0.25
# World.pin_base's horizontal spring-damper on base_link (N/m, N s/m): stiff enough that the
# head of N = 3..8 moved at most 6 to 15 mm under the gait's thrust (prototype, docs/sim.md),
# critically damped for N = 3 (1.24 kg) and at 0.6 of critical for N = 8 (3.34 kg); applied
# from the state before each step, which is stable at these gains and the 1/240 s step.
PIN_STIFFNESS = 2000.0
PIN_DAMPING = 100.0

# Frozen pybullet solver settings (fixedTimeStep is added from WorldSettings). The values
# are pybullet 3.2's defaults for a multibody world except numSolverIterations and
# enableConeFriction, chosen for speed (docs/sim.md, "World physics"), and useSplitImpulse
# and erp, chosen so that the knees' joint limit holds: under split impulse a multibody
# limit gets no position correction (a limited pendulum pressed with 1 N m rested 0.117 rad
# past its stop), and at erp 0.2 a knee carrying load still crept past it (the default gait
# of N = 6 on R_g = 0.32: a knee more than 0.05 rad past in 53 % of the samples with split
# impulse, 34 % without it at erp 0.2, 4.9 % at erp 0.8; docs/sim.md, "The knees' hard stop").
SOLVER = {
    "numSubSteps": 0,
    "numSolverIterations": 20,
    "numNonContactInnerIterations": 1,
    "solverResidualThreshold": 1e-7,
    "useSplitImpulse": 0,
    "splitImpulsePenetrationThreshold": -0.04,
    "erp": 0.8,
    "contactERP": 0.08,
    "frictionERP": 0.2,
    "globalCFM": 0.0,
    "contactSlop": 1e-5,
    "warmStartingFactor": 0.1,
    "restitutionVelocityThreshold": 0.2,
    "enableConeFriction": 0,
    "deterministicOverlappingPairs": 1,
    "constraintSolverType": 1,   # pybullet.CONSTRAINT_SOLVER_LCP_SI, sequential impulse
    "minimumSolverIslandSize": 0,
    "enableFileCaching": 0,
}


@dataclass(frozen=True)
class WorldSettings:
    """Physics settings of a world (SI units)."""

    time_step: float = DEFAULT_TIME_STEP      # s
    friction: float = 1.0                     # Coulomb coefficient robot-terrain
    tracking_time_constant: float = 0.02      # s, first-order position tracking
    knee_damping: float = 0.001               # N*m*s/rad on the passive knees
    contact_on_force: float = 0.3             # N, a leg enters contact above this
    contact_off_force: float = 0.1            # N, and leaves it below this

    def validate(self) -> "WorldSettings":
        """Return ``self`` or raise :class:`SettingError` naming the field, value and rule."""
        # In this order: a bound taken from another field has passed its own check.
        checks.number(0, 0.01, open_low=True, unit="s").check(
            "time_step", self.time_step, SettingError)
        checks.number(0, 10, open_low=True).check("friction", self.friction, SettingError)
        checks.number(self.time_step, unit="s", low_name="time_step").check(
            "tracking_time_constant", self.tracking_time_constant, SettingError)
        checks.number(0, unit="N*m*s/rad").check("knee_damping", self.knee_damping,
                                                 SettingError)
        checks.number(0, unit="N").check("contact_off_force", self.contact_off_force,
                                         SettingError)
        checks.number(self.contact_off_force, open_low=True, unit="N",
                      low_name="contact_off_force").check(
            "contact_on_force", self.contact_on_force, SettingError)
        return self

    @property
    def position_gain(self) -> float:
        """pybullet's position gain: fraction of the position error removed per step."""
        return self.time_step / self.tracking_time_constant

    def settings(self) -> dict:
        """JSON-ready dict of these settings and the frozen solver settings."""
        return {**asdict(self), "solver": dict(SOLVER)}


@dataclass(frozen=True)
class JointSample:
    """Measured actuated joints, description order: rad, rad/s, N*m."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class ContactSample:
    """Per leg, leg order: contact state (after hysteresis) and summed normal force, N."""

    in_contact: np.ndarray
    normal_force: np.ndarray


class StateReading(NamedTuple):
    """What the bridge's state messages hold at one moment, as pybullet returns it (tuples
    and lists of floats): tables of many readings, a row of their values each, are made at
    once (:meth:`~mt_sim_bridge.sim.state_frames.StateFrames.pack_readings`).

    The joints are the actuated ones in description order, then the passive knees in leg
    order, with the values of :meth:`World.joint_sample` and :meth:`World.knee_sample`;
    contacts as :meth:`World.contact_sample`; ``base_link`` as :meth:`World.base_state`."""

    position: tuple          # rad
    velocity: tuple          # rad/s
    effort: tuple            # N*m
    in_contact: list
    normal_force: list       # N
    base_position: tuple     # m, world frame
    base_orientation: tuple  # quaternion (x, y, z, w)
    base_linear: tuple       # m/s, world frame
    base_angular: tuple      # rad/s, world frame


@dataclass(frozen=True)
class BaseState:
    """``base_link`` in the world frame: position m, orientation quaternion (x, y, z, w),
    linear m/s and angular rad/s velocity."""

    position: np.ndarray
    orientation: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray


class World:
    """The robot of ``robot`` on ``terrain``; see the module docstring for the physics."""

    def __init__(self, robot: RobotDescription, terrain: Terrain,
                 settings: WorldSettings = WorldSettings()):
        import pybullet
        self._p = pybullet
        self.robot = robot
        self.terrain = terrain
        self.settings = settings.validate()
        self.step_count = 0
        self._client = pybullet.connect(pybullet.DIRECT)
        try:
            self._configure()
            self._build_terrain()
            self._build_robot()
        except Exception:
            self.close()
            raise

    # -- construction ---------------------------------------------------------------------

    def _call(self, name: str, *args, **kwargs):
        return getattr(self._p, name)(*args, physicsClientId=self._client, **kwargs)

    def _configure(self) -> None:
        self._call("setPhysicsEngineParameter", fixedTimeStep=self.settings.time_step,
                   **SOLVER)
        self._call("setGravity", 0.0, 0.0, -GRAVITY)

    def _build_terrain(self) -> None:
        spec, heights = self.terrain.spec, self.terrain.heights
        size = spec.block_size
        depth = float(heights.max() - heights.min()) + BLOCK_BASE_DEPTH
        shape = self._call("createCollisionShape", self._p.GEOM_BOX,
                           halfExtents=[size / 2, size / 2, depth / 2])
        centres = self.terrain.block_centres()
        centres[:, 2] -= depth / 2
        blocks = self._call("createMultiBody", baseMass=0.0, baseCollisionShapeIndex=shape,
                            batchPositions=centres.tolist(), useMaximalCoordinates=1)
        self._blocks = list(blocks) if isinstance(blocks, (list, tuple)) else [blocks]
        # A floor BLOCK_BASE_DEPTH below the lowest block top, everywhere: a robot that
        # walks off the blocks lands on it instead of falling forever (and the trial ends
        # with the outcome left_terrain, mt_sim_bridge.sim.outcome).
        self.floor_height = float(heights.min()) - BLOCK_BASE_DEPTH
        plane = self._call("createCollisionShape", self._p.GEOM_PLANE, planeNormal=[0, 0, 1])
        self._blocks.append(self._call("createMultiBody", baseMass=0.0,
                                       baseCollisionShapeIndex=plane,
                                       basePosition=[0.0, 0.0, self.floor_height]))
        for block in self._blocks:
            self._call("changeDynamics", block, -1, lateralFriction=1.0, restitution=0.0,
                       rollingFriction=0.0, spinningFriction=0.0,
                       activationState=self._p.ACTIVATION_STATE_SLEEP)

    def _build_robot(self) -> None:
        robot, p = self.robot, self._p
        start = (0.0, 0.0, robot.stance_height + START_CLEARANCE)
        fd, path = tempfile.mkstemp(prefix="matter_transport_", suffix=".urdf")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as stream:
                stream.write(robot.to_urdf(root_mass=ROOT_MASS))
            flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
            self._body = self._call("loadURDF", path, start, (0.0, 0.0, 0.0, 1.0),
                                    flags=flags)
        finally:
            os.unlink(path)
        infos = [self._call("getJointInfo", self._body, j)
                 for j in range(self._call("getNumJoints", self._body))]
        indices = {info[1].decode(): info[0] for info in infos}
        self._actuated = [indices[name] for name in robot.joint_names]
        self._knees = [indices[name] for name in robot.knee_joint_names]
        # a link's index is that of the joint it hangs from (getJointInfo's child link name)
        link_index = {info[12].decode(): info[0] for info in infos}
        self._module_links = [link_index[f"module_{i}"] for i in range(robot.n_modules)]
        # where the body pitches are in a state reading's positions (lowest_up_z)
        self._pitch_positions = [robot.joint_names.index(name)
                                 for name in robot.pitch_joint_names]
        self._foot_link_leg = {indices[name]: leg for leg, name in
                               enumerate(robot.knee_joint_names)}  # knee child = foot
        for link in [-1, *indices.values()]:
            self._call("changeDynamics", self._body, link,
                       lateralFriction=self.settings.friction, restitution=0.0,
                       rollingFriction=0.0, spinningFriction=0.0, linearDamping=0.0,
                       angularDamping=0.0, jointDamping=0.0)
        self._call("setJointMotorControlArray", self._body, self._knees,
                   p.VELOCITY_CONTROL, forces=[0.0] * len(self._knees))
        self._efforts = [joint.effort for joint in robot.joints]
        self._position_gains = [self.settings.position_gain] * len(self._actuated)
        self._velocity_gains = [1.0] * len(self._actuated)   # velocity fed forward
        self._no_velocity = np.zeros(len(self._actuated))
        self._measured = [*self._actuated, *self._knees]   # the order of the state messages
        self._movable = sorted(self._measured)  # mass matrix joint order
        self._servo: ServoLaw | None = None
        self._stable_servo: StableServo | None = None
        self._servo_torque = np.zeros(len(robot.joints))
        self._mass_matrix_age = 0  # servo steps since the mass matrix was computed
        self._mass_matrix_positions = None  # the actuated joints' positions then, rad
        self._lower = np.array([joint.lower for joint in robot.joints])
        self._upper = np.array([joint.upper for joint in robot.joints])
        self._stiffness = robot.leg.compliance_stiffness
        self._in_contact = [False] * len(robot.leg_names)
        self._normal_force = [0.0] * len(robot.leg_names)
        self._vertical_load = (0.0, 0.0)   # N: the terrain's on the feet, on the rest
        self._base_force: np.ndarray | None = None   # N, world frame
        self._pin_x: float | None = None   # m, where pin_base holds base_link's x
        self._pin_force = 0.0              # N, the pin's x force in the last step
        self._reading: StateReading | None = None   # of the state since the last change
        # the knee springs' torques of the state now, when a state reading had them: the
        # next step applies them without reading the knees again (see :meth:`step`)
        self._knee_torques: tuple[float, ...] | None = None
        self.command(np.zeros(len(robot.joints)))

    # -- control --------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated time since the world was built, s."""
        return self.step_count * self.settings.time_step

    def command(self, positions, velocities=None) -> None:
        """Set the position targets (and optional velocity feed-forward) of the actuated
        joints, description order. Positions are clamped to each joint's limits; the
        command holds until the next call."""
        n = len(self._actuated)
        positions = np.asarray(positions, dtype=float)
        velocities = self._no_velocity if velocities is None \
            else np.asarray(velocities, dtype=float)
        if positions.shape != (n,) or velocities.shape != (n,) \
                or not all_finite(positions, velocities):
            raise ValueError(f"expected {n} finite positions and velocities")
        self._servo = self._reading = None   # position control's torques from now on
        # to the joint limits; np.clip costs twice as much per call for a few dozen values
        clamped = np.minimum(np.maximum(positions, self._lower), self._upper)
        self._p.setJointMotorControlArray(
            self._body, self._actuated, self._p.POSITION_CONTROL,
            targetPositions=clamped.tolist(),
            targetVelocities=velocities.tolist(), forces=self._efforts,
            positionGains=self._position_gains, velocityGains=self._velocity_gains,
            physicsClientId=self._client)

    def servo(self, law: ServoLaw) -> None:
        """Drive the actuated joints by torque from now on: every step applies each joint's
        MIT-mode motor law ``law`` (limited to the joint's ``effort``) until the next call;
        :meth:`command` goes back to position control."""
        n = len(self._actuated)
        arrays = [np.array(a, dtype=float) for a in  # copies: the caller may reuse its own
                  (law.kp, law.kd, law.position, law.velocity, law.torque)]
        if any(a.shape != (n,) or not np.all(np.isfinite(a)) for a in arrays) \
                or np.any(arrays[0] < 0) or np.any(arrays[1] < 0):
            raise ValueError(f"expected {n} finite values per servo field, gains >= 0")
        if self._servo is None:  # release pybullet's position motors
            self._call("setJointMotorControlArray", self._body, self._actuated,
                       self._p.VELOCITY_CONTROL, forces=[0.0] * n)
            self._stable_servo = StableServo(np.array(self._efforts), self.settings.time_step)
            self._mass_matrix_age = math.inf
        self._servo, self._reading = ServoLaw(*arrays), None

    def set_base_force(self, force: tuple[float, float, float] | None) -> None:
        """Apply a constant world-frame force (N) at ``base_link``'s origin every step, or
        none (``None``)."""
        self._base_force = None if force is None else np.array(force, dtype=float)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` fixed time steps (knee springs and base force applied every
        step), then sample the foot contacts."""
        p, body, knees, client = self._p, self._body, self._knees, self._client
        stiffness, damping = self._stiffness, self.settings.knee_damping
        get_states, set_torques = p.getJointStates, p.setJointMotorControlArray
        force, pin_x = self._base_force, self._pin_x
        for _ in range(n):
            forces = self._knee_torques
            if forces is None:
                states = get_states(body, knees, physicsClientId=client)
                forces = [-stiffness * s[0] - damping * s[1] for s in states]
            set_torques(body, knees, p.TORQUE_CONTROL, physicsClientId=client, forces=forces)
            self._knee_torques = None
            if self._servo is not None:
                self._apply_servo()
            if force is not None or pin_x is not None:
                self._apply_base_force(force, pin_x)
            p.stepSimulation(physicsClientId=client)
        self.step_count += n
        self._reading = None
        self._sample_contacts()

    def _apply_servo(self) -> None:
        """This step's motor torques of the servo law (see :mod:`mt_sim_bridge.sim.servo`)."""
        servo = self._stable_servo
        states = self._call("getJointStates", self._body, self._actuated)
        position = np.array([s[0] for s in states])
        if self._mass_matrix_age * self.settings.time_step >= SERVO_MATRIX_PERIOD \
                or np.max(np.abs(position - self._mass_matrix_positions)) > SERVO_MATRIX_MOVE:
            positions = [s[0] for s in self._call("getJointStates", self._body, self._movable)]
            mass = np.array(self._call("calculateMassMatrix", self._body, positions))
            base_dofs = len(mass) - len(self._movable)  # 6: the floating base comes first
            servo.set_mass_matrix(mass, np.array([base_dofs + self._movable.index(j)
                                                  for j in self._actuated]))
            self._mass_matrix_age = 0
            self._mass_matrix_positions = position
        self._mass_matrix_age += 1
        self._servo_torque = servo.torques(self._servo, position,
                                           np.array([s[1] for s in states]))
        self._call("setJointMotorControlArray", self._body, self._actuated,
                   self._p.TORQUE_CONTROL, forces=self._servo_torque.tolist())

    def _sample_contacts(self) -> None:
        # Plain lists: for a few dozen contact points numpy's per-call cost dominates.
        force = [0.0] * len(self._in_contact)
        leg_of, body = self._foot_link_leg, self._body
        feet_up = body_up = 0.0
        for point in self._call("getContactPoints", bodyA=body):
            if point[2] == body:
                continue
            # the normal force's vertical part (the normal on the terrain points at the
            # robot): what a link carries, not what it pushes against a block's face
            up = point[9] * point[7][2]
            leg = leg_of.get(point[3])
            if leg is None:
                body_up += up
            else:
                force[leg] += point[9]
                feet_up += up
        self._in_contact = contact_hysteresis(self._in_contact, force,
                                              self.settings.contact_on_force,
                                              self.settings.contact_off_force)
        self._normal_force = force
        self._vertical_load = (feet_up, body_up)

    # -- measurements ---------------------------------------------------------------------

    def joint_sample(self) -> JointSample:
        """Measured position, velocity and motor torque of the actuated joints (in servo
        mode, the torque of the servo law in the last step)."""
        positions, velocities, _, torques = zip(*self._call("getJointStates", self._body,
                                                            self._actuated))
        torque = np.array(torques) if self._servo is None else self._servo_torque.copy()
        return JointSample(np.array(positions), np.array(velocities), torque)

    def knee_positions(self) -> np.ndarray:
        """Fold angle of each passive knee, leg order, rad."""
        return np.array([s[0] for s in self._call("getJointStates", self._body, self._knees)])

    def knee_sample(self) -> JointSample:
        """The passive knees, leg order: fold angle, its rate, and the spring's torque
        ``-k q - c dq/dt`` (N*m) that each step applies."""
        states = self._call("getJointStates", self._body, self._knees)
        positions = np.array([s[0] for s in states])
        velocities = np.array([s[1] for s in states])
        return JointSample(positions, velocities, self._spring_torque(positions, velocities))

    def _spring_torque(self, fold, rate):
        """The knee spring's torque ``-k q - c dq/dt``, N*m: elementwise on arrays, or of
        one knee's floats (the same float operations either way)."""
        return -self._stiffness * fold - self.settings.knee_damping * rate

    def state_reading(self) -> StateReading:
        """Everything the state messages hold now, in three pybullet calls and no numpy
        (:meth:`joint_sample`, :meth:`knee_sample`, :meth:`contact_sample` and
        :meth:`base_state` together make four calls and twelve small arrays: 18 against 9.6 us
        for N = 3 with warm caches; an N = 3 trial's 540 state publications, right after
        physics steps, took 17.5 ms that way and 10.5 this way). Read once until the
        next step or command: the session's outcome monitor takes the base position from
        it, and the state messages the rest (each pybullet read costs 1.4 us at least)."""
        if self._reading is None:
            self._reading = self._read_state()
        return self._reading

    def _read_state(self) -> StateReading:
        p, body, client = self._p, self._body, self._client
        position, velocity, _, torque = zip(*p.getJointStates(body, self._measured,
                                                               physicsClientId=client))
        n = len(self._actuated)
        knees = tuple(self._spring_torque(q, dq) for q, dq in zip(position[n:], velocity[n:]))
        # the torques the next step applies (the same float operations as it does): a state
        # publication then costs one pybullet read fewer, a fifth of its reads' time (2 to
        # 3 ms of an N = 3 experiment trial's 540, right after physics steps)
        self._knee_torques = knees
        effort = (torque[:n] if self._servo is None else tuple(self._servo_torque.tolist())) \
            + knees
        base_position, base_orientation = p.getBasePositionAndOrientation(
            body, physicsClientId=client)
        linear, angular = p.getBaseVelocity(body, physicsClientId=client)
        return StateReading(position, velocity, effort, self._in_contact, self._normal_force,
                            base_position, base_orientation, linear, angular)

    def foot_forces_x(self) -> list[float]:
        """World x component of the force the terrain exerts on each leg's foot link (lower
        leg and foot), leg order, N, in the last step: the leg's share of the thrust."""
        force = [0.0] * len(self._in_contact)
        leg_of, body = self._foot_link_leg, self._body
        for point in self._call("getContactPoints", bodyA=body):
            leg = leg_of.get(point[3])
            if leg is not None and point[2] != body:
                # normal (on B, pointing to the robot) and the two friction directions
                force[leg] += point[9] * point[7][0] + point[10] * point[11][0] \
                    + point[12] * point[13][0]
        return force

    def contact_sample(self) -> ContactSample:
        """Contacts sampled at the end of the last :meth:`step` call."""
        return ContactSample(np.array(self._in_contact), np.array(self._normal_force))

    def vertical_load(self) -> tuple[float, float]:
        """The vertical part of the terrain's normal forces on the feet (lower legs and
        feet, all legs) and on every other link (the modules, brackets and upper legs
        resting on blocks), N, at the end of the last :meth:`step` call: the weight each
        carries, a push against a block's side face counting only by its slope.
        Simulation only: a robot has no sensor for it."""
        return self._vertical_load

    def base_xy(self) -> tuple[float, float]:
        """Horizontal position of ``base_link`` in the world frame, m (cheap)."""
        position = self._call("getBasePositionAndOrientation", self._body)[0]
        return position[0], position[1]

    def module_up_z(self) -> list[float]:
        """World z component of each module's up axis (body z), head to tail: 1 upright,
        0 on its side, below 0 upside down."""
        states = self._call("getLinkStates", self._body, self._module_links)
        # the third row of the rotation matrix of quaternion (x, y, z, w): 1 - 2 (x^2 + y^2)
        return [1.0 - 2.0 * (q[0] * q[0] + q[1] * q[1]) for q in (s[5] for s in states)]

    def lowest_up_z(self) -> float:
        """A lower bound on :meth:`module_up_z` (below 0: a module is upside down): from the
        state reading alone where that proves every module well upright, else the lowest
        of the modules' values. Module i's up axis is the head's turned by the body
        pitches ahead of it only (a body yaw turns the next module about its own up axis,
        :mod:`mt_robot.contract.description`), so its tilt from the vertical is at most the
        head's plus the sum of their |angle|; below :data:`UPRIGHT_TILT` the cosine of that
        bound is the answer. The link read it spares was 3 ms of an N = 3 experiment
        trial's 540 state samples (the roll-over check runs at each)."""
        reading = self.state_reading()
        x, y = reading.base_orientation[0], reading.base_orientation[1]
        tilt = math.acos(max(-1.0, min(1.0 - 2.0 * (x * x + y * y), 1.0)))
        position = reading.position
        for j in self._pitch_positions:
            tilt += abs(position[j])
        if tilt < UPRIGHT_TILT:
            return math.cos(tilt)
        return min(self.module_up_z())

    def base_state(self) -> BaseState:
        """Pose and velocity of ``base_link`` in the world frame."""
        position, orientation = self._call("getBasePositionAndOrientation", self._body)
        linear, angular = self._call("getBaseVelocity", self._body)
        return BaseState(np.array(position), np.array(orientation), np.array(linear),
                         np.array(angular))

    # -- calibration helpers --------------------------------------------------------------

    def pin_base(self) -> None:
        """Hold ``base_link``'s x where it is now with a stiff horizontal spring-damper
        (:data:`PIN_STIFFNESS`, :data:`PIN_DAMPING`), as a force sensor on a carriage free to
        rise and fall would: the head may rise, fall, slide sideways and turn. A pin that
        also held the head's height made it a lever against which the lift motors pressed
        the feet down once the knees' stop held (pinned thrust per module 2 to 7 times
        higher, beyond friction on the robot's weight); one that held its heading too left
        the head module's legs no stroke."""
        if self._pin_x is None:
            self._pin_x = float(self._call("getBasePositionAndOrientation", self._body)[0][0])

    def _apply_base_force(self, force: np.ndarray | None, pin_x: float | None) -> None:
        """This step's external force on ``base_link``: the constant one and the pin's (see
        :meth:`pin_base`, from the state before the step), at the link's origin. pybullet
        takes a WORLD_FRAME force's position in world coordinates: given (0, 0, 0), as
        until 2026-12-25, a force acted at the world origin and added the torque
        (origin - base) x force (a pitch torque of height times force)."""
        position = self._call("getBasePositionAndOrientation", self._body)[0]
        total = np.zeros(3) if force is None else force.copy()
        if pin_x is not None:
            vx = self._call("getBaseVelocity", self._body)[0][0]
            self._pin_force = -PIN_STIFFNESS * (position[0] - pin_x) - PIN_DAMPING * vx
            total[0] += self._pin_force
        self._call("applyExternalForce", self._body, -1, total.tolist(), position,
                   self._p.WORLD_FRAME)

    def holding_force(self) -> np.ndarray:
        """World-frame force (N) the pin applied to the robot in the last step (x only)."""
        if self._pin_x is None:
            raise RuntimeError("the base is not pinned")
        return np.array([self._pin_force, 0.0, 0.0])

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if self._client is not None and self._client >= 0:
            try:
                self._p.disconnect(physicsClientId=self._client)
            except self._p.error:
                pass
        self._client = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def contact_hysteresis(previous: list[bool], forces: list[float], on: float,
                       off: float) -> list[bool]:
    """Contact states after a sample of normal ``forces``: a leg enters contact above
    ``on`` and, once in contact, stays in it down to ``off``."""
    return [force > on or (was and force >= off) for force, was in zip(forces, previous)]
