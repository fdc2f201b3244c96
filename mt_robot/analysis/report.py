"""The bac report of one run: bacs, cycles, transport and statistics (pure).

:func:`analyze` turns :class:`~mt_robot.analysis.run.RunData` into a :class:`Report`,
computing whatever the bag allows and listing in :attr:`Report.missing` what it does not
allow and why (a topic absent, the gait never started, no v_open). Writing the tables,
plots and JSON is in :mod:`mt_robot.analysis.output`.

``v_open`` (the open-loop velocity: how fast the gait would carry the robot with every bac
complete) comes from, in this order: the ``--v-open`` option; a ``v_open`` entry of
``gait_parameters``, then of ``sim_settings`` (at any depth of the JSON); else it is
measured on the run as the median velocity of its clean cycles (every bac observed, none
lost, each at least 95 % of tau); where no cycle is clean, as the 90 % quantile of the
cycle velocities (the speed of the run's best cycles, an estimate from below). In the
simulator no cycle is clean even on flat ground (feet land late: the mean tau_u / tau of
fig4's flat-ground references is 0.49 to 0.94), so there it is the quantile; the experiments measure their flat-ground reference
themselves (:func:`mt_sim_bridge.experiment.measure.reference_fields`). Pass ``--v-open`` (for instance the value ``matter-transport
sim calibrate`` measured) to compare against the open-loop velocity proper.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from mt_robot.analysis import motion, stats, stretch
from mt_robot.analysis.limits import LimitExcursions, limit_excursions
from mt_robot.analysis.bacs import Bac, extract_bacs
from mt_robot.analysis.contacts import (Contacts, default_effort_threshold, effort_contacts,
                                        measured_contacts)
from mt_robot.analysis.run import INTENDED, ODOM, TOPIC_TYPES, RunData, wrong_type

CONTACT_SOURCES = ("auto", "measured", "effort")
DEFAULT_DISTANCES = (0.1, 0.2, 0.5, 1.0)
#: Quantile of the cycle velocities taken as v_open when no cycle is clean.
V_OPEN_QUANTILE = 0.9


@dataclass(frozen=True)
class Options:
    """What the user may choose (``matter-transport analyze`` options)."""

    contacts: str = "auto"                 # auto: measured if present, else effort
    effort_threshold: float | None = None  # N*m; None: from the URDF
    v_open: float | None = None            # m/s; None: from the bag or measured
    distances: tuple[float, ...] = DEFAULT_DISTANCES  # m, for T_[D]
    confidence: float = 0.95
    measure_from: str = stretch.GAIT_START  # or stretch.PAD_EXIT (mt_robot.analysis.stretch)


@dataclass
class Report:
    """Everything computed from one run; ``missing`` says what could not be, and why.
    Times in ns, lengths in m; ``boundaries`` are the cycle start times."""

    run: RunData
    options: Options
    legs: tuple[str, ...] = ()
    contacts: Contacts | None = None
    bacs: list[Bac] = field(default_factory=list)
    t0: int | None = None                 # ns, the gait start (phase origin)
    t0_source: str = ""
    period: int | None = None             # ns, the first period in force
    period_source: str = ""
    direction: float = 1.0
    boundaries: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cycles: list[motion.Cycle] = field(default_factory=list)
    v_open: float | None = None
    v_open_source: str = ""
    transport: tuple[np.ndarray, np.ndarray] | None = None
    transport_times: list[tuple[float, float | None]] = field(default_factory=list)
    # the measured stretch: its start (ns; None when it never started or is unknown) and
    # the head's displacement from the gait's start there (m)
    stretch_start: int | None = None
    stretch_offset: float = 0.0
    loss: stats.LossRate | None = None
    velocity_ratio: stats.Distribution | None = None
    limits: LimitExcursions | None = None   # the joints past their URDF limits
    missing: list[str] = field(default_factory=list)

    @property
    def observed(self) -> list[Bac]:
        return [b for b in self.bacs if b.observed]

    @property
    def ratios(self) -> np.ndarray:
        """``tau_u / tau`` of the observed bacs."""
        return np.array([b.ratio for b in self.observed], dtype=float)

    @cached_property
    def fit(self) -> stats.FitTest | None:
        """The fit of the observed ``tau_u / tau`` to G (:func:`stats.duration_fit`), when
        first asked for: a sweep's rows never ask, and the test's scipy.stats import would
        be most of a worker's start-up."""
        return stats.duration_fit(self.ratios, self.contact_resolution)

    @property
    def contact_resolution(self) -> float:
        """The step ``tau_u / tau`` is measured in: the contact samples' period over the
        observed bacs' median duration (0 without them)."""
        observed = self.observed
        if self.contacts is None or len(self.contacts.stamps) < 2 or not observed:
            return 0.0
        period = float(np.median(np.diff(self.contacts.stamps)))
        return period / float(np.median([b.tau for b in observed]))

    @property
    def velocity_ratios(self) -> np.ndarray:
        """``v / v_open`` per measured cycle (empty without v_open)."""
        if not self.v_open:
            return np.zeros(0)
        return np.array([c.velocity / self.v_open for c in self.cycles], dtype=float)

    @property
    def partial(self) -> bool:
        """True when something is missing or the bag was not closed."""
        return bool(self.missing) or not self.run.complete


