"""A trial's figures from its bag, by the definitions of ``matter-transport analyze``
(pure), and the job a worker runs: simulate, measure, keep the bag.

Every figure of a results row (the results schema in README.md, "Experiments") is
computed by :func:`mt_robot.analysis.report.analyze` from what it reads of the bag the
trial wrote (collected as the bag was written: :mod:`mt_sim_bridge.experiment.run_data`):
the bacs, b-hat, tau_u / tau, the cycles and v / v_open, the transport times T_[D].
Positions at the gait's start are the odometry interpolated at its start time, as the
analysis takes them.
"""
from __future__ import annotations

import math
import shutil
import time
from pathlib import Path

import numpy as np

from mt_gait.gait import GaitParams
from mt_robot.analysis.bacs import Bac
from mt_robot.analysis.motion import period_mean
from mt_robot.analysis.report import Options, Report, analyze
from mt_robot.analysis.stretch import PAD_EXIT
from mt_robot.bag.writer import default_file_name
from mt_robot.contract.description import SIDES
from mt_sim_bridge.experiment.spec import distance_label, periods_to_column
from mt_sim_bridge.experiment.trial import SimResult, TrialSpec, build_stack, simulate

NS = 1_000_000_000
BAGS = "bags"


def partial_dir(out: Path, trial_id: str) -> Path:
    """Where a trial's bag is written until it is complete."""
    return out / BAGS / f".{trial_id}.partial"


def bag_dir(out: Path, trial_id: str) -> Path:
    return out / BAGS / trial_id


def run_job(trial: TrialSpec, out: str, v_open: float | None) -> dict:
    """Simulate ``trial``, measure it and move its bag into place under ``out``; returns the
    measured fields (a results row without the spec hash for a trial, the v_open reference
    for a reference trial). ``v_open`` (m per cycle) is the reference of the trial's gait
    and N (None for a reference trial)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = Path(out)
    partial, final = partial_dir(out, trial.trial_id), bag_dir(out, trial.trial_id)
    shutil.rmtree(partial, ignore_errors=True)
    stack = build_stack(trial)
    # the file named for the folder it will be in, as rosbag2 names it
    result = simulate(trial, stack, partial, default_file_name(final))
    report = analyze(result.run, Options(
        v_open=None if v_open is None else v_open / stack.gait.period,
        distances=trial.distances, measure_from=trial.measure_from))
    period = stack.gait.period
    fields = reference_fields(report, stack.gait, stack.robot.body_length) if trial.reference \
        else trial_fields(trial, result, report, period, v_open, stack.robot.body_length)
    shutil.rmtree(final, ignore_errors=True)   # a bag of a trial whose row was lost
    partial.rename(final)
    fields["wall_s"] = time.perf_counter() - wall
    fields["cpu_s"] = time.process_time() - cpu
    fields["bag"] = f"{BAGS}/{trial.trial_id}"
    return fields


def reference_fields(report: Report, gait: GaitParams, body_length: float) -> dict:
    """The flat-ground reference: ``v_open`` (m per cycle), the median velocity of its
    steady cycles, those that start once the start ramp is over, times the period (None
    where none moved forward); in body lengths per cycle too; and the mean tau_u / tau.

    The first cycle, ramping up from rest, is 10 to 24 % slower than the rest (fig4's
    references). None of a reference's cycles is clean (every bac full) even on flat
    ground, where feet still land late, so the analysis's own estimate would be its
    fallback, the 90 % quantile of every cycle's velocity: 0.06 to 2.1 % above this one
    in fig4's references."""
    steady = [] if report.t0 is None else [
        c.velocity for c in report.cycles if c.start >= report.t0 + round(gait.ramp_time * NS)]
    median = float(np.median(steady)) if steady else 0.0
    v_open = median * gait.period if median > 0 else None
    return {"v_open": v_open, "v_open_bl": None if v_open is None else v_open / body_length,
            "tau_u_ratio": _mean(report.ratios)}


