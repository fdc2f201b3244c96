"""Contact feedback on the vertical body wave (pure: no rclpy).

The idea (He et al., IEEE T-RO 2025, arXiv:2411.07183): binary foot-contact sensors tell how
much of each intended basic active contact (bac) a leg really spent on the ground; the
deviation of the robot's mean *actual-to-ideal contact ratio* from its flat-ground value
measures how rugged the ground is, and a controller sets the vertical body wave's
amplitude A_v from it: the rougher (the more contact is missing), the larger A_v.

* :class:`ContactEstimator` integrates, per leg, the measured contact time inside each
  intended bac (a run of intended contact with no contact intended before and after it, as
  in :mod:`mt_robot.analysis.bacs`) and keeps the last ``window`` bacs per leg: the
  contact ratio ``tau_u / tau`` per leg and a running b-hat (the fraction of those bacs
  with no contact at all) with its Clopper-Pearson interval.
* :class:`FeedbackController` turns the ratios into A_v once per gait period::

      deviation = mean over legs of (r_flat(A_v of the bac) - tau_u / tau)
      r_flat(A) = reference - reference_slope * A       (the flat-ground ratio at A)
      A_v      <- clip(A_open + gain * deviation, 0, max_amplitude), moved at most
                  rate_limit * period per update

  **The sign.** On flat ground the wave itself shortens the bacs (0.90 -> 0.55 at
  A_v = 0.3 rad, N = 6, docs/sim.md), so comparing the ratio with the A_v = 0 reference
  would read the controller's own effect as rugged ground: A_v up, contact down, A_v up
  again, a positive feedback loop that ends at the bound. Each bac is therefore compared
  with the flat-ground ratio *at the amplitude it ran under*, so the deviation measures
  the ground, not the wave, and a rugged ground (contact worse than flat ground at the same
  A_v) raises A_v, as in He et al. The resulting loop has no gain from A_v to itself as
  long as the wave's effect on contact is the same on rough and flat ground.
* **Once per period.** A_v changes go through the gait's cross-fade (``ramp_time``); a
  fade per tick would never finish. One update per gait period, when every leg has had
  one more bac, lets each fade (1 s by default, the period 2 s) end before the next and
  gives the estimator a whole new bac per leg each time.
* :class:`GaitFeedback` is what runs it from a gait's ticks, for gait_node and for an
  in-process experiment trial alike: the controller fed each tick, a new A_v applied to the
  :class:`~mt_gait.gait.GaitRunner` (cross-faded), and the ``feedback/state`` values;
  :class:`ContactSource` reads the measured contacts from a JointState's names and values.
* **Stale data.** When the latest contact sample is older than :data:`STALE_AFTER` the
  integration stops (the bac in progress is not measured) and A_v is held; ``timeout`` s
  after the data went stale it returns to the open-loop value at the rate limit. The gait
  never waits for contacts.
"""
from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, replace
from typing import NamedTuple, Sequence

from mt_gait.gait import GaitRunner

#: s: a contact sample older than this is stale. 15 periods of the bridge's 60 Hz
#: ``contacts/measured`` and 25 of gait_node's 100 Hz tick: no scheduling hiccup of this
#: machine (single stalls near 90 ms) reaches it, while a stopped publisher does within a
#: quarter of a 1 s bac.
STALE_AFTER = 0.25

#: Controller modes, as reported on ``feedback/state`` and in the node's log.
WAITING, ACTIVE, HOLDING, TIMED_OUT = "waiting", "active", "holding", "timed out"
MODE_CODES = {WAITING: 0.0, ACTIVE: 1.0, HOLDING: 2.0, TIMED_OUT: 3.0}
#: ``feedback/state`` carries these after the leg names (``position``: their values).
STATE_NAMES = ("mean_ratio", "deviation", "b_hat", "vertical_amplitude", "mode")


@dataclass(frozen=True)
class FeedbackSettings:
    """The controller's gains and window; node parameters ``feedback_<name>`` (README.md,
    "Contact feedback", gives the reason for each default)."""

    gain: float = 1.0              # rad of A_v per unit of mean contact-ratio deviation
    window: int = 4                # bacs per leg the ratios and b-hat are taken over
    reference: float = 0.90        # flat-ground contact ratio at A_v = 0 (N = 6)
    reference_slope: float = 1.17  # its fall per rad of A_v (0.90 -> 0.55 at 0.3 rad)
    max_amplitude: float = 0.3     # rad, the largest A_v it sets
    rate_limit: float = 0.05       # rad/s, the fastest change of A_v
    timeout: float = 2.0           # s without contact data before A_v returns to open loop


