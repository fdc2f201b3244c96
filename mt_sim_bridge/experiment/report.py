"""The figures' data and the tables of a sweep's results folder (pure: no rclpy, no plots).

Reads what ``matter-transport experiment run`` wrote (README.md, "Experiments", the
results schema): ``trials.jsonl`` (one document per finished trial: the columns of
``trials.csv`` and the list-valued fields), ``v_open.json`` and ``spec.yaml``. It then
groups the trials by (gait, N, R_g) and summarises the transport time T_[D] in gait
periods.

**Trials that did not reach D are never dropped.** A trial that ended (stalled at the
period cap, rolled over, left the terrain) before its head travelled D took longer than
the periods it ran, so its T_[D] is *right-censored*: it enters every statistic at the
periods it ran (the cap, for a stalled trial), and every statistic that a censored value
can move is flagged: the mean and the quantiles are then lower bounds of the true ones,
and the standard deviation is that of the censored sample. The tables count the reached
trials and each way of not reaching.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mt_robot.analysis import stats
from mt_robot.analysis.limits import TOLERANCE as LIMIT_TOLERANCE
from mt_robot.analysis.stretch import GAIT_START, PAD_EXIT
from mt_robot.contract.paramfile import NotText, read_text
from mt_sim_bridge.experiment.results import JSONL_FILE, SPEC_FILE, V_OPEN_FILE, read_rows
from mt_sim_bridge.experiment.spec import SpecError, distance_label, load_spec
from mt_sim_bridge.sim.outcome import LEFT_TERRAIN, REACHED, ROLLED_OVER, STALLED

#: The outcomes in the order the tables show them.
OUTCOMES = (REACHED, STALLED, ROLLED_OVER, LEFT_TERRAIN)
#: The distance of the headline transport time T_[D] (m): the paper's D = 60 cm.
HEADLINE_DISTANCE = 0.6


class ResultsError(ValueError):
    """A results folder that cannot be reported on; the message names the file."""


@dataclass(frozen=True)
class Trial:
    """What the report uses of one finished trial's trials.jsonl document.

    ``periods_to`` maps each distance D (m) to the gait periods the head needed to travel
    it, or None when it did not. ``v_over_v_open`` is per cycle, ``tau_u_ratio`` per bac.
    """

    trial_id: str
    gait: str
    n_modules: int
    rugosity: float
    seed: int
    outcome: str
    periods_run: float
    periods_to: dict[float, float | None]
    v_open: float | None
    bag: str
    v_over_v_open: tuple[float, ...] = ()
    tau_u_ratio: tuple[float, ...] = ()
    speed_bl_per_cycle: float | None = None   # the bridge's steady speed, body lengths/cycle
    # the largest excursion of a joint past its URDF limit (rad or m) and the share of the
    # samples with one past by more than the tolerance (None in results from before)
    past_limit_max: float | None = None
    past_limit_share: float | None = None
    # the share of the weight the terrain carries that rests on links other than the feet
    # (None: before)
    body_load_share: float | None = None
    # each leg pair's observed and lost bacs, head first (empty in results from before)
    bacs_per_pair: tuple[int, ...] = ()
    lost_per_pair: tuple[int, ...] = ()

    @property
    def group(self) -> tuple[str, float, int]:
        """(gait, R_g, N): the cell of the sweep this trial belongs to."""
        return self.gait, self.rugosity, self.n_modules


@dataclass
class Results:
    """A results folder: its trials, v_open.json and spec.yaml."""

    folder: Path
    trials: list[Trial]
    distances: tuple[float, ...]
    v_open: dict = field(default_factory=dict)
    spec: dict = field(default_factory=dict)

    def groups(self) -> dict[tuple[str, float, int], list[Trial]]:
        """Trials by (gait, R_g, N), in sorted order of the keys."""
        order = {gait: index for index, gait in enumerate(self.gaits)}
        cells: dict[tuple[str, float, int], list[Trial]] = {}
        for trial in sorted(self.trials, key=lambda t: (order[t.gait], t.group, t.seed)):
            cells.setdefault(trial.group, []).append(trial)
        return cells

    @property
    def gaits(self) -> list[str]:
        """Gait names, the baseline first: gaits without overrides in the spec (the params
        file's gait as it is), then the others, each set by name (spec.yaml is canonical,
        its keys sorted, so the spec's own order is not kept)."""
        overrides = self.spec.get("gaits") or {}
        return sorted({t.gait for t in self.trials},
                      key=lambda gait: (bool(overrides.get(gait)), gait))

    @property
    def rugosities(self) -> list[float]:
        return sorted({t.rugosity for t in self.trials})

    @property
    def sizes(self) -> list[int]:
        return sorted({t.n_modules for t in self.trials})


def _float(value) -> float | None:
    return None if value is None else float(value)


def _counts(document: dict, key: str) -> tuple[int, ...]:
    """A list of counts (non-negative integers) of a document; () where it has none."""
    values = document.get(key) or []
    if not isinstance(values, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in values):
        raise ValueError(f"{key} is {values!r}, not a list of counts")
    return tuple(values)


def _check_pairs(trial: Trial) -> None:
    """ValueError unless the per-pair counts are absent or one per leg pair, with no more
    lost than observed."""
    pairs = {len(trial.bacs_per_pair), len(trial.lost_per_pair)}
    if pairs != {0} and pairs != {trial.n_modules}:
        raise ValueError(f"bacs_per_pair and lost_per_pair have {sorted(pairs)} entries, "
                         f"not one per leg pair ({trial.n_modules})")
    if any(lost > observed for observed, lost in zip(trial.bacs_per_pair,
                                                     trial.lost_per_pair)):
        raise ValueError(f"lost_per_pair {list(trial.lost_per_pair)} exceeds bacs_per_pair "
                         f"{list(trial.bacs_per_pair)}")


def _trial(document: dict, distances: tuple[float, ...], path: Path) -> Trial:
    """A Trial of one trials.jsonl document; ResultsError when a value is missing or bad."""
    try:
        periods_to = document["periods_to"]
        trial = Trial(
            trial_id=document["trial_id"], gait=document["gait"],
            n_modules=int(document["n_modules"]), rugosity=float(document["rugosity"]),
            seed=int(document["seed"]), outcome=document["outcome"],
            periods_run=float(document["periods_run"]),
            periods_to={d: _float(periods_to[distance_label(d)]) for d in distances},
            v_open=_float(document.get("v_open")),
            bag=document.get("bag") or "",
            v_over_v_open=tuple(float(v) for v in document.get("v_over_v_open") or ()),
            tau_u_ratio=tuple(float(v) for v in document.get("tau_u_ratio") or ()),
            speed_bl_per_cycle=_float(document.get("speed_bl_per_cycle")),
            past_limit_max=_float(document.get("past_limit_max")),
            past_limit_share=_float(document.get("past_limit_share")),
            body_load_share=_float(document.get("body_load_share")),
            bacs_per_pair=_counts(document, "bacs_per_pair"),
            lost_per_pair=_counts(document, "lost_per_pair"))
        _check_pairs(trial)
        return trial
    except (KeyError, TypeError, ValueError) as error:
        raise ResultsError(f"{path}: trial {document.get('trial_id')!r}: bad or missing value "
                           f"({type(error).__name__}: {error})") from None


def load_results(folder) -> Results:
    """Read a results folder; raises :class:`ResultsError` naming what is unusable.

    The trials are the documents of trials.jsonl (every column of trials.csv and the
    lists), read by the engine's reader, which leaves out a last line cut short: a folder
    can be reported on while its sweep still runs. A trial id that appears twice counts
    once, with its last document.
    """
    folder = Path(folder)
    path = folder / JSONL_FILE
    if not path.exists():
        raise ResultsError(f"{path}: no such file (is {folder} the --out folder of "
                           f"`matter-transport experiment run`?)")
    try:
        rows = read_rows(folder)
    except json.JSONDecodeError as error:
        raise ResultsError(f"{path}: a line is not JSON ({error.msg})") from None
    except (NotText, OSError) as error:
        raise ResultsError(_unreadable(path, error)) from None
    line = next((k for k, row in enumerate(rows, 1) if not isinstance(row, dict)), None)
    if line is not None:
        raise ResultsError(f"{path}: line {line} is not a JSON object of a trial's fields")
    documents = {d.get("trial_id"): d for d in rows}
    if not documents:
        raise ResultsError(f"{path}: no finished trial yet")
    hashes = sorted({str(d.get("spec_hash")) for d in documents.values()})
    if len(hashes) > 1:
        raise ResultsError(f"{path}: holds trials of {len(hashes)} specs "
                           f"({', '.join(hashes)}); report one spec per folder")
    spec = _read_spec(folder / SPEC_FILE)
    distances = tuple(sorted(float(d) for d in spec.get("distances") or
                             next(iter(documents.values())).get("periods_to") or ()))
    trials = [_trial(d, distances, path) for d in documents.values()]
    odd = sorted({t.outcome for t in trials} - set(OUTCOMES))
    if odd:
        raise ResultsError(f"{path}: unknown outcome(s) {', '.join(odd)}; expected one of "
                           f"{', '.join(OUTCOMES)}")
    return Results(folder, trials, distances, _read_v_open(folder / V_OPEN_FILE), spec)


def _read_v_open(path: Path) -> dict:
    """v_open.json: an object of ``gait/N`` entries, each an object ({} when there is
    none)."""
    if not path.exists():
        return {}
    try:
        document = json.loads(read_text(path))
    except json.JSONDecodeError as error:
        raise ResultsError(f"{path}: not valid JSON ({error.msg})") from None
    except (NotText, OSError) as error:
        raise ResultsError(_unreadable(path, error)) from None
    if not isinstance(document, dict) or \
            not all(isinstance(entry, dict) for entry in document.values()):
        raise ResultsError(f"{path}: expected a JSON object of gait/N entries, each an object "
                           "of the reference's figures")
    return document


def _read_spec(path: Path) -> dict:
    """spec.yaml, the spec in force, checked as ``experiment run`` checks a spec ({} when
    there is none: the trials' own fields then say what was run)."""
    if not path.exists():
        return {}
    try:
        return load_spec(str(path), in_force=True).as_dict()
    except SpecError as error:
        raise ResultsError(str(error)) from None


def _unreadable(path: Path, error: Exception) -> str:
    if isinstance(error, NotText):
        return f"{path}: {error}"
    return f"{path}: cannot be read ({getattr(error, 'strerror', None) or error})"



# ---------------------------------------------------------------- censored statistics


@dataclass(frozen=True)
class Quantity:
    """A statistic and whether censored values move it: then it is a lower bound (a mean,
    a quantile: ``≥``), or with ``bound`` False (a standard deviation) that of the censored
    sample, which the true one may be above or below (``≈``)."""

    value: float | None
    censored: bool = False
    bound: bool = True

    def text(self, digits: int = 3) -> str:
        if self.value is None:
            return "–"
        mark = ("≥ " if self.bound else "≈ ") if self.censored else ""
        return mark + f"{self.value:.{digits}g}"


@dataclass(frozen=True)
class TransportTimes:
    """T_[D] of a set of trials, not-reached ones censored at the periods they ran."""

    n: int
    reached: int
    mean: Quantity
    sd: Quantity
    median: Quantity
    q25: Quantity
    q75: Quantity
    outcomes: dict[str, int]
    minimum: float | None = None   # of the sample, censored values where they stopped
    maximum: float | None = None

    @property
    def censored(self) -> int:
        return self.n - self.reached

    @property
    def iqr(self) -> Quantity:
        """q75 - q25: a lower bound when only q75 is censored; unknown (None) when q25 is
        too, since both may rise by any amount."""
        if self.q25.value is None or self.q25.censored:
            return Quantity(None)
        return Quantity(self.q75.value - self.q25.value, self.q75.censored)


def _quantile(values: np.ndarray, first_censored: int, q: float) -> Quantity:
    """numpy's linear quantile of sorted ``values``; censored when its upper neighbour is at
    or after the first censored value (the true values there are larger, so the order
    statistics from that index on can only rise)."""
    position = (len(values) - 1) * q
    upper = math.ceil(position)
    return Quantity(float(np.quantile(values, q)), upper >= first_censored)


def transport_times(times: list[float | None], caps: list[float],
                    outcomes: list[str] | None = None) -> TransportTimes:
    """Statistics of T_[D]: ``times[i]`` the periods trial i needed (None: not reached),
    ``caps[i]`` the periods it ran (where a not-reached trial is censored)."""
    n = len(times)
    counts = Counter(outcomes or ())
    if n == 0:
        none = Quantity(None)
        return TransportTimes(0, 0, none, none, none, none, none, dict(counts))
    values = np.array([cap if t is None else t for t, cap in zip(times, caps)], dtype=float)
    censored = np.array([t is None for t in times])
    # sort by value, a censored value after a reached one of the same value
    order = np.lexsort((censored, values))
    values, censored = values[order], censored[order]
    first = int(np.argmax(censored)) if censored.any() else n
    any_censored = bool(censored.any())
    # one trial has no sample sd (None, not 0: the model comparison would read 0 as no
    # spread); equal times (flat ground: every seed the same) have none, where numpy's std
    # of equal floats is a rounding residue (5e-16) that would read as a spread
    sd = None if n == 1 else float(values.std(ddof=1)) if values[0] != values[-1] else 0.0
    return TransportTimes(
        n, int(n - censored.sum()), Quantity(float(values.mean()), any_censored),
        Quantity(sd, any_censored, bound=False), _quantile(values, first, 0.5),
        _quantile(values, first, 0.25), _quantile(values, first, 0.75), dict(counts),
        float(values[0]), float(values[-1]))


def trial_times(trials: list[Trial], distance: float) -> TransportTimes:
    """T_[distance] of simulated trials, each one's outcome taken at that distance:
    ``reached`` where it got there, else its own (which is at its largest distance: one
    that got 30 cm and stalled short of 60 cm was counted stalled at 30 cm too)."""
    times = [t.periods_to.get(distance) for t in trials]
    return transport_times(times, [t.periods_run for t in trials],
                           [t.outcome if time is None else REACHED
                            for t, time in zip(trials, times)])


# ---------------------------------------------------------------- loss rate and speeds


@dataclass(frozen=True)
class Loss:
    """b-hat of a (gait, R_g) pooled over its trials' bacs, with the analysis' interval and
    the KS test of the non-lost tau_u / tau against U(0, 1)."""

    gait: str
    rugosity: float
    trials: int
    rate: stats.LossRate | None
    fit: stats.FitTest | None
    ratios: np.ndarray


def pooled_loss(trials: list[Trial], confidence: float = 0.95,
                resolution: float = 0.0) -> Loss:
    """b-hat over every bac of ``trials`` (from the per-bac tau_u / tau lists), and their
    fit to G allowing for the step ``resolution`` they were measured in
    (:func:`~mt_robot.analysis.stats.duration_fit`)."""
    ratios = np.array([r for t in trials for r in t.tau_u_ratio], dtype=float)
    rate = stats.loss_rate(int(np.count_nonzero(ratios == 0.0)), len(ratios), confidence)
    return Loss(trials[0].gait, trials[0].rugosity, len(trials), rate,
                stats.duration_fit(ratios, resolution), ratios)


def losses(results: Results, resolutions: dict[str, float] | None = None
           ) -> dict[tuple[str, float], Loss]:
    """Pooled b-hat per (gait, R_g), over every N and seed (the model's b is a property of
    the terrain and the gait's contacts, not of N); ``resolutions``: each gait's step of
    tau_u / tau (none: 0)."""
    cells: dict[tuple[str, float], list[Trial]] = {}
    for (gait, rugosity, _), trials in results.groups().items():
        cells.setdefault((gait, rugosity), []).extend(trials)
    steps = resolutions or {}
    return {key: pooled_loss(trials, resolution=steps.get(key[0], 0.0))
            for key, trials in cells.items()}


def speed_ratios(trials: list[Trial]) -> np.ndarray:
    """Every cycle's v / v_open over ``trials``."""
    return np.array([v for t in trials for v in t.v_over_v_open], dtype=float)


@dataclass(frozen=True)
class Speeds:
    """The trials' speeds (``speed_bl_per_cycle``, body lengths per cycle) across seeds:
    how many have one, their mean, sample standard deviation and variance."""

    n: int
    mean: float | None
    sd: float | None
    variance: float | None


def trial_speeds(trials: list[Trial]) -> Speeds:
    """Mean and spread across ``trials`` of their speeds (a trial without one left out)."""
    values = np.array([t.speed_bl_per_cycle for t in trials
                       if t.speed_bl_per_cycle is not None], dtype=float)
    if not len(values):
        return Speeds(0, None, None, None)
    variance = float(values.var(ddof=1)) if len(values) > 1 else None
    return Speeds(len(values), float(values.mean()), None if variance is None
                  else math.sqrt(variance), variance)


@dataclass(frozen=True)
class SpeedComparison:
    """One gait's speeds in a cell (R_g, N) against the baseline gait's (the first of
    :attr:`Results.gaits`): the relative gain of the mean speed, mean / baseline mean - 1,
    and the relative reduction of the variance across seeds, 1 - variance / baseline's."""

    gait: str
    rugosity: float
    n_modules: int
    speeds: Speeds
    baseline: Speeds

    @property
    def gain(self) -> float | None:
        if self.speeds.mean is None or not self.baseline.mean:
            return None
        return self.speeds.mean / self.baseline.mean - 1.0

    @property
    def variance_reduction(self) -> float | None:
        if self.speeds.variance is None or not self.baseline.variance:
            return None
        return 1.0 - self.speeds.variance / self.baseline.variance


def speed_comparisons(results: Results) -> list[SpeedComparison]:
    """Every cell's speeds per gait against the baseline's in the same R_g and N."""
    groups, baseline = results.groups(), results.gaits[0]
    return [SpeedComparison(gait, rugosity, n, trial_speeds(trials),
                            trial_speeds(groups.get((baseline, rugosity, n), [])))
            for (gait, rugosity, n), trials in groups.items()]


SPEED_COLUMNS = ["gait", "rugosity", "N", "trials", "mean_bl_per_cycle", "sd", "variance",
                 "baseline", "gain_over_baseline", "variance_reduction_over_baseline"]


def speed_rows(results: Results) -> list[list]:
    """The speed table as CSV rows (SPEED_COLUMNS); empty cells where a figure is
    unknown."""
    baseline = results.gaits[0]
    return [[c.gait, c.rugosity, c.n_modules, c.speeds.n]
            + ["" if v is None else v for v in (c.speeds.mean, c.speeds.sd, c.speeds.variance)]
            + [baseline] + ["" if v is None else v for v in (c.gain, c.variance_reduction)]
            for c in speed_comparisons(results)]


def _percent(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:+.0f} %"


def speed_table(results: Results) -> str:
    """The markdown table of the speed per gait, R_g and N, against the baseline gait."""
    rows = [[c.gait, f"{c.rugosity:g}", c.n_modules, c.speeds.n, _fmt(c.speeds.mean, 3),
             _fmt(c.speeds.sd, 2), _fmt(c.speeds.variance, 2), _percent(c.gain),
             _percent(c.variance_reduction)]
            for c in speed_comparisons(results)]
    baseline = results.gaits[0]
    return markdown_table(["gait", "R_g", "N", "trials", "mean speed (bl per cycle)", "sd",
                           "variance", f"speed vs {baseline}",
                           f"variance reduction vs {baseline}"], rows)


LIMIT_COLUMNS = ["gait", "rugosity", "N", "trials", "median_past_limit_max",
                 "largest_past_limit_max", "mean_past_limit_share", "mean_body_load_share"]


def limit_rows(results: Results) -> list[list]:
    """Per gait, R_g and N with the figures: the trials, the median and largest of their
    largest excursion past a joint limit, the mean share of samples past one, the mean
    share of the terrain's load off the feet (LIMIT_COLUMNS; None where no trial has it);
    none for results from before the figures were kept."""
    rows = []
    for (gait, rugosity, n_modules), trials in results.groups().items():
        known = [t for t in trials if t.past_limit_max is not None]
        if known:
            largest = [t.past_limit_max for t in known]
            loads = [t.body_load_share for t in trials if t.body_load_share is not None]
            rows.append([gait, rugosity, n_modules, len(known), float(np.median(largest)),
                         max(largest), float(np.mean([t.past_limit_share for t in known])),
                         float(np.mean(loads)) if loads else None])
    return rows


PAIR_LOSS_COLUMNS = ["gait", "rugosity", "N", "pair", "trials", "bacs", "lost", "b_hat"]


def pair_loss_rows(results: Results) -> list[list]:
    """Per gait, R_g, N and leg pair (0 the head's): the trials with the counts, the
    observed and lost bacs pooled over them and their ratio, b-hat (PAIR_LOSS_COLUMNS;
    None without bacs); none for a cell whose trials do not have the counts (results from
    before; a resumed cell may have them for some trials only)."""
    rows = []
    for (gait, rugosity, n_modules), trials in results.groups().items():
        counted = [t for t in trials if t.bacs_per_pair]
        if counted:
            bacs = np.sum([t.bacs_per_pair for t in counted], axis=0)
            lost = np.sum([t.lost_per_pair for t in counted], axis=0)
            rows += [[gait, rugosity, n_modules, pair, len(counted), int(b), int(k),
                      k / b if b else None] for pair, (b, k) in enumerate(zip(bacs, lost))]
    return rows


def pair_loss_table(rows: list[list]) -> str:
    """The markdown table of :func:`pair_loss_rows`, a row per cell: the trials, b-hat of
    the head pair, of the middle pairs pooled and of the tail pair (a one-module robot's
    pair is its head's)."""
    cells: dict[tuple[str, float, int, int], list[tuple[int, int]]] = {}
    for gait, rugosity, n_modules, _, trials, bacs, lost, _ in rows:
        cells.setdefault((gait, rugosity, n_modules, trials), []).append((bacs, lost))

    def b_hat(counts) -> str:
        bacs, lost = (sum(column) for column in zip(*counts)) if counts else (0, 0)
        return f"{lost / bacs:.3f} ({bacs})" if bacs else "–"
    return ("The lost bacs' share per leg pair, pooled over the seeds (the observed bacs in "
            "brackets): the model's b is the same for every leg.\n\n" + markdown_table(
                ["gait", "R_g", "N", "trials", "head pair", "middle pairs", "tail pair"],
                [[gait, f"{rugosity:g}", n, trials, b_hat(counts[:1]), b_hat(counts[1:-1]),
                  b_hat(counts[1:][-1:])]
                 for (gait, rugosity, n, trials), counts in cells.items()]))


LOAD_SPEED_COLUMNS = ["gait", "rugosity", "trials", "within_n_correlation", "within_n_slope"]


def load_speed_rows(results: Results) -> list[list]:
    """Per gait and R_g whose trials have the load off the feet: how a trial's mean
    v / v_open goes with its ``body_load_share`` among trials of the same N (each N's means
    taken off both, so that their common trend with N does not count): the trials with
    both, the correlation and the least-squares slope (v / v_open per unit share)
    (LOAD_SPEED_COLUMNS; None where the load does not vary within an N, as on flat
    ground)."""
    cells: dict[tuple[str, float], list[tuple[int, float, float]]] = {}
    for (gait, rugosity, n_modules), trials in results.groups().items():
        cells.setdefault((gait, rugosity), []).extend(
            (n_modules, t.body_load_share, float(np.mean(t.v_over_v_open))) for t in trials
            if t.body_load_share is not None and t.v_over_v_open)
    rows = []
    for (gait, rugosity), points in cells.items():
        if points:
            fit = within_group_fit(*(np.array(column) for column in zip(*points)))
            rows.append([gait, rugosity, len(points), *(fit or (None, None))])
    return rows


def within_group_fit(groups: np.ndarray, x: np.ndarray, y: np.ndarray
                     ) -> tuple[float, float] | None:
    """The correlation and least-squares slope of ``y`` on ``x`` once each group's means
    are taken off both (None: ``x`` or ``y`` does not vary within any group)."""
    x, y = x.astype(float), y.astype(float)
    # what centring leaves of values constant within each group is rounding: below this
    # share of their square sum the centred sums count as 0
    x_scale, y_scale = 1e-12 * (x @ x), 1e-12 * (y @ y)
    for group in np.unique(groups):
        members = groups == group
        x[members] -= x[members].mean()
        y[members] -= y[members].mean()
    sxx, syy, sxy = x @ x, y @ y, x @ y
    if sxx <= x_scale or syy <= y_scale:
        return None
    return float(sxy / math.sqrt(sxx * syy)), float(sxy / sxx)


def limit_table(rows: list[list]) -> str:
    """The markdown table of :func:`limit_rows`."""
    return (f"A joint past its URDF limit by more than {LIMIT_TOLERANCE:g} (rad or m) counts "
            "as past (docs/sim.md, \"The knees' hard stop\"); the load off the feet is the "
            "share of the weight the terrain carries (the vertical part of its normal forces) "
            "that rests on the modules, brackets and upper legs rather than the feet (the "
            "simulator's, not in the bags). The figures are of the "
            "measured stretch, as every row's.\n\n" + markdown_table(
                ["gait", "R_g", "N", "trials", "largest excursion: median", "largest",
                 "samples past a limit (mean share)", "load off the feet (mean share)"],
                [[gait, f"{rugosity:g}", n, count, _fmt(median, 3), _fmt(largest, 3),
                  f"{100 * share:.1f} %", "–" if load is None else f"{100 * load:.1f} %"]
                 for gait, rugosity, n, count, median, largest, share, load in rows]))


def load_speed_table(rows: list[list]) -> str:
    """The markdown table of :func:`load_speed_rows`."""
    return ("How a trial's speed goes with its load off the feet among trials of the same N "
            "(each N's means taken off both): a negative slope says the trials that rest "
            "more on the blocks walk slower.\n\n" + markdown_table(
                ["gait", "R_g", "trials", "correlation within N",
                 "slope (v / v_open per unit share)"],
                [[gait, f"{rugosity:g}", count, _fmt(r, 2), _fmt(slope, 2)]
                 for gait, rugosity, count, r, slope in rows]))


def measure_from(spec: dict) -> str:
    """Where the sweep's D and period cap count from (without a spec.yaml, the gait's
    start: the rows cannot say)."""
    return spec.get("measure_from", GAIT_START)


def speed_note(spec: dict) -> str:
    """What the speed table's figures are."""
    where = ("on the measured stretch, from the start line past the start pad until the "
             "trial ended" if measure_from(spec) == PAD_EXIT else
             "the bridge's steady speed after the start ramp, until the trial ended")
    return (f"Speed: each trial's `speed_bl_per_cycle` ({where}, in body lengths per gait "
            "cycle); mean, sd and variance across the seeds of a cell. The gain is mean / "
            "the baseline gait's mean − 1 and the variance reduction 1 − variance / the "
            "baseline's, in the same R_g and N.")


#: The topic of gait_node's contact feedback state and where its A_v is (README.md).
FEEDBACK_STATE, AMPLITUDE = "/feedback/state", "vertical_amplitude"


def feedback_amplitudes(bag: Path) -> np.ndarray:
    """The A_v in force after each control update of a trial's bag (``feedback/state``, in
    stamp order; empty without feedback)."""
    from mt_robot.bag.reader import BagReader
    from mt_robot.ros.wire import JointStateReader
    reader, updates = JointStateReader(), []
    with BagReader(bag) as bag_reader:
        for message in bag_reader.messages([FEEDBACK_STATE]):
            state = reader.read(message.data)
            updates.append((state.stamp_ns, float(state.position[state.names.index(AMPLITUDE)])))
    return np.array([a for _, a in sorted(updates)], dtype=float)


@dataclass(frozen=True)
class FeedbackCell:
    """A_v of the feedback trials of a (gait, R_g, N) with a bag: the mean over the trials
    of the mean over each trial's updates, and the range of the final A_v."""

    gait: str
    rugosity: float
    n_modules: int
    trials: int
    mean: float
    final_low: float
    final_high: float


def feedback_cells(results: Results) -> list[FeedbackCell]:
    """Every cell of a feedback gait (``feedback: true`` in the spec) whose bags hold
    ``feedback/state``; other gaits' bags are not opened."""
    overrides = results.spec.get("gaits") or {}
    cells = []
    for (gait, rugosity, n), trials in results.groups().items():
        if not (overrides.get(gait) or {}).get("feedback"):
            continue
        series = [feedback_amplitudes(bag) for bag in
                  (bag_path(results, t) for t in trials) if bag is not None]
        series = [a for a in series if len(a)]
        if series:
            finals = [a[-1] for a in series]
            cells.append(FeedbackCell(gait, rugosity, n, len(series),
                                      float(np.mean([a.mean() for a in series])),
                                      min(finals), max(finals)))
    return cells


FEEDBACK_COLUMNS = ["gait", "rugosity", "N", "trials", "mean_vertical_amplitude",
                    "final_low", "final_high"]


def feedback_rows(cells: list[FeedbackCell]) -> list[list]:
    return [[c.gait, c.rugosity, c.n_modules, c.trials, c.mean, c.final_low, c.final_high]
            for c in cells]


def feedback_table(cells: list[FeedbackCell]) -> str:
    return markdown_table(["gait", "R_g", "N", "trials", "mean A_v (rad)",
                           "final A_v range (rad)"],
                          [[c.gait, f"{c.rugosity:g}", c.n_modules, c.trials, f"{c.mean:.3f}",
                            f"{c.final_low:.3f} – {c.final_high:.3f}"] for c in cells])


# ---------------------------------------------------------------- tables


def format_range(low: Quantity, high: Quantity) -> str:
    if low.value is None:
        return "–"
    return f"[{low.text()}, {high.text()}]"


def outcome_text(times: TransportTimes) -> str:
    """e.g. ``2 stalled, 1 rolled over`` (empty when every trial reached)."""
    parts = [f"{times.outcomes[o]} {o.replace('_', ' ')}" for o in OUTCOMES[1:]
             if times.outcomes.get(o)]
    return ", ".join(parts)


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


TIME_COLUMNS = ["gait", "rugosity", "N", "trials", "reached", "stalled", "rolled_over",
                "left_terrain", "mean", "sd", "median", "q25", "q75", "iqr",
                "mean_is_lower_bound", "median_is_lower_bound", "sd_is_censored",
                "q25_is_lower_bound", "q75_is_lower_bound", "iqr_is_lower_bound"]


def time_rows(results: Results, distance: float) -> list[list]:
    """The T_[D] table as CSV rows (TIME_COLUMNS)."""
    rows = []
    for (gait, rugosity, n), trials in results.groups().items():
        t = trial_times(trials, distance)
        rows.append([gait, rugosity, n, t.n, t.reached] + [t.outcomes.get(o, 0)
                                                           for o in OUTCOMES[1:]]
                    + [q.value for q in (t.mean, t.sd, t.median, t.q25, t.q75, t.iqr)]
                    + [int(q.censored) for q in (t.mean, t.median, t.sd, t.q25, t.q75, t.iqr)])
    return rows


def time_table(results: Results, distance: float) -> str:
    """The markdown table of T_[D] per gait, R_g and N."""
    rows = []
    for (gait, rugosity, n), trials in results.groups().items():
        t = trial_times(trials, distance)
        rows.append([gait, f"{rugosity:g}", n, f"{t.reached}/{t.n}", outcome_text(t) or "–",
                     t.mean.text(), t.sd.text(), t.median.text(),
                     f"{t.iqr.text()} {format_range(t.q25, t.q75)}"])
    return markdown_table(["gait", "R_g", "N", "reached", "not reached", "mean", "sd",
                           "median", "IQR [q25, q75]"], rows)


def loss_table(cells: dict[tuple[str, float], Loss]) -> str:
    rows = []
    for (gait, rugosity), loss in cells.items():
        rate, fit = loss.rate, loss.fit
        rows.append([gait, f"{rugosity:g}", loss.trials,
                     "–" if rate is None else f"{rate.lost}/{rate.n}",
                     "–" if rate is None else f"{rate.b_hat:.3f}",
                     "–" if rate is None else f"[{rate.low:.3f}, {rate.high:.3f}]",
                     "–" if fit is None else f"{fit.p_value:.3g} (n = {fit.n})",
                     "–" if fit is None else f"{fit.statistic:.3f}",
                     "–" if fit is None else f"≤ {fit.p_value_sampled:.3g}"])
    return markdown_table(["gait", "R_g", "trials", "lost bacs", "b-hat", "95 % CI",
                           "KS p, non-lost tau_u/tau vs U(0, 1)", "KS D",
                           "KS p allowing for the sampling step"], rows)


def v_open_table(results: Results) -> str:
    rows = []
    for gait in results.gaits:
        for n in results.sizes:
            entry = results.v_open.get(f"{gait}/{n}")
            if entry is not None:
                rows.append([gait, n, _fmt(entry.get("v_open"), 4),
                             _fmt(entry.get("v_open_bl"), 4), _fmt(entry.get("tau_u_ratio"), 3)])
    return markdown_table(["gait", "N", "v_open (m per cycle)", "v_open (body lengths per "
                           "cycle)", "mean tau_u/tau"], rows)


def _fmt(value, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}g}"


