"""The simulator's settings, as the bridge node's parameters (pure: no rclpy).

:data:`SETTINGS` is the one table of ``sim_bridge_node`` parameters (name, default, meaning,
unit, range, when a live change takes effect); the node declares them from it, and
:func:`config_from_values` turns a set of values (the node's parameters, or the
``sim_bridge_node`` section of a params file for the command-line tools) into a validated
:class:`SimConfig`. Every error names the parameter, the value and what is allowed.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

from mt_robot.common import checks
from mt_robot.contract.parameters import ParamSpec
from mt_robot.contract.paramfile import ConfigError, SettingError, node_parameters
from mt_sim_bridge.sim.terrain import DISTRIBUTIONS, Terrain, TerrainSpec
from mt_sim_bridge.sim.world import DEFAULT_TIME_STEP, WorldSettings

NODE_NAME = "sim_bridge_node"
PACING_MODES = ("fast", "realtime", "lockstep")
_WORLD = WorldSettings()
_TERRAIN = TerrainSpec()


@dataclass(frozen=True)
class Setting(ParamSpec):
    """One parameter of the simulator: a :class:`ParamSpec` that also says when a live
    change takes effect: ``now``, at the next ``~/reset`` (``reset``), or never (``fixed``:
    read-only)."""

    applies: str = "reset"

    def __post_init__(self):
        object.__setattr__(self, "read_only", self.applies == "fixed")

    def rule(self) -> checks.Rule:
        """The values this parameter allows; the one list, the terrain's rectangle, is 4
        numbers."""
        return RECTANGLE if isinstance(self.default, list) else super().rule()


# any sequence of numbers: rclpy hands a live double-array change as array('d')
RECTANGLE = checks.Rule("a list of 4 numbers [x_min, x_max, y_min, y_max]", lambda value: (
    isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 4
    and all(checks.is_number(x) for x in value)))


SETTINGS = (
    Setting("pacing", "lockstep", "fast: as fast as possible; realtime: sim time follows "
            "the wall clock; lockstep: every step waits for its joint command",
            choices=PACING_MODES, applies="now"),
    Setting("wait_for_commander", True, "fast and realtime pacing also hold the clock at "
            "the first command tick until the first joint command arrives (lockstep "
            "always waits)", applies="now"),
    Setting("time_step", DEFAULT_TIME_STEP, "physics time step", "s", 1e-4, 0.01,
            applies="fixed"),
    Setting("control_rate", 1.0 / DEFAULT_TIME_STEP, "rate at which commands are applied "
            "and /clock is published; time_step * control_rate must divide 1", "Hz", 1.0,
            10000.0, applies="fixed"),
    Setting("publish_rate", 60.0, "rate of joint_states, contacts/measured and odom (sim "
            "time); must divide control_rate", "Hz", 1.0, 10000.0, applies="fixed"),
    Setting("command_rate", 100.0, "rate of joint_commands in lockstep (gait_node rate_hz); "
            "lockstep waits at the steps where a command falls due", "Hz", 1.0, 10000.0,
            applies="fixed"),
    Setting("max_sim_time", 0.0, "end the trial at this sim time (summary, exit code 0); "
            "0 runs forever", "s", 0.0, 1e6, applies="now"),
    Setting("gait_period", 0.0, "gait period for the trial's speed in body lengths per "
            "cycle; 0 reads it from gait_parameters", "s", 0.0, 100.0, applies="now"),
    Setting("rugosity", _TERRAIN.rugosity, "terrain rugosity R_g = std(block heights) / "
            "block_size", "", 0.0, 2.0),
    Setting("block_size", _TERRAIN.block_size, "side L of the square terrain blocks", "m",
            0.01, 1.0),
    Setting("terrain_seed", _TERRAIN.seed, "seed of the block heights", "", 0, 2**31 - 1),
    Setting("terrain_distribution", _TERRAIN.distribution, "distribution of the block "
            "heights", choices=DISTRIBUTIONS),
    Setting("terrain_extent", list(_TERRAIN.extent), "terrain rectangle [x_min, x_max, "
            "y_min, y_max]; the robot starts at the origin heading +x", "m"),
    Setting("start_pad", list(_TERRAIN.pad), "flat start pad [x_min, x_max, y_min, y_max] at "
            "the mean block height", "m"),
    Setting("terrain_file", "", "terrain saved by `matter-transport sim terrain`; when set "
            "it replaces every other terrain parameter"),
    Setting("friction", _WORLD.friction, "Coulomb friction coefficient robot-terrain", "",
            0.01, 10.0),
    Setting("tracking_time_constant", _WORLD.tracking_time_constant, "first-order time "
            "constant of the joints' position control", "s", 1e-4, 1.0,
            also="at least time_step"),
    Setting("knee_damping", _WORLD.knee_damping, "viscous damping of the passive knees",
            "N*m*s/rad", 0.0, 0.1),
    Setting("contact_on_force", _WORLD.contact_on_force, "a leg enters contact above this "
            "normal force", "N", 0.0, 100.0, also="above contact_off_force"),
    Setting("contact_off_force", _WORLD.contact_off_force, "a leg leaves contact below this "
            "normal force", "N", 0.0, 100.0, also="below contact_on_force"),
)
SETTING = {setting.name: setting for setting in SETTINGS}
# Parameter name of each TerrainSpec / WorldSettings field, for error messages.
_FIELD_PARAMETER = {"seed": "terrain_seed", "distribution": "terrain_distribution",
                    "extent": "terrain_extent", "pad": "start_pad"}


@dataclass(frozen=True)
class SimConfig:
    """Validated simulator settings; build with :func:`config_from_values`."""

    world: WorldSettings
    terrain: TerrainSpec
    terrain_file: str
    pacing: str
    wait_for_commander: bool
    control_rate: float
    publish_rate: float
    command_rate: float
    max_sim_time: float
    gait_period: float

    @property
    def steps_per_control(self) -> int:
        """Physics steps per control step."""
        return round(1.0 / (self.control_rate * self.world.time_step))

    @property
    def controls_per_publish(self) -> int:
        """Control steps per publication of the measured state."""
        return round(self.control_rate / self.publish_rate)

    def load_terrain(self) -> Terrain:
        """The terrain in force: ``terrain_file`` if set, else generated from the spec."""
        if self.terrain_file:
            return Terrain.load(self.terrain_file)
        return Terrain.generate(self.terrain)

    def settings(self, terrain: Terrain) -> dict:
        """JSON-ready dict of everything that determines a run (``sim_settings``)."""
        return {"pacing": self.pacing, "wait_for_commander": self.wait_for_commander,
                "control_rate": self.control_rate,
                "publish_rate": self.publish_rate, "command_rate": self.command_rate,
                "max_sim_time": self.max_sim_time, "gait_period": self.gait_period,
                "terrain_file": self.terrain_file, "world": self.world.settings(),
                "terrain": terrain.settings(),
                "terrain_measured_rugosity": terrain.measured_rugosity()}


def defaults() -> dict[str, Any]:
    """Every parameter's default value, by name."""
    return {setting.name: setting.default for setting in SETTINGS}