def check_feedback_settings(settings: FeedbackSettings, pitch_limit: float,
                            open_loop_amplitude: float) -> None:
    """ValueError naming the setting when ``max_amplitude`` exceeds the body pitch joints'
    limit (``pitch_limit``, rad), or the gait's own A_v (``open_loop_amplitude``, the
    ``vertical_amplitude`` parameter) exceeds ``max_amplitude``; the single-value ranges
    are the node's descriptors."""
    if settings.max_amplitude > pitch_limit:
        raise ValueError(f"feedback_max_amplitude: {settings.max_amplitude} rad exceeds the "
                         f"body pitch joint limit {pitch_limit} rad")
    check_open_loop_amplitude(settings, open_loop_amplitude)


def check_open_loop_amplitude(settings: FeedbackSettings, amplitude: float) -> None:
    """ValueError when the gait's own A_v ``amplitude`` exceeds ``max_amplitude``: the
    controller would clamp it at its next update, a jump the rate limit does not bound."""
    if amplitude > settings.max_amplitude:
        raise ValueError(f"vertical_amplitude: {amplitude} rad exceeds "
                         f"feedback_max_amplitude {settings.max_amplitude} rad (with contact "
                         "feedback on, A_v stays within it)")


def body_pitch_limit(robot) -> float:
    """The smallest range of the body pitch joints of ``robot`` (rad; inf without any), the
    bound ``check_feedback_settings`` takes."""
    return min((min(j.upper, -j.lower) for j in robot.joints if j.kind == "pitch"),
               default=math.inf)


#: Where gait_node's measured contacts come from (its ``feedback_source`` values): topic.
SOURCES = {"contacts": "contacts/measured", "effort": "joint_states"}


class ContactSource:
    """Measured contacts from a JointState's names and values, as gait_node reads them.

    ``contacts``: ``contacts/measured``, a leg in contact where ``position >= 0.5``;
    ``effort``: ``joint_states``, where ``|effort|`` of the leg's ``<leg>_lift`` joint is at
    least ``threshold`` (N*m; 0: the analysis's default, twice the unloaded leg's torque).
    """

    def __init__(self, source: str, leg_names: Sequence[str], threshold: float = 0.0,
                 urdf: str = ""):
        self.topic = SOURCES[source]
        self.effort = source == "effort"
        self.wanted = tuple(f"{leg}_lift" for leg in leg_names) if self.effort \
            else tuple(leg_names)
        if self.effort and not threshold:
            from mt_robot.analysis.contacts import default_effort_threshold
            threshold = default_effort_threshold(urdf, tuple(leg_names))
        self.threshold = threshold
        self._order: tuple[tuple[str, ...], list[int]] | None = None  # names -> columns

    def missing(self, names: Sequence[str]) -> list[str]:
        """The wanted names that ``names`` lacks."""
        return [name for name in self.wanted if name not in names]

    def contacts(self, names: Sequence[str], position: Sequence[float],
                 effort: Sequence[float]) -> list[bool] | None:
        """Each leg's contact from one message (its columns cached per name list); None
        when a wanted name or the values are missing."""
        names = tuple(names)
        if self._order is None or self._order[0] != names:
            if self.missing(names):
                return None
            index = {name: k for k, name in enumerate(names)}
            self._order = (names, [index[name] for name in self.wanted])
        columns = self._order[1]
        values = effort if self.effort else position
        if len(values) != len(names):
            return None
        if self.effort:
            return [abs(values[k]) >= self.threshold for k in columns]
        return [values[k] >= 0.5 for k in columns]


class LatestContacts:
    """The newest contact sample per leg, written by a subscription callback and read by
    the tick thread (so guarded by a lock)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._sample: tuple[float, tuple[bool, ...]] | None = None

    def put(self, t: float, contacts: Sequence[bool]) -> None:
        """Store the sample taken at time ``t`` (s)."""
        with self._lock:
            self._sample = (t, tuple(contacts))

    def get(self, t: float) -> tuple[bool, ...] | None:
        """The newest sample if it is at most :data:`STALE_AFTER` older than ``t``."""
        with self._lock:
            sample = self._sample
        if sample is None or t - sample[0] > STALE_AFTER:
            return None
        return sample[1]


class SampleGrid:
    """Whether a contact source that publishes on a fixed grid of sim time (the bridge's
    ``publish_rate``) owes a sample stamped at or before a tick's time: its step is the
    difference of the two newest stamps seen, and only the next sample is awaited (with
    two or more missing the source has stopped, and waiting would not bring them).

    A lock-step simulator publishes each sample before the ``/clock`` of its time, but over
    DDS the sample may arrive after that ``/clock``; gait_node's tick waits for it, so that
    the controller sees what an in-process trial's does."""

    #: ns: stamps are ``round(steps * time_step * 1e9)``, so the grid's intervals differ by
    #: 1 ns; a stamp within this of the next grid point is that point.
    SLACK_NS = 1000

    def __init__(self):
        self._newest: int | None = None
        self._step: int | None = None

    def saw(self, stamp_ns: int) -> None:
        """A sample stamped ``stamp_ns`` arrived (an older or repeated one changes nothing)."""
        if self._newest is not None and stamp_ns <= self._newest:
            return
        if self._newest is not None:
            self._step = stamp_ns - self._newest
        self._newest = stamp_ns

    def owes(self, now_ns: int) -> bool:
        """True if the sample after the newest falls at or before ``now_ns`` and is the only
        one missing."""
        if self._step is None:
            return False
        due = self._newest + self._step - self.SLACK_NS
        return due <= now_ns < due + self._step


