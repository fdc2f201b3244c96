"""The table of MIT-mode actuator models (``config/motors.yaml``).

Each model fixes the ranges that map the protocol's integers to SI values; the same limits
are the torque limits the simulator applies, so hardware and simulation agree. The optional
``protocol`` column names the CAN protocol family the model speaks (``mit`` when omitted;
see :mod:`mt_robot.can.protocol`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mt_robot.common.checks import Rule
from mt_robot.contract.paramfile import (ConfigError, SettingError, node_parameters,
                                         positive_number, require)
from mt_robot.contract.paths import config_file

#: A model's CAN protocol family (mt_robot.can.protocol knows which are implemented).
PROTOCOL = Rule("a protocol family name such as 'mit'",
                lambda name: isinstance(name, str) and bool(name))


@dataclass(frozen=True)
class MotorModel:
    """Value ranges of one actuator model: positions, velocities and torques are symmetric
    (``-p_max..p_max`` and so on); gains run from 0 to their maximum. ``protocol`` is the
    CAN protocol family (``mit``: MIT mode)."""

    name: str
    p_max: float   # rad
    v_max: float   # rad/s
    kp_max: float  # N*m/rad
    kd_max: float  # N*m*s/rad
    t_max: float   # N*m
    protocol: str = "mit"


def load_motor_table(path: str | Path | None = None) -> dict[str, MotorModel]:
    """Load and validate the motor table; ``path`` defaults to the installed motors.yaml."""
    path = Path(path) if path is not None else config_file("motors.yaml")
    table = require(node_parameters(path), "motors", str(path))
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{path}: motors: expected a non-empty mapping of model names")
    return {name: _motor_model(name, fields, f"{path}: motors.{name}")
            for name, fields in table.items()}


def _motor_model(name: str, fields: dict, where: str) -> MotorModel:
    keys = ("p_max", "v_max", "kp_max", "kd_max", "t_max")
    unknown = set(fields) - {*keys, "protocol"} if isinstance(fields, dict) else set()
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; "
                          f"allowed: {[*keys, 'protocol']}")
    ranges = [positive_number(fields, key, where) for key in keys]   # fields: a mapping
    protocol = PROTOCOL.check(f"{where}.protocol", fields.get("protocol", "mit"), SettingError)
    return MotorModel(str(name), *ranges, protocol)