def find_value(document, key: str):
    """The first ``key`` entry in a JSON document, searching nested objects depth first."""
    if isinstance(document, dict):
        if key in document:
            return document[key]
        for value in document.values():
            found = find_value(value, key)
            if found is not None:
                return found
    return None


def analyze(run: RunData, options: Options = Options()) -> Report:
    """Compute the report of ``run``."""
    report = Report(run, options)
    if run.unread_files:
        report.missing.append(f"the other files of this split bag ({', '.join(run.unread_files)}"
                              "): only this one was read; analyze the bag folder to read all")
    gait = run.gait_parameters[-1][1] if run.gait_parameters else {}
    direction = gait.get("direction", 1)
    report.direction = -1.0 if direction == -1 else 1.0
    intended = run.intended
    if intended is None:
        report.missing.append(f"{_absent(run, INTENDED)}: no bacs and no cycles")
    else:
        report.legs = intended.names
        _bacs(report, gait)
    _motion(report)
    _statistics(report)
    _limits(report)
    return report


def _limits(report: Report) -> None:
    """The joints past their limits on the measured stretch (from the start line with
    ``pad_exit``, none if it was never reached; else from the gait's start, or the whole
    bag when that is not known), where the bag has the positions and a URDF to read the
    limits from."""
    run = report.run
    pad_exit = report.options.measure_from == stretch.PAD_EXIT
    start = report.stretch_start if pad_exit else report.t0
    if run.joint_states is None or run.robot_description is None or \
            (pad_exit and start is None):
        return
    try:
        report.limits = limit_excursions(run.robot_description, run.joint_states, start)
    except ValueError as err:
        report.missing.append(f"{err}: joint limits not available")


def _absent(run: RunData, kind: str) -> str:
    """Why topic ``kind`` has no data: not in the bag, of another type, or recorded with
    no message that decodes (the problems say why)."""
    name = run.namespace + kind
    if name not in run.topics:
        return f"no {kind}"
    if run.topics[name] != TOPIC_TYPES[kind]:
        return wrong_type(name, run.topics[name]).removesuffix(": not used")
    return f"{kind} recorded but none of its messages usable"


def _choose_contacts(report: Report) -> Contacts | None:
    try:
        return _contacts(report)
    except ValueError as err:   # a source without some of the bag's legs
        report.missing.append(f"{err}: tau_u, c1 and b-hat are not available")
        return None


def _contacts(report: Report) -> Contacts | None:
    run, options, legs = report.run, report.options, report.legs
    if options.contacts in ("auto", "measured") and run.measured is not None:
        return measured_contacts(run.measured, legs)
    if options.contacts == "measured":
        report.missing.append("no contacts/measured (asked for with --contacts measured): "
                              "tau_u, c1 and b-hat are not available")
        return None
    if run.joint_states is None or np.isnan(run.joint_states.effort).all():
        report.missing.append("neither contacts/measured nor joint_states efforts: tau_u, c1 "
                              "and b-hat are not available")
        return None
    threshold = options.effort_threshold
    if threshold is None:
        if run.robot_description is None:
            report.missing.append("contacts from joint_states need a threshold: the bag has "
                                  "no robot_description; pass --effort-threshold")
            return None
        threshold = default_effort_threshold(run.robot_description, legs)
    return effort_contacts(run.joint_states, legs, threshold)


def _bacs(report: Report, gait: dict) -> None:
    run, intended = report.run, report.run.intended
    flags = np.nan_to_num(intended.position) >= 0.5
    if motion.gait_start(intended.stamps, flags) is None:
        report.missing.append("the gait never started (every leg intended down throughout): "
                              "no bacs")
        return
    report.t0, report.t0_source = motion.gait_origin(run.gait_parameters, intended.stamps,
                                                     flags)
    schedule = motion.period_schedule(run.gait_parameters, intended.stamps,
                                      intended.log_times)
    if schedule:
        report.period, report.period_source = schedule[0][1], "gait_parameters"
    else:
        report.period = motion.estimated_period(intended.stamps, flags)
        report.period_source = "median time between a leg's bac starts"
        schedule = [(report.t0, report.period)] if report.period else []
    if schedule:
        report.boundaries = motion.cycle_boundaries(report.t0, int(intended.stamps[-1]),
                                                    schedule)
    else:
        report.missing.append("no usable period in gait_parameters and too few bacs to "
                              "tell the period: no cycles")
    report.contacts = contacts = _choose_contacts(report)
    report.bacs = extract_bacs(
        report.legs, intended.stamps, flags,
        contacts.stamps if contacts else None, contacts.flags if contacts else None,
        report.boundaries)