class ContactEstimator:
    """Actual-to-ideal contact ratio per leg over the last ``window`` bacs, and b-hat.

    :meth:`update` takes the intended contacts and the measured ones at each tick; between
    two ticks the measured state of the earlier one holds (zero-order hold, as the
    analysis's intervals do between samples).
    """

    def __init__(self, n_legs: int, window: int):
        self.n_legs = n_legs
        self._ratios = [deque(maxlen=window) for _ in range(n_legs)]
        self._open: list[list[float] | None] = [None] * n_legs  # [tau, tau_u] of a bac
        self._last: tuple[float, Sequence[bool], Sequence[bool] | None] | None = None

    def update(self, t: float, intended: Sequence[bool],
               measured: Sequence[bool] | None) -> list[tuple[int, float]]:
        """Advance to time ``t``; ``measured`` is None while contact data is stale. Returns
        the bacs that ended at ``t`` as ``(leg, tau_u / tau)``."""
        closed = []
        if self._last is None:  # a bac already in progress was not seen from its start
            self._last = (t, intended, measured)
            return closed
        last_t, last_intended, last_measured = self._last
        dt = t - last_t
        for leg in range(self.n_legs):
            bac = self._open[leg]
            if bac is not None and last_intended[leg]:
                if last_measured is None:
                    self._open[leg] = bac = None  # a gap in the data: unobserved
                else:
                    bac[0] += dt
                    bac[1] += dt if last_measured[leg] else 0.0
            if intended[leg] and not last_intended[leg]:
                self._open[leg] = [0.0, 0.0]
            elif last_intended[leg] and not intended[leg]:
                if bac is not None and bac[0] > 0.0:
                    ratio = bac[1] / bac[0]
                    self._ratios[leg].append(ratio)
                    closed.append((leg, ratio))
                self._open[leg] = None
        self._last = (t, intended, measured)
        return closed

    def resync(self) -> None:
        """Start afresh at the next :meth:`update` as at the first, the windows kept: after
        ticks it was not fed (a stopped gait), a bac open at the stop would close with the
        idle time inside it."""
        self._open = [None] * self.n_legs
        self._last = None

    def leg_ratios(self) -> list[float]:
        """Mean ``tau_u / tau`` of each leg's window (NaN for a leg with no bac yet)."""
        return [sum(r) / len(r) if r else math.nan for r in self._ratios]

    def counts(self) -> tuple[int, int]:
        """``(lost, observed)`` bacs in the windows of every leg."""
        observed = sum(len(r) for r in self._ratios)
        lost = sum(1 for r in self._ratios for ratio in r if ratio == 0.0)
        return lost, observed

    def b_hat(self) -> float:
        """Fraction of the windows' bacs with no contact (NaN before any bac)."""
        lost, observed = self.counts()
        return lost / observed if observed else math.nan

    def loss_rate(self, confidence: float = 0.95):
        """b-hat with its exact interval, :func:`mt_robot.analysis.stats.loss_rate`."""
        from mt_robot.analysis.stats import loss_rate  # scipy: only when asked for
        return loss_rate(*self.counts(), confidence)


