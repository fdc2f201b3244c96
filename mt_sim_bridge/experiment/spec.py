"""Experiment specs: a YAML sweep, validated, with defaults, canonical text and hash (pure).

A spec is a YAML mapping (README.md, "Experiments"):

=====================  ============================================  ==================
key                    meaning                                       default
=====================  ============================================  ==================
``name``               a label                                       ``custom``
``n_modules``          list of robot sizes N                         required
``rugosity``           list of terrain rugosities R_g                required
``seeds``              list of terrain seeds                         ``[0]``
``gaits``              mapping gait name -> gait parameter overrides ``{default: {}}``
``distances``          list of transport distances D, m (along +x)   ``[0.6]``
``measure_from``       where D and the period cap count from:        ``pad_exit``
                       ``pad_exit`` (the start line past the flat
                       start pad) or ``gait_start``
``period_cap``         gait periods a trial has on the measured      ``30``
                       stretch before it is ``stalled`` (with
                       ``gait_start``, after the start ramp; with
                       ``pad_exit``, from the start line, and as many
                       after the ramp to reach the line)
``distribution``       terrain height distribution                   ``uniform``
``reference_periods``  periods of the flat-ground v_open reference   ``6``
=====================  ============================================  ==================

A gait's overrides apply on top of ``gait_node``'s section of the stack's params file
(``config/matter_transport.yaml``), with ``gait_node``'s own parameter ranges. They are
the gait parameters (:class:`~mt_gait.gait.GaitParams`, not ``direction``) and the contact
feedback's (``feedback: true`` and ``feedback_*``, README.md, "Contact feedback"), which an
in-process trial runs as gait_node does. Every error is one line naming the key, the value
and what is allowed (:class:`SpecError`).

The spec in force is the mapping with every default filled in; :meth:`Spec.canonical`
is its YAML text (sorted keys) and :meth:`Spec.hash` the first 12 hex digits of its
SHA-256, which tells one sweep's results from another's.
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, fields
from importlib import resources
from itertools import product
from pathlib import Path
from typing import Any

import yaml

from mt_gait.gait import GaitParams
from mt_robot.analysis.stretch import GAIT_START, MEASURE_FROM, PAD_EXIT
from mt_robot.common import checks
from mt_robot.contract.description import MAX_MODULES, MIN_MODULES
from mt_robot.contract.paramfile import yaml_error_text
from mt_sim_bridge.sim.config import SETTING
from mt_sim_bridge.sim.terrain import DISTRIBUTIONS

BUILT_IN = ("fig4", "fig4-quick", "feedback", "feedback-cm")
GAIT_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
NAME = checks.Rule("a non-empty string", lambda value: isinstance(value, str) and bool(value))
GAIT_FIELDS = tuple(f.name for f in fields(GaitParams))
#: Gait parameters a spec may not change: experiments measure transport along +x.
FIXED_GAIT_FIELDS = ("direction",)
#: gait_node's contact feedback parameters start with this (``feedback``, ``feedback_gain``...).
FEEDBACK_PREFIX = "feedback"
MAX_DISTANCE = 100.0     # m
MAX_PERIOD_CAP = 10000


class SpecError(ValueError):
    """A spec is invalid; the message is one line naming the key and what is allowed."""


@dataclass(frozen=True)
class Spec:
    """A validated sweep; lists keep the order they were given in."""

    name: str
    n_modules: tuple[int, ...]
    rugosity: tuple[float, ...]
    seeds: tuple[int, ...]
    gaits: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]   # (name, sorted overrides)
    distances: tuple[float, ...]
    measure_from: str
    period_cap: int
    distribution: str
    reference_periods: int

    def as_dict(self) -> dict[str, Any]:
        """The spec in force as plain YAML/JSON data."""
        return {"name": self.name, "n_modules": list(self.n_modules),
                "rugosity": list(self.rugosity), "seeds": list(self.seeds),
                "gaits": {name: dict(overrides) for name, overrides in self.gaits},
                "distances": list(self.distances), "measure_from": self.measure_from,
                "period_cap": self.period_cap,
                "distribution": self.distribution,
                "reference_periods": self.reference_periods}

    def canonical(self) -> str:
        """YAML text of the spec in force, keys sorted: what ``DIR/spec.yaml`` holds."""
        return yaml.safe_dump(self.as_dict(), sort_keys=True, default_flow_style=None)

    def hash(self) -> str:
        """First 12 hex digits of the SHA-256 of :meth:`canonical`."""
        return hashlib.sha256(self.canonical().encode("utf-8")).hexdigest()[:12]

    def grid(self) -> list[tuple[str, int, float, int]]:
        """Every trial's ``(gait, N, R_g, seed)``, gait-major in the spec's order."""
        return list(product([name for name, _ in self.gaits], self.n_modules, self.rugosity,
                            self.seeds))

    def overrides(self, gait: str) -> dict[str, Any]:
        """The gait parameter overrides of gait ``gait``."""
        return dict(dict(self.gaits)[gait])


#: The value of a key added to specs since a results folder's spec.yaml was written: the
#: behaviour in force before the key existed.
BEFORE_KEY = {"measure_from": GAIT_START}


def load_spec(source: str, in_force: bool = False) -> Spec:
    """The spec of a built-in name (:data:`BUILT_IN`) or a YAML file path; raises
    :class:`SpecError`. ``in_force``: the file is a results folder's spec.yaml, written with
    every key then known, so a key it lacks takes its :data:`BEFORE_KEY` value rather than
    the default of a new spec."""
    if source in BUILT_IN:
        text = resources.files(__package__).joinpath("specs", f"{source}.yaml").read_text(
            encoding="utf-8")
        where = f"built-in spec {source}"
    else:
        path = Path(source)
        if not path.is_file():
            raise SpecError(f"spec {source!r} is neither a file nor a built-in spec "
                            f"({', '.join(BUILT_IN)})")
        where = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as err:
            raise SpecError(f"{where}: not UTF-8 text (byte {err.start}: "
                            f"{err.object[err.start:err.start + 1]!r})") from None
        except OSError as err:
            raise SpecError(f"{where}: cannot be read ({err.strerror or err})") from None
    try:
        document = yaml.load(text, Loader=_UniqueKeyLoader)
        if in_force and isinstance(document, dict):
            document = {**BEFORE_KEY, **document}
        return parse_spec(document)
    except yaml.YAMLError as err:
        raise SpecError(f"{where}: not valid YAML: {yaml_error_text(err)}") from None
    except SpecError as err:
        raise SpecError(f"{where}: {err}") from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the
    last silently: a spec with ``n_modules`` twice would run only the second list)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, str) and key in seen:
                raise SpecError(f"line {key_node.start_mark.line + 1}: key {key!r} is given "
                                "twice in one mapping; give each key once")
            seen.add(key)
        return super().construct_mapping(node, deep)


def parse_spec(document: Any) -> Spec:
    """Validate a spec mapping (defaults for missing keys); raises :class:`SpecError`."""
    if not isinstance(document, dict):
        raise SpecError(f"expected a mapping of spec keys, got {_show(document)}")
    known = ("name", "n_modules", "rugosity", "seeds", "gaits", "distances", "measure_from",
             "period_cap", "distribution", "reference_periods")
    unknown = [key for key in document if key not in known]
    if unknown:
        raise SpecError(f"key {unknown[0]!r} is unknown; known keys: {', '.join(known)}")
    for key in ("n_modules", "rugosity"):
        if key not in document:
            raise SpecError(f"key {key!r} is missing; it is required")
    get = document.get
    rugosity, seed = SETTING["rugosity"], SETTING["terrain_seed"]
    name = get("name", "custom")
    _check("name", name, NAME)
    distribution = _check("distribution", get("distribution", "uniform"),
                          checks.one_of(DISTRIBUTIONS))
    return Spec(
        name=name,
        n_modules=_integers("n_modules", document["n_modules"], MIN_MODULES, MAX_MODULES),
        rugosity=_distinct("rugosity", _numbers("rugosity", document["rugosity"],
                                                rugosity.low, rugosity.high),
                           rugosity_label, "the trial id's R"),
        seeds=_integers("seeds", get("seeds", [0]), int(seed.low), int(seed.high)),
        gaits=_gaits(get("gaits", {"default": {}})),
        distances=_distances(get("distances", [0.6])),
        measure_from=_check("measure_from", get("measure_from", PAD_EXIT),
                            checks.one_of(MEASURE_FROM)),
        period_cap=_integer("period_cap", get("period_cap", 30), 1, MAX_PERIOD_CAP),
        distribution=distribution,
        reference_periods=_integer("reference_periods", get("reference_periods", 6), 2,
                                   MAX_PERIOD_CAP))


def rugosity_label(rugosity: float) -> str:
    """R_g as a trial id writes it (six significant digits: ``0.17``, ``0``)."""
    return f"{rugosity:g}"


def distance_label(distance: float) -> str:
    """D (m) as a row's ``periods_to`` mapping names it (six significant digits)."""
    return f"{distance:g}"