def config_from_values(values: Mapping[str, Any]) -> SimConfig:
    """Validate ``values`` (parameter name -> value; missing names take their default) and
    build the :class:`SimConfig`. Raises :class:`SettingError` naming the parameter."""
    unknown = sorted(set(values) - set(SETTING))
    if unknown:
        raise ConfigError(f"{NODE_NAME}: unknown parameter(s) {unknown}; known: "
                          f"{sorted(SETTING)}")
    v = {**defaults(), **values}
    for setting in SETTINGS:
        setting.rule().check(setting.name, v[setting.name], SettingError)
    try:
        world = WorldSettings(**{f.name: float(v[f.name]) for f in fields(WorldSettings)})
        world.validate()
        terrain = TerrainSpec(rugosity=float(v["rugosity"]), block_size=float(v["block_size"]),
                              distribution=v["terrain_distribution"], seed=v["terrain_seed"],
                              extent=v["terrain_extent"], pad=v["start_pad"]).validate()
    except SettingError as err:
        raise SettingError(_FIELD_PARAMETER.get(err.name, err.name), err.value,
                           err.allowed) from None
    config = SimConfig(world, terrain, v["terrain_file"], v["pacing"],
                       v["wait_for_commander"], float(v["control_rate"]),
                       float(v["publish_rate"]), float(v["command_rate"]),
                       float(v["max_sim_time"]), float(v["gait_period"]))
    _check_rates(config)
    return config


def read_params_file(path: str | Path) -> tuple[int, str, SimConfig]:
    """``n_modules``, ``robot_config`` and the :class:`SimConfig` that ``sim_bridge_node``
    would use with params file ``path`` (for the command-line tools)."""
    values = node_parameters(path, NODE_NAME)
    n_modules = values.pop("n_modules", 6)
    robot_config = values.pop("robot_config", "")
    values.pop("use_sim_time", None)
    try:
        return n_modules, robot_config, config_from_values(values)
    except ConfigError as err:
        raise ConfigError(f"{path}: {NODE_NAME}: {err}") from None


def _check_rates(config: SimConfig) -> None:
    """The control rate must be a whole number of steps, the publish rate a whole number
    of control steps."""
    steps = 1.0 / (config.control_rate * config.world.time_step)
    if config.steps_per_control < 1 or abs(steps - config.steps_per_control) > 1e-6:
        raise SettingError("control_rate", config.control_rate,
                           f"a rate whose period is a whole number of time steps "
                           f"({config.world.time_step} s), e.g. "
                           f"{1.0 / config.world.time_step:g} or "
                           f"{0.5 / config.world.time_step:g} Hz")
    ratio = config.control_rate / config.publish_rate
    if config.controls_per_publish < 1 or abs(ratio - config.controls_per_publish) > 1e-6:
        raise SettingError("publish_rate", config.publish_rate,
                           f"a rate that divides control_rate ({config.control_rate:g} Hz)")
