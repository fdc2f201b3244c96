"""A sweep: the flat-ground references, then every trial of a spec not done yet.

The v_open reference of each (gait, N) is a trial on flat ground (R_g = 0, seed 0) over
``reference_periods`` periods; its measured v_open, in m per cycle, goes to ``v_open.json``
and into every row of that gait and N (each trial's v / v_open is against it). Then every
trial of the grid without a row runs, and its row is appended the moment it ends. Failed
jobs are reported and leave no row, so running the sweep again retries them.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from mt_robot.common import checks
from mt_robot.contract.paramfile import ConfigError, SettingError
from mt_sim_bridge.experiment.results import ResultsDir, v_open_key
from mt_sim_bridge.experiment.spec import Spec
from mt_robot.analysis.stretch import PAD_EXIT, flat_pad, foot_reach, pad_exit_distance
from mt_sim_bridge.experiment.trial import TrialSpec, build_stack

#: What v_open.json keeps of a reference (its bag stays in bags/v_open-<gait>-N<n>/).
REFERENCE_FIELDS = ("v_open", "v_open_bl", "tau_u_ratio")
#: The longest sim time a trial may run, s. A trial keeps what it records for its analysis
#: until it ends: 19 MB after 40 s for N = 8 (about twice that for N = 16), so an hour is
#: 2 to 4 GB a worker, and a spec that let a stalled robot run for 10000 periods of 2 s
#: would need ten times that.
MAX_TRIAL_SIM_TIME = 3600.0


def trials_of(spec: Spec) -> list[TrialSpec]:
    """Every trial of the spec's grid."""
    return [TrialSpec(gait, tuple(sorted(spec.overrides(gait).items())), n, rugosity, seed,
                      spec.distribution, spec.distances, spec.period_cap,
                      measure_from=spec.measure_from)
            for gait, n, rugosity, seed in spec.grid()]


def references_of(spec: Spec) -> list[TrialSpec]:
    """The flat-ground v_open reference of each (gait, N)."""
    return [TrialSpec(gait, tuple(sorted(spec.overrides(gait).items())), n, 0.0, 0,
                      spec.distribution, spec.distances, spec.reference_periods,
                      reference=True)
            for gait, _ in spec.gaits for n in spec.n_modules]


def check_stacks(spec: Spec) -> None:
    """Build the stack of every (gait, N) once, so a gait the robot cannot follow, one
    whose trials would run longer than :data:`MAX_TRIAL_SIM_TIME`, or a distance beyond
    the terrain is refused before anything runs; raises ConfigError naming it."""
    # with pad_exit a trial may take period_cap periods to reach the start line
    caps = 2 if spec.measure_from == PAD_EXIT else 1
    for trial in references_of(spec):
        stack = build_stack(trial)
        gait = stack.gait
        for key, periods in (("reference_periods", spec.reference_periods),
                             ("period_cap", caps * spec.period_cap)):
            seconds = gait.ramp_time + periods * gait.period
            if seconds > MAX_TRIAL_SIM_TIME:
                which = " (period_cap to reach the start line, period_cap from it)" \
                    if key == "period_cap" and caps == 2 else ""
                raise ConfigError(
                    f"{key} = {getattr(spec, key)} is not allowed for gait {trial.gait}: its "
                    f"trials would run {seconds:g} s of sim time (the {gait.ramp_time:g} s "
                    f"ramp and {periods} periods of {gait.period:g} s{which}), at most "
                    f"{MAX_TRIAL_SIM_TIME:g} s allowed (a trial keeps what it records in "
                    "memory for its analysis)")
        if gait.direction != 1:   # a spec may not set it; the params file might
            raise ConfigError(f"gait {trial.gait}: direction = {gait.direction} (the params "
                              "file's gait_node) is not allowed; experiments measure "
                              "transport along +x, direction 1")
        terrain = stack.config.load_terrain()
        offset = 0.0 if spec.measure_from != PAD_EXIT else pad_exit_distance(
            flat_pad(terrain.settings()),
            foot_reach(stack.robot.to_urdf(), tuple(stack.robot.leg_names)), 0.0, 1.0)
        _check_distances(spec.distances, terrain.spec.extent[1], offset, trial.n_modules)


def _check_distances(distances: tuple[float, ...], terrain_end: float, offset: float,
                     n_modules: int) -> None:
    """Every D short of ``terrain_end`` (the terrain's x_max, m) less ``offset``, the start
    line's distance from the head's start (N = ``n_modules``): the head starts at the
    origin, and a trial to a D past the terrain could only end ``left_terrain``."""
    line = f" - the start line's {offset:.3f} m for N = {n_modules}" if offset > 0 else ""
    rule = checks.number(0.0, terrain_end - offset, open_low=True, open_high=True, unit="m",
                         high_name="terrain_extent's x_max" + line).explained(
        "the robot starts at x = 0 heading +x and leaves the terrain past its end")
    for k, distance in enumerate(distances):
        rule.check(f"distances[{k}]", distance, SettingError)


@dataclass
class SweepSummary:
    """What a sweep did: trials run now, already done before, failed (id and error), and
    its wall time in seconds."""

    ran: int = 0
    skipped: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)
    wall: float = 0.0


def run_sweep(spec: Spec, results: ResultsDir, executor,
              progress: Callable[[int], Callable[[], None]] | None = None) -> SweepSummary:
    """Run what is missing of ``spec`` into ``results`` with ``executor``.
    ``progress(jobs)`` is called with the number of jobs to run and returns what to call
    as each of them ends."""
    start = time.perf_counter()
    done = results.prepare()
    trials = trials_of(spec)
    references = {v_open_key(t.gait, t.n_modules): t for t in references_of(spec)}
    measured = results.v_open()
    todo_refs = [t for key, t in references.items() if key not in measured]
    todo = [t for t in trials if t.trial_id not in done]
    summary = SweepSummary(skipped=len(trials) - len(todo))
    tick = progress(len(todo_refs) + len(todo)) if progress else _nothing
    for trial, fields, error in executor.run((t, str(results.out), None) for t in todo_refs):
        if error is None:
            results.save_v_open(trial.gait, trial.n_modules,
                                {key: fields[key] for key in REFERENCE_FIELDS})
        else:
            summary.failed.append((trial.trial_id, _describe(error)))
        tick()
    measured = results.v_open()
    runnable = [t for t in todo if v_open_key(t.gait, t.n_modules) in measured]
    for trial in todo:
        if trial not in runnable:
            summary.failed.append((trial.trial_id, "its v_open reference failed"))
            tick()
    jobs = ((t, str(results.out), measured[v_open_key(t.gait, t.n_modules)]["v_open"])
            for t in runnable)
    for trial, fields, error in executor.run(jobs):
        if error is None:
            results.append(fields)
            summary.ran += 1
        else:
            summary.failed.append((trial.trial_id, _describe(error)))
        tick()
    summary.wall = time.perf_counter() - start
    return summary


def _nothing() -> None:
    pass


def _describe(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if not isinstance(error, ConfigError) else text