# ---------------------------------------------------------------- cycles from the bags


@dataclass(frozen=True)
class CyclePoint:
    """One gait cycle of a trial: the mean tau_u / tau of its observed bacs (a lost bac
    counts 0) and its speed over v_open."""

    gait: str
    rugosity: float
    n_modules: int
    trial_id: str
    cycle: int
    tau_u_ratio: float
    v_over_v_open: float


def bag_path(results: Results, trial: Trial) -> Path | None:
    """The trial's bag folder (relative paths are relative to the results folder), or None
    when the trial has none or it is missing."""
    if not trial.bag:
        return None
    path = Path(trial.bag)
    path = path if path.is_absolute() else results.folder / path
    return path if (path / "metadata.yaml").exists() else None


def recorded_stack(bag: Path) -> tuple[dict, str | None]:
    """What a trial's bag says it ran: the first ``gait_parameters`` document (the gait as
    set up; a feedback gait changes its A_v later) and the URDF on ``robot_description``."""
    from mt_robot.analysis.run import load_run
    run = load_run(bag)
    return (run.gait_parameters[0][1] if run.gait_parameters else {}), run.robot_description


def cycle_points(bag: Path, trial: Trial) -> list[CyclePoint]:
    """Every cycle of the trial's bag with an observed bac, by the bac analysis
    (``mt_robot.analysis``, the definitions of ``matter-transport analyze``)."""
    from mt_robot.analysis.report import analyze
    from mt_robot.analysis.run import load_run
    report = analyze(load_run(bag))
    if not report.period or not trial.v_open:
        return []
    v_open = trial.v_open / (report.period / 1e9)   # m per cycle -> m/s
    by_cycle: dict[int, list[float]] = {}
    for bac in report.observed:
        by_cycle.setdefault(bac.cycle, []).append(bac.ratio)
    return [CyclePoint(trial.gait, trial.rugosity, trial.n_modules, trial.trial_id, c.index,
                       float(np.mean(by_cycle[c.index])), c.velocity / v_open)
            for c in report.cycles if c.index in by_cycle]