def periods_to_column(distance: float) -> str:
    """``periods_to_<D in cm>cm``, e.g. ``periods_to_60cm`` for 0.6 m."""
    return f"periods_to_{round(distance * 100, 6):g}cm"


def _distances(value: Any) -> tuple[float, ...]:
    distances = _numbers("distances", value, 0.0, MAX_DISTANCE, low_open=True)
    _distinct("distances", distances, periods_to_column, "the column")
    return _distinct("distances", distances, distance_label, "the periods_to key")


def _distinct(key: str, values: tuple[float, ...], label, what: str) -> tuple[float, ...]:
    """``values`` if ``label`` names each differently (two that one name stands for would
    share a trial id or a column, and one trial's row would hide the other's)."""
    seen = {}
    for k, value in enumerate(values):
        name = label(value)
        if name in seen:
            raise SpecError(f"{key}[{seen[name]}] and {key}[{k}] ({values[seen[name]]!r} and "
                            f"{value!r}) both give {what} {name!r}; give values that differ "
                            "within 6 significant digits")
        seen[name] = k
    return values


def gait_ranges() -> dict[str, Any]:
    """``gait_node``'s parameter specs by name (ranges and types of the gait parameters)."""
    from mt_gait.gait_node import PARAMETERS   # rclpy is imported, not initialised
    return {spec.name: spec for spec in PARAMETERS}