def _motion(report: Report) -> None:
    run = report.run
    if run.odom is None:
        report.missing.append(f"{_absent(run, ODOM)}: no displacement, velocity or "
                              "transport time")
        return
    t0 = report.t0 if report.t0 is not None else int(run.odom.stamps[0])
    times, displacement = motion.transport_curve(run.odom, t0, report.direction)
    report.transport = (times, displacement)
    late = motion.starts_late(run.odom, t0)
    if late is not None:   # the position at the start is not known: T_[D] would be short
        report.missing.append(f"odom starts {late:.3f} s after the gait's start (recorded "
                              "late?): the displacement counts from its first sample, and "
                              "there are no transport times")
    if len(report.boundaries) > 1:
        report.cycles = motion.cycles(report.boundaries, run.odom, report.bacs,
                                      report.direction)
    if report.options.measure_from == stretch.PAD_EXIT:
        line_known = _from_pad_exit(report, t0, late is None)
    else:
        report.stretch_start, line_known = t0, True
    if late is None and report.stretch_start is not None:
        offset, start = report.stretch_offset, (report.stretch_start - t0) / motion.NS
        report.transport_times = [
            (d, None if t is None else t - start) for d, t in zip(
                report.options.distances, motion.transport_times(
                    times, displacement, [offset + d for d in report.options.distances]))]
    elif late is None and line_known:   # the robot never reached the start line
        report.transport_times = [(d, None) for d in report.options.distances]
    _v_open(report)


def _from_pad_exit(report: Report, t0: int, start_known: bool) -> bool:
    """Start the measured stretch where the head crosses the pad's start line
    (:mod:`~mt_robot.analysis.stretch`), leaving out the bacs and cycles that start before
    it; with no pad, URDF or start position to place the line, or no crossing, nothing
    is measured. Returns whether the line could be placed."""
    run, odom = report.run, report.run.odom
    pad = stretch.flat_pad((run.sim_settings or {}).get("terrain"))
    why, placed = None, False
    if not start_known:
        why = "the head's position at the gait's start is not known"
    elif not report.legs:
        why = "no legs known (no contacts/intended) to tell the feet's reach"
    elif pad is None:
        why = "sim_settings has no terrain pad (not a simulator's bag?)"
    elif run.robot_description is None:
        why = "the bag has no robot_description to tell the feet's reach"
    else:
        try:
            reach = stretch.foot_reach(run.robot_description, report.legs)
        except ValueError as err:
            why = str(err)
    if why is None:
        x_start = float(np.interp(t0, odom.stamps, odom.x))
        report.stretch_offset = offset = stretch.pad_exit_distance(
            pad, reach, x_start, report.direction)
        crossing = motion.transport_times(*report.transport, [offset])[0]
        if crossing is not None:
            report.stretch_start = start = t0 + round(crossing * motion.NS)
            report.bacs = [b for b in report.bacs if b.start >= start]
            report.cycles = [c for c in report.cycles if c.start >= start]
            return True
        placed = True
        why = (f"the robot never reached the start line (its feet reach {reach:.3f} m from the "
               f"head: the head had to travel {offset:.3f} m, it travelled "
               f"{float(np.max(report.transport[1], initial=0.0)):.3f} m)")
    report.missing.append(f"--measure-from pad_exit: {why}: no bacs, cycles or transport "
                          "times measured")
    report.bacs, report.cycles = [], []
    return placed


def _v_open(report: Report) -> None:
    run, options = report.run, report.options
    if options.v_open is not None:
        report.v_open, report.v_open_source = options.v_open, "--v-open"
        return
    gait = run.gait_parameters[-1][1] if run.gait_parameters else {}
    for source, document in (("gait_parameters", gait), ("sim_settings", run.sim_settings)):
        value = find_value(document, "v_open")
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
            report.v_open, report.v_open_source = float(value), source
            return
    clean = [c.velocity for c in report.cycles if c.clean]
    if clean and float(np.median(clean)) > 0:
        report.v_open = float(np.median(clean))
        report.v_open_source = f"median velocity of the {len(clean)} clean cycles"
        return
    velocities = [c.velocity for c in report.cycles]
    if velocities and float(np.quantile(velocities, V_OPEN_QUANTILE)) > 0:
        report.v_open = float(np.quantile(velocities, V_OPEN_QUANTILE))
        report.v_open_source = (f"{V_OPEN_QUANTILE:.0%} quantile of the {len(velocities)} "
                                "cycle velocities (no clean cycle)")
        return
    why = "no cycle moved forward" if report.cycles else "no cycles to measure it on"
    report.missing.append(f"no v_open: none in the bag and {why}; pass --v-open")


def _statistics(report: Report) -> None:
    # v / v_open needs the cycles and v_open only, not the contacts
    report.velocity_ratio = stats.describe(report.velocity_ratios)
    observed = report.observed
    if report.bacs and not observed:
        return  # why is already in missing (no contact source)
    lost = sum(1 for b in observed if b.lost)
    report.loss = stats.loss_rate(lost, len(observed), report.options.confidence)