# ---------------------------------------------------------------- files


def write_rows(path: Path, header: list[str], rows: list[list]) -> Path:
    """A CSV table, floats to 10 significant digits (the model figures' writer)."""
    from mt_robot.model.figures import write_csv
    write_csv(path, header, rows)
    return path


LOSS_COLUMNS = ["gait", "rugosity", "trials", "bacs", "lost", "b_hat", "b_hat_low",
                "b_hat_high", "ks_statistic", "ks_p_value", "ks_resolution",
                "ks_p_value_sampled"]


def loss_rows(cells: dict[tuple[str, float], Loss]) -> list[list]:
    rows = []
    for (gait, rugosity), loss in cells.items():
        rate, fit = loss.rate, loss.fit
        rows.append([gait, rugosity, loss.trials, len(loss.ratios)]
                    + (["", "", "", ""] if rate is None
                       else [rate.lost, rate.b_hat, rate.low, rate.high])
                    + (["", "", "", ""] if fit is None else
                       [fit.statistic, fit.p_value, fit.resolution, fit.p_value_sampled]))
    return rows


def overview(results: Results) -> str:
    """What the sweep holds: its axes, trial count and outcomes."""
    spec = results.spec
    outcomes = Counter(t.outcome for t in results.trials)
    lines = [
        f"Results folder `{results.folder}`, spec `{spec.get('name', 'unknown')}`: "
        f"{len(results.trials)} trials; gaits {', '.join(results.gaits)}; "
        f"N = {', '.join(map(str, results.sizes))}; "
        f"R_g = {', '.join(f'{r:g}' for r in results.rugosities)}; "
        f"D = {', '.join(f'{d:g}' for d in results.distances)} m; "
        f"period cap {spec.get('period_cap', 'unknown')} gait periods; measured from "
        f"{MEASURED_FROM[measure_from(spec)]}.",
        "",
        "Outcomes: " + ", ".join(f"{outcomes.get(o, 0)} {o.replace('_', ' ')}"
                                 for o in OUTCOMES) + ".",
    ]
    return "\n".join(lines)


#: The start of the measured stretch, in words.
MEASURED_FROM = {GAIT_START: "the gait's start",
                 PAD_EXIT: "the start line, where no foot can be on the flat start pad any more"}


def censoring_note(spec: dict) -> str:
    """How T_[D] is counted and what a censored figure means."""
    stalled = ("the period cap" if measure_from(spec) == GAIT_START else
               "the period cap, or before the start line")
    return (f"T_[D] is in gait periods from {MEASURED_FROM[measure_from(spec)]}. A trial that "
            f"did not reach D (stalled at {stalled}, rolled over, left the terrain) is counted "
            "under *not reached* and enters the statistics at the periods it ran from there "
            "(censored there; 0 for a trial that never reached the start line): a figure "
            "marked ≥ is then a lower bound of the true one, and an sd marked ≈ is that of "
            "the censored sample, which the true one may be above or below.")


def write_summary(path: Path, title: str, sections: list[tuple[str, str]]) -> Path:
    """``summary.md``: a title and (heading, markdown body) sections."""
    parts = [f"# {title}", ""]
    for heading, body in sections:
        parts += [f"## {heading}", "", body.rstrip(), ""]
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
