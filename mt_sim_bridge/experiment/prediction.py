"""The transport model beside the simulated robot (pure: no rclpy).

For each gait and N the simulator is calibrated on flat ground (``mt_sim_bridge.sim.calibrate``:
thrust f(t) over a gait period, drag gamma, v_open), once, and the calibration is cached in
``DIR/calibration/`` under a key of everything it depends on (the robot description, the
gait parameters, the world settings, the command rate, the measuring periods, and the
source of the code that measures, with pybullet's version), so a calibration of another
spec, robot or simulator is never reused. With the terrain's b-hat (pooled per
gait and R_g from the sweep's bacs) the Monte Carlo model of ``mt_robot.model`` then gives
the distribution of the transport time T_[D] per N, which is set beside the simulation's.

**The model's bac.** Left and right legs of a module alternate half a gait period apart, so
every module makes :data:`BACS_PER_PERIOD` bacs per period, one per leg, and a robot of N
modules has N legs in stance in each half period: the model's robot of N legs with a bac of
tau = period / 2. Its thrust profile over one bac is the calibrated profile of the whole
period folded onto its two halves (their mean), which keeps mean(f) and so C_s.

**Two models per cell.** The *calibrated* model takes gamma from the drag runs, so its
nominal speed C_s = mean(f) / gamma need not be the robot's free speed v_open (C_s / v_open
in ``calibration.csv``); the *speed-matched* model (:func:`speed_matched`) is the same
model with gamma = mean(f) / v_open, so C_s = v_open: what the framework's noise (lost and
shortened bacs at the terrain's b-hat) predicts once the nominal speed is the robot's, the
drag calibration left out.

**T_[D] in the model** is the first time the displacement D-hat(t) = tau sum_i v-hat_i
reaches D, linear within the bac that crosses it (the model's body moves at constant speed
within a bac), in gait periods. The model runs for as many periods as the simulated
trials could (the period cap), and a model trial that does not reach D by then is censored
there exactly as a simulated one is.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import json
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from mt_gait.gait import GaitParams
from mt_robot.analysis.stretch import PAD_EXIT
from mt_robot.model.calibration import load_calibration
from mt_robot.model.profiles import TabulatedProfile
from mt_robot.model.transport import TransportModel, simulate_bacs
from mt_robot.contract.description import RobotDescription
from mt_sim_bridge.experiment.report import (Loss, Results, TransportTimes, bag_path,
                                             markdown_table, measure_from, recorded_stack,
                                             transport_times)
from mt_sim_bridge.sim.world import WorldSettings

#: Bacs each module makes per gait period (its left leg, then its right).
BACS_PER_PERIOD = 2
#: Monte Carlo trials per (gait, R_g, N) prediction.
DEFAULT_TRIALS = 4000
#: Bumped whenever what a cached calibration means changes.
CACHE_VERSION = 1
#: The code a calibration runs: a change in any of these files gives new calibrations.
CALIBRATION_CODE = ("mt_sim_bridge.sim.calibrate", "mt_sim_bridge.sim.world", "mt_sim_bridge.sim.gait_driver",
                    "mt_sim_bridge.sim.terrain", "mt_gait.gait", "mt_robot.contract.description",
                    "mt_robot.contract.urdf")


def code_digest() -> str:
    """SHA-256 of the calibration's source files and the pybullet version."""
    digest = hashlib.sha256(importlib.metadata.version("pybullet").encode("utf-8"))
    for module in CALIBRATION_CODE:
        digest.update(Path(importlib.util.find_spec(module).origin).read_bytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class CalibrationInputs:
    """Everything a calibration of one gait and robot depends on."""

    gait: str
    robot: RobotDescription
    params: GaitParams
    world: WorldSettings
    command_rate: float
    periods: int = 2

    def key(self) -> str:
        """A digest of the inputs: equal only for calibrations that would be equal."""
        document = {"version": CACHE_VERSION, "code": code_digest(),
                    "robot": asdict(self.robot),
                    "gait": self.params.as_dict(), "world": self.world.settings(),
                    "command_rate": self.command_rate, "periods": self.periods}
        text = json.dumps(document, sort_keys=True, default=str)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    def file_name(self) -> str:
        return f"{self.gait}-N{self.robot.n_modules}-{self.key()}.yaml"


def run_calibration(inputs: CalibrationInputs, path: Path) -> None:
    """Calibrate in the simulator and save the YAML to ``path``."""
    from mt_sim_bridge.sim.calibrate import calibrate
    calibrate(inputs.robot, inputs.params, inputs.world, inputs.command_rate,
              periods=inputs.periods).save(path)


def cached_calibration(inputs: CalibrationInputs, cache: Path,
                       calibrate: Callable[[CalibrationInputs, Path], None] = run_calibration
                       ) -> tuple[Path, bool]:
    """(path of the calibration file, whether it was computed now).

    The file is written under a temporary name and renamed, so an interrupted report never
    leaves a partial calibration that a later one would trust.
    """
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / inputs.file_name()
    if path.exists():
        return path, False
    partial = cache / f".{path.name}.{os.getpid()}.partial"
    calibrate(inputs, partial)
    os.replace(partial, path)
    return path, True


def folded_profile(profile: TabulatedProfile, halves: int = BACS_PER_PERIOD
                   ) -> TabulatedProfile:
    """The thrust over one bac: the period's profile averaged over its ``halves`` bacs."""
    phase = profile.phase
    force = np.mean([profile((phase + k) / halves) for k in range(halves)], axis=0)
    return TabulatedProfile(phase, force, source=f"{profile.source}, folded onto one bac")


def bac_model(calibration: Path, period: float) -> TransportModel:
    """The model of a calibrated gait of ``period`` s: folded thrust, gamma, v_open and
    tau = period / BACS_PER_PERIOD."""
    profile, gamma, v_open = load_calibration(calibration)
    return TransportModel(folded_profile(profile), gamma=gamma,
                          tau=period / BACS_PER_PERIOD, v_open=v_open)


def speed_matched(model: TransportModel) -> TransportModel:
    """``model`` with gamma = mean(f) / v_open, so that its nominal speed C_s is v_open."""
    return replace(model, gamma=model.profile.mean / model.v_open)


#: The models of every cell, as ``model_comparison.csv`` names them.
CALIBRATED, SPEED_MATCHED = "calibrated", "speed-matched"
MODELS = (CALIBRATED, SPEED_MATCHED)


def crossing_periods(displacement: np.ndarray, distance: float) -> np.ndarray:
    """For each row of cumulative displacements after each bac, the bacs until it first
    reaches ``distance`` (linear within the crossing bac), NaN when it never does."""
    reached = displacement >= distance
    first = np.argmax(reached, axis=1)
    rows = np.arange(len(displacement))
    before = np.where(first > 0, displacement[rows, np.maximum(first - 1, 0)], 0.0)
    after = displacement[rows, first]
    step = after - before
    fraction = np.divide(distance - before, step, out=np.ones_like(step), where=step > 0)
    bacs = first + fraction
    return np.where(reached.any(axis=1), bacs, np.nan)


@dataclass(frozen=True)
class Prediction:
    """The model's T_[D] (gait periods) for each distance: raw samples (NaN = not reached by
    the cap) and their statistics, censored at the cap like the simulation's."""

    b: float
    n_modules: int
    cap: float
    samples: dict[float, np.ndarray]

    def times(self, distance: float) -> TransportTimes:
        values = self.samples[distance]
        return transport_times([None if np.isnan(v) else float(v) for v in values],
                               [self.cap] * len(values))


def predict(model: TransportModel, b: float, n_modules: int, distances: tuple[float, ...],
            cap: float, n_trials: int = DEFAULT_TRIALS, seed: int = 0) -> Prediction:
    """The model's T_[D] for each D in ``distances``, within ``cap`` gait periods."""
    n_bacs = max(1, int(np.ceil(cap * BACS_PER_PERIOD)))
    speeds = simulate_bacs(model, b, n_modules, n_bacs, n_trials, seed)
    displacement = model.tau * np.cumsum(speeds, axis=1)
    samples = {}
    for distance in distances:
        periods = crossing_periods(displacement, distance) / BACS_PER_PERIOD
        samples[distance] = np.where(periods <= cap, periods, np.nan)
    return Prediction(b, n_modules, cap, samples)


# ---------------------------------------------------------------- model against simulation


@dataclass(frozen=True)
class Discrepancy:
    """Model against simulation for one cell: relative differences and a sentence."""

    mean: float | None     # (model - simulation) / simulation, of the mean T_[D]
    spread: float | None   # the same for the standard deviation
    words: str


#: Spread ratios within these count as "about the same spread".
SAME_SPREAD = (0.8, 1.25)


def discrepancy(simulated: TransportTimes, modelled: TransportTimes) -> Discrepancy:
    """Name how the model's T_[D] differs from the simulation's."""
    if simulated.reached == 0 or modelled.reached == 0:
        who = "the simulation" if simulated.reached == 0 else "the model"
        return Discrepancy(None, None, f"{who} never reached D: no comparison of times")
    sim_mean = simulated.mean.value
    mean = (modelled.mean.value - sim_mean) / sim_mean
    single = [who for who, times in (("simulation", simulated), ("model", modelled))
              if times.sd.value is None]
    if single:   # without an sd neither the noise of the means nor the spreads are known
        words, spread = [_differs(mean), f"one trial in the {' and the '.join(single)}: "
                                         "no spread to compare"], None
    else:
        words, spread = _compared(simulated, modelled, mean)
    for who, times in (("simulation", simulated), ("model", modelled)):
        if times.censored:
            words.append(f"{who}'s figures are lower bounds ({times.censored} of {times.n} "
                         f"did not reach D)")
    return Discrepancy(mean, spread, "; ".join(words))


def _compared(simulated: TransportTimes, modelled: TransportTimes,
              mean: float) -> tuple[list[str], float | None]:
    """The words on the means and the spreads of two samples that have an sd, and the
    spreads' relative difference (None where the simulation has no spread)."""
    sim_sd, model_sd = simulated.sd.value, modelled.sd.value
    noise = np.sqrt(sim_sd ** 2 / simulated.n + model_sd ** 2 / modelled.n)
    close = abs(modelled.mean.value - simulated.mean.value) <= 2.0 * noise
    # a lower bound above the other mean: the true gap is at least the one measured, so
    # being within the noise of it shows no agreement (sim >= 10.2 against a model's 3.61)
    beyond = any(high.mean.censored and low.mean.value < high.mean.value
                 for low, high in ((modelled, simulated), (simulated, modelled)))
    words = ["means agree within noise" if close and not beyond
             else _differs(mean) + (" at least" if beyond else "")]
    if sim_sd > 0:
        ratio = model_sd / sim_sd
        words.append("about the same spread" if SAME_SPREAD[0] <= ratio <= SAME_SPREAD[1]
                     else f"model spread {ratio:.2g}x the simulation's")
        return words, ratio - 1.0
    if model_sd > 0:
        words.append(f"the simulation has no spread, the model an sd of {model_sd:.2g} "
                     "periods")
    return words, None


def _differs(mean: float) -> str:
    return f"model {abs(mean):.0%} {'slower' if mean > 0 else 'faster'}"


COMPARISON_COLUMNS = ["gait", "rugosity", "N", "model", "b_hat", "sim_trials", "sim_reached",
                      "sim_mean", "sim_sd", "model_trials", "model_reached", "model_mean",
                      "model_sd", "mean_relative_difference", "sd_relative_difference",
                      "in_words"]


@dataclass(frozen=True)
class Comparison:
    """T_[D] of one (gait, R_g, N) cell in the simulation and in the model."""

    key: tuple[str, float, int]
    model: str   # one of MODELS
    simulated: TransportTimes
    modelled: TransportTimes
    b: float
    discrepancy: Discrepancy

    def row(self) -> list:
        gait, rugosity, n = self.key
        s, m, d = self.simulated, self.modelled, self.discrepancy
        return [gait, rugosity, n, self.model, self.b, s.n, s.reached, s.mean.value,
                s.sd.value, m.n, m.reached, m.mean.value, m.sd.value,
                "" if d.mean is None else d.mean, "" if d.spread is None else d.spread,
                d.words]


def compare(key: tuple[str, float, int], model: str, simulated: TransportTimes,
            prediction: Prediction, distance: float) -> Comparison:
    modelled = prediction.times(distance)
    return Comparison(key, model, simulated, modelled, prediction.b,
                      discrepancy(simulated, modelled))


def _percent(value: float | None) -> str:
    return "–" if value is None else f"{value:+.0%}"


def comparison_table(comparisons: list[Comparison]) -> str:
    """Markdown: model against simulation per gait, R_g and N."""
    rows = [[c.key[0], f"{c.key[1]:g}", c.key[2], f"{c.b:.3f}",
             f"{c.simulated.mean.text()} ± {c.simulated.sd.text()} "
             f"({c.simulated.reached}/{c.simulated.n})",
             f"{c.modelled.mean.text()} ± {c.modelled.sd.text()} "
             f"({c.modelled.reached}/{c.modelled.n})",
             _percent(c.discrepancy.mean), _percent(c.discrepancy.spread),
             c.discrepancy.words] for c in comparisons]
    return markdown_table(["gait", "R_g", "N", "b-hat", "simulation: mean ± sd (reached)",
                           "model: mean ± sd (reached)", "mean, rel. diff.", "sd, rel. diff.",
                           "in words"], rows)


# ---------------------------------------------------------------- the sweep


def calibration_inputs(spec: dict, gait: str, n_modules: int, periods: int
                       ) -> CalibrationInputs:
    """What the sweep ran gait ``gait`` with on N modules: the stack of its trials
    (``experiment.trial.build_stack``: the params file's gait under the spec's overrides,
    its robot and its world)."""
    stack = _stack(spec, gait, n_modules)
    return CalibrationInputs(gait, stack.robot, stack.gait, stack.config.world,
                             stack.rate_hz, periods)


def contact_resolution(spec: dict, gait: str, n_modules: int) -> float:
    """The step the sweep's tau_u / tau of gait ``gait`` are measured in: the bridge's state
    publication period (contacts/measured) over the gait's bac duration."""
    from mt_gait.gait import Gait
    stack = _stack(spec, gait, n_modules)
    return 1.0 / (stack.config.publish_rate * Gait(stack.robot, stack.gait).bac_duration)


def _stack(spec: dict, gait: str, n_modules: int):
    """The stack of the sweep's trials of gait ``gait`` on N modules
    (``experiment.trial.build_stack``)."""
    from mt_sim_bridge.experiment.trial import TrialSpec, build_stack
    overrides = (spec.get("gaits") or {}).get(gait) or {}
    return build_stack(TrialSpec(gait, tuple(sorted(overrides.items())), n_modules, 0.0, 0,
                                 spec.get("distribution", "uniform"), (),
                                 int(spec.get("period_cap") or 1), reference=True))


def model_cap(spec: dict, params: GaitParams, trials) -> float:
    """Gait periods the model may run: as many as a simulated trial had on the measured
    stretch, ``period_cap`` from the start line (``pad_exit``) or, from the gait's start,
    the start ramp and ``period_cap`` periods after it (without a spec, the longest
    trial's)."""
    cap = spec.get("period_cap")
    if not cap:
        return max(t.periods_run for t in trials)
    if measure_from(spec) == PAD_EXIT:
        return float(cap)
    return float(cap) + params.ramp_time / params.period


def stack_differences(inputs: CalibrationInputs, gait_document: dict,
                      urdf: str | None) -> list[str]:
    """How the stack calibrated now differs from what a trial's bag recorded: its gait
    parameters (``gait_parameters``) and robot (``robot_description``). The calibration
    uses the code and configuration in force when the report runs, which need not be those
    the sweep ran with."""
    now = inputs.params.as_dict()
    differences = [f"{name} = {gait_document[name]!r} in the bag, {value!r} now"
                   for name, value in now.items()
                   if name in gait_document and gait_document[name] != value]
    absent = [name for name in now if name not in gait_document]
    if absent:
        differences.append(f"gait parameter(s) {', '.join(absent)} not in the bag")
    if urdf is not None and urdf != inputs.robot.to_urdf():
        differences.append("another robot description (URDF)")
    return differences


def sweep_match(inputs: CalibrationInputs, results: Results) -> tuple[str, list[str]]:
    """Whether the calibrated stack is the one the first bag of this gait and N recorded:
    ``yes``, ``no bag to check`` or ``no``, with the differences."""
    for key, trials in results.groups().items():
        if key[0] != inputs.gait or key[2] != inputs.robot.n_modules:
            continue
        for trial in trials:
            bag = bag_path(results, trial)
            if bag is not None:
                differences = stack_differences(inputs, *recorded_stack(bag))
                return ("no" if differences else "yes"), differences
    return "no bag to check", []


@dataclass(frozen=True)
class CalibrationRecord:
    """One (gait, N) calibration of a report: its file, the model, what it cost and
    whether it is of the stack the sweep's bags recorded."""

    gait: str
    n_modules: int
    path: Path
    computed: bool
    seconds: float
    model: TransportModel
    matches: str

    def row(self) -> list:
        m = self.model
        return [self.gait, self.n_modules, m.v_open, m.gamma, m.profile.mean, m.c_s,
                m.c_s / m.v_open, m.tau, int(self.computed), self.seconds, self.matches,
                self.path.name]


CALIBRATION_COLUMNS = ["gait", "N", "v_open", "gamma", "mean_thrust", "c_s",
                       "c_s_over_v_open", "tau", "computed_now", "seconds",
                       "stack_as_in_the_bags", "file"]


def calibration_table(records: list[CalibrationRecord]) -> str:
    rows = [[r.gait, r.n_modules, f"{r.model.v_open:.4g}", f"{r.model.gamma:.4g}",
             f"{r.model.profile.mean:.4g}", f"{r.model.c_s:.4g}",
             f"{r.model.c_s / r.model.v_open:.3f}",
             f"{r.seconds:.1f} s" if r.computed else "cached", r.matches, r.path.name]
            for r in records]
    return markdown_table(["gait", "N", "v_open (m/s)", "gamma (N s/m)", "mean thrust (N)",
                           "C_s (m/s)", "C_s / v_open", "calibration",
                           "stack as in the bags", "file"], rows)


def predict_sweep(results: Results, losses: dict[tuple[str, float], Loss], periods: int,
                  n_trials: int, seed: int,
                  calibrate: Callable[[CalibrationInputs, Path], None] = run_calibration,
                  progress: Callable[[str], None] = lambda text: None
                  ) -> tuple[dict[str, dict[tuple[str, float, int], Prediction]],
                             list[CalibrationRecord], list[str]]:
    """The T_[D] of each of :data:`MODELS` for every (gait, R_g, N) of the sweep (by model,
    then cell), the calibrations they used and notes on the cells they could not
    predict."""
    cells = results.groups()
    predictions = {name: {} for name in MODELS}
    records, notes = [], []
    usable = {key: loss.rate.b_hat for key, loss in losses.items()
              if loss.rate is not None and loss.rate.b_hat < 1.0}
    notes += [f"no model for {gait} on R_g = {rugosity:g}: no b-hat below 1 (no bac observed, "
              f"or every bac lost)" for gait, rugosity in sorted(set(losses) - set(usable))]
    pairs = sorted({(gait, n) for gait, _, n in cells},
                   key=lambda pair: (results.gaits.index(pair[0]), pair[1]))
    for gait, n in pairs:
        inputs = calibration_inputs(results.spec, gait, n, periods)
        cap = model_cap(results.spec, inputs.params, results.trials)
        started = time.monotonic()
        try:
            path, computed = cached_calibration(inputs, results.folder / "calibration",
                                                calibrate)
            seconds = time.monotonic() - started
            if computed:
                progress(f"calibrated {gait} N = {n} in {seconds:.1f} s: {path}")
            model = bac_model(path, inputs.params.period)
        except ValueError as error:   # a gait calibration refuses, or a file it cannot use
            notes.append(f"no model for {gait} N = {n}: {error}")
            continue
        matches, differences = sweep_match(inputs, results)
        if differences:
            notes.append(f"the model of {gait} N = {n} is of the stack in force now, not the "
                         f"one the sweep's bags recorded: {'; '.join(differences)}")
        records.append(CalibrationRecord(gait, n, path, computed, seconds, model, matches))
        # a calibration's mean thrust is positive (load_calibration), so is its gamma here
        models = {CALIBRATED: model, SPEED_MATCHED: speed_matched(model)}
        for key in sorted(k for k in cells if k[0] == gait and k[2] == n):
            b = usable.get(key[:2])
            if b is None:
                continue
            for name, each in models.items():
                predictions[name][key] = predict(each, b, n, results.distances, cap,
                                                 n_trials, seed)
    return predictions, records, notes


COMPARISON_NOTE = (
    "Model: the Monte Carlo of mt_robot.model (eq. 2) with the calibrated thrust folded onto "
    "one bac of half a gait period, gamma and v_open of the calibration and b = b-hat of the "
    "gait and R_g, run to the same period cap and censored there like the simulation. "
    "Relative differences are (model - simulation) / simulation of the mean and the sd of "
    "T_[D]; means agree within noise when they differ by at most 2 standard errors, unless "
    "one is a lower bound (censored) above the other: the gap is then 'at least' the one "
    "measured.")

SPEED_MATCHED_NOTE = (
    "The model as above with gamma = mean thrust / v_open, so that its nominal speed C_s is "
    "the robot's v_open (C_s / v_open = 1 in place of the calibration's): what the bac "
    "losses at b-hat predict once the flat-ground speed is the robot's.")
