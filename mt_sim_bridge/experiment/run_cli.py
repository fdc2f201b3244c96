"""``matter-transport experiment run SPEC --out DIR``: run a sweep of simulated trials.

SPEC is a YAML file or a built-in spec (``fig4``, ``fig4-quick``). Trials run in worker
processes (``--jobs``, default: the machine's cores) or on Ray (``--executor ray``
``[--address ADDR]``); each ends with its row appended to ``DIR/trials.csv`` and
``DIR/trials.jsonl`` and its bag in ``DIR/bags/``. Running the same command again resumes:
only the trials without a row run. README.md, "Experiments", has the spec format and the
outputs.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mt_robot.common.argtypes import integer
from mt_robot.contract.paramfile import ConfigError
from mt_sim_bridge.experiment.executors import make_executor
from mt_sim_bridge.experiment.results import ResultsDir, ResultsError
from mt_sim_bridge.experiment.spec import BUILT_IN, SpecError, load_spec
from mt_sim_bridge.experiment.sweep import check_stacks, references_of, run_sweep

PROGRAM = "experiment run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC",
                        help=f"spec YAML file or built-in spec ({', '.join(BUILT_IN)})")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="results folder (created; a folder of the same spec resumes)")
    parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, metavar="J",
                        help="trials run at once (default: this machine's cores; with Ray "
                             "and no --address, the CPUs of the local Ray instance)")
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="local worker processes (default) or Ray tasks")
    parser.add_argument("--address", metavar="ADDR",
                        help="with --executor ray: the cluster's address (e.g. "
                             "head-host:6379 or auto); default: a local Ray instance")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.address is not None and args.executor != "ray":
        return _refuse(f"--address {args.address} needs --executor ray")
    try:
        spec = load_spec(args.spec)
        check_stacks(spec)
        results = ResultsDir(args.out, spec)
        results.prepare()
    except (SpecError, ConfigError, ResultsError) as err:
        return _refuse(str(err))
    except OSError as err:   # --out is a file, or under one, or not writable
        return _refuse(f"--out {args.out}: cannot be used as a results folder "
                       f"({err.strerror or err}: {err.filename})")
    if args.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            return _refuse("--executor ray needs Ray: pip install 'matter_transport[ray]'")
    try:
        executor = make_executor(args.executor, args.jobs, args.address)
    except ConnectionError as err:   # Ray: no cluster at --address
        return _refuse(f"--address {args.address}: {' '.join(str(err).split())}")
    print(f"{PROGRAM}: spec {spec.name!r} (hash {spec.hash()}): {len(spec.grid())} trials "
          f"and {len(references_of(spec))} v_open references into {args.out}", flush=True)
    bar = _ProgressBar()
    try:
        summary = run_sweep(spec, results, executor,
                            progress=None if args.no_progress else bar.start)
    except KeyboardInterrupt:
        executor.close(abandon=True)
        bar.close()   # before the message, which would otherwise sit above the bar's line
        print(f"\n{PROGRAM}: interrupted; the rows written are kept, run the same command "
              "again to resume", file=sys.stderr)
        return 130
    finally:
        bar.close()
    executor.close()
    for trial_id, error in summary.failed:
        print(f"{PROGRAM}: trial {trial_id} failed: {error}", file=sys.stderr)
    rate = 60.0 * summary.ran / summary.wall if summary.wall > 0 else 0.0
    print(f"{PROGRAM}: {summary.ran} trials run, {summary.skipped} already done, "
          f"{len(summary.failed)} failed, in {summary.wall:.1f} s ({rate:.1f} trials per "
          f"minute); rows in {args.out / 'trials.csv'}", flush=True)
    return 1 if summary.failed else 0


class _ProgressBar:
    """A tqdm bar (with ETA) over the jobs of the sweep, made once their number is known."""

    def __init__(self):
        self._bar = None

    def start(self, total: int):
        from tqdm import tqdm
        tqdm.monitor_interval = 0   # no monitor thread in a process that forks workers
        self._bar = tqdm(total=total, unit="trial", dynamic_ncols=True, file=sys.stderr)
        return lambda: self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _refuse(message: str) -> int:
    print(f"{PROGRAM}: {message}", file=sys.stderr)
    return 2