class FeedbackController:
    """Sets A_v from the contact ratios once per gait period (see the module docstring).

    ``open_loop_amplitude`` is the gait's own A_v (the ``vertical_amplitude`` parameter),
    where the controller starts and to which it returns without data; ``period`` is the
    gait period (s) and may be changed between updates.
    """

    def __init__(self, settings: FeedbackSettings, n_legs: int, open_loop_amplitude: float,
                 period: float):
        self.settings = settings
        self.estimator = ContactEstimator(n_legs, settings.window)
        self.open_loop_amplitude = open_loop_amplitude
        self.amplitude = open_loop_amplitude  # A_v in force, rad
        self.period = period
        self.mode = WAITING
        self.deviation = math.nan  # mean deviation behind the last update
        self.updates = 0           # control updates so far (one per period)
        self._deviations = [deque(maxlen=settings.window) for _ in range(n_legs)]
        self._next_update: float | None = None
        self._last_data: float | None = None

    def reference(self, amplitude: float) -> float:
        """The flat-ground contact ratio at vertical amplitude ``amplitude``."""
        return self.settings.reference - self.settings.reference_slope * amplitude

    def update(self, t: float, intended: Sequence[bool],
               measured: Sequence[bool] | None) -> float:
        """Take the contacts at time ``t`` (``measured`` None when stale) and return the
        A_v to command (changed at most once per period)."""
        for leg, ratio in self.estimator.update(t, intended, measured):
            self._deviations[leg].append(self.reference(self.amplitude) - ratio)
        if measured is not None:
            self._last_data = t
        if self._next_update is None:
            self._next_update = t + self.period
        if t >= self._next_update:
            missed = math.floor((t - self._next_update) / self.period)
            self._next_update += (missed + 1) * self.period  # late ticks: stay on the grid
            self._step(t, measured is not None)
        return self.amplitude

    def resync(self) -> None:
        """The gait starts again after a stop: the estimator starts afresh
        (:meth:`ContactEstimator.resync`) and the next update is a period on."""
        self.estimator.resync()
        self._next_update = None

    def _step(self, t: float, fresh: bool) -> None:
        """One control update: the target A_v for the mode, then the rate limit."""
        stale_for = math.inf if self._last_data is None else t - self._last_data
        deviations = [sum(d) / len(d) for d in self._deviations if d]
        if not fresh and stale_for > self.settings.timeout:
            self.mode = WAITING if self._last_data is None else TIMED_OUT
            target = self.open_loop_amplitude
        elif not fresh:
            self.mode, target = HOLDING, self.amplitude
        elif len(deviations) < len(self._deviations):  # a leg without a bac yet
            self.mode, target = WAITING, self.amplitude
        else:
            self.mode = ACTIVE
            self.deviation = sum(deviations) / len(deviations)
            target = self.open_loop_amplitude + self.settings.gain * self.deviation
        step = self.settings.rate_limit * self.period
        limited = min(max(target, self.amplitude - step), self.amplitude + step)
        self.amplitude = min(max(limited, 0.0), self.settings.max_amplitude)
        self.updates += 1


class TickResult(NamedTuple):
    """What one :meth:`GaitFeedback.tick` did: a control update ran (``updated``; then
    ``feedback/state`` is due), and it changed the gait's A_v (``changed``; then
    ``gait_parameters`` is due)."""

    updated: bool
    changed: bool


class GaitFeedback:
    """A :class:`FeedbackController` driving a :class:`~mt_gait.gait.GaitRunner`'s A_v:
    what gait_node does at each tick, and an in-process experiment trial with it
    (``mt_sim_bridge.experiment.trial``), so both run one code path.

    At each tick the controller takes the intended and the measured contacts; when its
    once-per-period update sets a new A_v, the runner cross-fades to it through
    :meth:`~mt_gait.gait.GaitRunner.set_params` from that tick's time.
    """

    def __init__(self, settings: FeedbackSettings, n_legs: int, params):
        self.settings, self.n_legs = settings, n_legs
        self.restart(params)

    def restart(self, params) -> None:
        """A new controller from the gait parameters ``params``' open-loop A_v and period
        (at start-up, after a clock jump)."""
        self.controller = FeedbackController(self.settings, self.n_legs,
                                             params.vertical_amplitude, params.period)
        self._updates = 0

    def tick(self, runner: GaitRunner, t: float, intended: Sequence[bool],
             measured: Sequence[bool] | None) -> TickResult:
        """Feed the contacts at time ``t`` (``measured`` None when stale) and apply a new
        A_v to ``runner``."""
        controller = self.controller
        amplitude = controller.update(t, intended, measured)
        if controller.updates == self._updates:
            return TickResult(False, False)
        self._updates = controller.updates
        if amplitude == runner.params.vertical_amplitude:
            return TickResult(True, False)
        runner.set_params(t, replace(runner.params, vertical_amplitude=amplitude))
        return TickResult(True, True)

    def resync(self) -> None:
        """The gait starts again after a stop (:meth:`FeedbackController.resync`)."""
        self.controller.resync()

    def state_values(self) -> list[float]:
        """``feedback/state``'s ``position``: each leg's ratio, then :data:`STATE_NAMES`."""
        estimator, controller = self.controller.estimator, self.controller
        ratios = estimator.leg_ratios()
        known = [r for r in ratios if r == r]
        mean = sum(known) / len(known) if known else math.nan
        return [*ratios, mean, controller.deviation, estimator.b_hat(), controller.amplitude,
                MODE_CODES[controller.mode]]