def _gaits(value: Any) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    if not isinstance(value, dict) or not value:
        raise SpecError(f"gaits = {_show(value)} is not allowed; expected a mapping of gait "
                        "names to mappings of gait parameters, e.g. {default: {}}")
    ranges = gait_ranges()
    allowed = [f for f in GAIT_FIELDS if f not in FIXED_GAIT_FIELDS] + \
        [name for name in ranges if name.startswith(FEEDBACK_PREFIX)]
    gaits = []
    for name, overrides in value.items():
        if not isinstance(name, str) or not GAIT_NAME.fullmatch(name):
            raise SpecError(f"gaits: name {_show(name)} is not allowed; expected a letter "
                            "then letters, digits or _")
        if overrides is None:
            overrides = {}
        if not isinstance(overrides, dict):
            raise SpecError(f"gaits.{name} = {_show(overrides)} is not allowed; expected a "
                            "mapping of gait parameters")
        checked = {}
        for key, item in overrides.items():
            where = f"gaits.{name}.{key}"
            if key not in allowed:
                raise SpecError(f"{where} is not a gait parameter a spec may set; allowed: "
                                f"{', '.join(allowed)}")
            checked[key] = _gait_value(where, item, ranges[key])
        gaits.append((name, tuple(sorted(checked.items()))))
    return tuple(gaits)


def _gait_value(where: str, value: Any, spec) -> Any:
    """``value`` checked against gait_node's parameter spec ``spec`` (its type and range or
    choices)."""
    if isinstance(spec.default, bool):
        return _check(where, value, checks.BOOLEAN)
    if isinstance(spec.default, str):
        return _check(where, value, checks.one_of(spec.choices))
    if isinstance(spec.default, float):
        return _number(where, value, spec.low, spec.high)
    return _integer(where, value, int(spec.low), int(spec.high))


def _integers(key: str, value: Any, low: int, high: int) -> tuple[int, ...]:
    items = _list(key, value, f"integers from {low} to {high}")
    return tuple(_integer(f"{key}[{k}]", item, low, high) for k, item in enumerate(items))


def _numbers(key: str, value: Any, low: float, high: float,
             low_open: bool = False) -> tuple[float, ...]:
    items = _list(key, value, f"numbers from {low} to {high}")
    return tuple(_number(f"{key}[{k}]", item, low, high, low_open)
                 for k, item in enumerate(items))


def _list(key: str, value: Any, allowed: str) -> list:
    if not isinstance(value, list) or not value:
        raise SpecError(f"{key} = {_show(value)} is not allowed; expected a non-empty list "
                        f"of {allowed}")
    if len(set(map(repr, value))) != len(value):
        raise SpecError(f"{key} = {_show(value)} repeats a value; each must be given once")
    return value


def _integer(key: str, value: Any, low: int, high: int) -> int:
    return _check(key, value, checks.integer(low, high))


def _number(key: str, value: Any, low: float, high: float, low_open: bool = False) -> float:
    # + 0.0 turns -0.0 (which passes ">= 0") into 0.0: R_g = -0.0 would otherwise be a
    # trial id of its own beside R0, and its terrain a uniform draw from 0 to -0
    return float(_check(key, value, checks.number(low, high, open_low=low_open))) + 0.0


def _check(key: str, value: Any, rule: checks.Rule) -> Any:
    """``value`` if ``rule`` allows it, else a :class:`SpecError` in the vocabulary's words
    (a list or mapping shown as the YAML it was written as)."""
    if not rule.test(value):
        raise SpecError(f"{key} = {checks.refusal(_show(value), rule.allowed)}")
    return value


def _show(value: Any) -> str:
    return repr(value) if not isinstance(value, (dict, list)) else \
        " ".join(yaml.safe_dump(value, default_flow_style=True).split())
