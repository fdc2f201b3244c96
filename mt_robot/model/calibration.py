"""Thrust profile, drag and open-loop speed from files.

* The simulator's calibration (``matter-transport sim calibrate``): a YAML mapping with
  ``thrust: {phase: [...], force: [...]}`` (phase = t / tau in [0, 1), force in N),
  ``gamma`` (N s / m) and ``v_open`` (m/s); any other keys are informational and ignored.
* A thrust CSV: a header row naming a phase column (``t/tau`` or ``phase``) and a force
  column (``f`` or ``force``), then one sample per row; blank lines and lines starting with
  ``#`` are skipped.

Both are UTF-8 text. Every problem raises :class:`ProfileFileError` (a ValueError) whose
message starts with the file name and says what is wrong.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import yaml

from mt_robot.contract.paramfile import NotText, read_text
from mt_robot.model.limits import DRAG, SPEED
from mt_robot.model.profiles import TabulatedProfile

PHASE_COLUMNS = ("t/tau", "phase")
FORCE_COLUMNS = ("f", "force")


class ProfileFileError(ValueError):
    """A calibration or thrust file that cannot be used."""


def _profile(path: Path, phase, force) -> TabulatedProfile:
    try:
        return TabulatedProfile(np.asarray(phase, dtype=float), np.asarray(force, dtype=float),
                                source=path.name)
    except (TypeError, ValueError) as error:
        raise ProfileFileError(f"{path}: thrust profile: {error}") from None


def _read_text(path: Path) -> str:
    try:
        return read_text(path)
    except OSError as error:
        raise ProfileFileError(f"{path}: cannot be read ({error.strerror or error})") from None
    except NotText as error:
        raise ProfileFileError(f"{path}: {error}") from None


def load_calibration(path) -> tuple[TabulatedProfile, float, float]:
    """(thrust profile, gamma, v_open) from the simulator's calibration YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(_read_text(path))
    except yaml.YAMLError as error:
        detail = " ".join(str(error).split())  # one line
        raise ProfileFileError(f"{path}: not valid YAML ({detail})") from None
    if not isinstance(data, dict):
        raise ProfileFileError(f"{path}: expected a mapping with keys thrust, gamma, v_open")
    missing = [key for key in ("thrust", "gamma", "v_open") if key not in data]
    if missing:
        raise ProfileFileError(f"{path}: missing key(s) {', '.join(missing)}")
    thrust = data["thrust"]
    if not (isinstance(thrust, dict) and "phase" in thrust and "force" in thrust):
        raise ProfileFileError(f"{path}: thrust must be a mapping with lists phase and force")
    constants = []
    for key, rule in (("gamma", DRAG), ("v_open", SPEED)):
        try:
            rule.check(key, data[key])
        except ValueError as error:
            raise ProfileFileError(f"{path}: {error}") from None
        constants.append(float(data[key]))
    return _profile(path, thrust["phase"], thrust["force"]), constants[0], constants[1]


def load_thrust_csv(path) -> TabulatedProfile:
    """The thrust profile of a CSV file with columns t/tau (or phase) and f (or force)."""
    path = Path(path)
    lines = [line for line in _read_text(path).splitlines()
             if line.strip() and not line.lstrip().startswith("#")]
    rows = list(csv.reader(lines))
    if len(rows) < 2:
        raise ProfileFileError(f"{path}: needs a header row and at least one sample")
    header = [name.strip().lower() for name in rows[0]]
    columns = []
    for names in (PHASE_COLUMNS, FORCE_COLUMNS):
        found = [header.index(name) for name in names if name in header]
        if not found:
            raise ProfileFileError(f"{path}: no column named {' or '.join(names)} in the header "
                                   f"{','.join(rows[0])}")
        columns.append(found[0])
    try:
        values = np.array([[float(row[i]) for i in columns] for row in rows[1:]])
    except (ValueError, IndexError):
        raise ProfileFileError(f"{path}: every row needs numbers in columns "
                               f"{rows[0][columns[0]]} and {rows[0][columns[1]]}") from None
    return _profile(path, values[:, 0], values[:, 1])