def trial_fields(trial: TrialSpec, result: SimResult, report: Report, period: float,
                 v_open: float | None, body_length: float) -> dict:
    """The measured columns of a trial's row (see README.md, "Experiments"): the periods
    run, to each D and the speed on the measured stretch (from the start line with
    ``pad_exit``: a trial that never reached it ran 0 periods there), the rest from the
    gait's start."""
    odom = report.run.odom
    t0, start = report.t0, report.stretch_start
    x0, y0 = (float(np.interp(t0, odom.stamps, series)) for series in (odom.x, odom.y))
    yaw = np.unwrap(odom.yaw)
    # y and heading at the end over the last gait period: the head swings with the wave
    end, period_ns = int(odom.stamps[-1]), round(period * NS)
    y_end, yaw_end = (period_mean(odom.stamps, series, t0, end, period_ns)
                      for series in (odom.y, yaw))
    # none known (a stretch that cannot be placed, late odometry): not reached, as a trial
    # the analysis cannot measure is not one that reached D
    periods_to = {d: None for d in trial.distances}
    periods_to.update((d, None if t is None else t / period) for d, t in report.transport_times)
    loss, limits = report.loss, report.limits
    # against the flat-ground reference only: without one (it never moved forward) none
    ratios = report.velocity_ratios if v_open is not None else np.zeros(0)
    fields = {
        "trial_id": trial.trial_id, "gait": trial.gait, "n_modules": trial.n_modules,
        "rugosity": trial.rugosity, "seed": trial.seed, "distribution": trial.distribution,
        "outcome": result.outcome,
        "periods_run": 0.0 if start is None else (result.end_ns - start) / (period * NS),
        "run_up_periods": None if start is None else (start - t0) / (period * NS),
        "distance": float(odom.x[-1]) - x0,
    }
    for distance in trial.distances:
        fields[periods_to_column(distance)] = periods_to[distance]
    fields.update({
        "b_hat": loss and loss.b_hat, "b_hat_low": loss and loss.low,
        "b_hat_high": loss and loss.high, "tau_u_ratio_mean": _mean(report.ratios),
        "v_open": v_open, "speed_bl_per_cycle": _stretch_speed(report, result, body_length,
                                                               period),
        "v_over_v_open_mean": _mean(ratios),
        "lateral_drift": y_end - y0,
        "heading_change": wrap_angle(yaw_end - float(np.interp(t0, odom.stamps, yaw))),
        # on the measured stretch, as the analysis takes it
        "past_limit_max": None if limits is None else limits.worst[1],
        "past_limit_share": None if limits is None else limits.share,
        "body_load_share": result.terrain_load.body_share(start),
        "v_over_v_open": ratios.tolist(),
        "tau_u_ratio": report.ratios.tolist(),
        "periods_to": {distance_label(d): periods_to[d] for d in trial.distances},
    })
    fields["bacs_per_pair"], fields["lost_per_pair"] = bacs_per_pair(report.bacs,
                                                                     trial.n_modules)
    return fields


def bacs_per_pair(bacs: list[Bac], n_modules: int) -> tuple[list[int], list[int]]:
    """The observed and the lost bacs of each leg pair (module), head first: where along
    the body the bacs are lost. A leg's index in leg order over the sides per module is its
    module (:attr:`~mt_robot.contract.description.RobotDescription.leg_names`)."""
    observed, lost = [0] * n_modules, [0] * n_modules
    for bac in bacs:
        if bac.observed:
            module = bac.leg_index // len(SIDES)
            observed[module] += 1
            lost[module] += bac.lost
    return observed, lost


def _stretch_speed(report: Report, result: SimResult, body_length: float,
                   period: float) -> float | None:
    """Body lengths per gait cycle on the measured stretch: from the start line to the end
    with ``pad_exit`` (None if the trial had less than a gait period there: the head moves
    in jerks within a cycle, so a shorter stretch says where in the cycle the trial ended;
    a CM robot that rolled over 0.06 periods after the line gave -1.29), else the bridge's
    figure from the end of the start ramp (``trial_summary``)."""
    if report.options.measure_from != PAD_EXIT:
        return result.summary.bl_per_cycle
    start = report.stretch_start
    if start is None or result.end_ns - start < period * NS:
        return None
    moved = float(report.transport[1][-1]) - report.stretch_offset
    return moved / body_length / ((result.end_ns - start) / (period * NS))


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2 * math.pi)


def _mean(values: np.ndarray) -> float | None:
    return float(np.mean(values)) if len(values) else None
