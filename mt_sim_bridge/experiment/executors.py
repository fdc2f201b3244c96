"""Where a sweep's trials run: worker processes on this machine, or a Ray cluster.

Both take jobs ``(trial, out, v_open)`` for :func:`~mt_sim_bridge.experiment.measure.run_job`
and yield ``(trial, fields, error)`` as each job ends, in the order they end. Each trial
is deterministic from its :class:`~mt_sim_bridge.experiment.trial.TrialSpec`, so the
results do not depend on the executor, the number of jobs or the order.

* :class:`LocalExecutor`: a pool of ``jobs`` worker processes (one trial at a time each).
* :class:`RayExecutor`: one Ray task per trial (1 CPU each) on the cluster at ``address``,
  or on a local Ray instance of ``jobs`` CPUs without one (bound to 127.0.0.1). Workers
  write bags straight to ``out``, which must therefore be the same path on every node (a
  shared filesystem); the rows come back to the driver, which alone writes the tables.
"""
from __future__ import annotations

import multiprocessing
import signal
from typing import Iterable, Iterator

from mt_sim_bridge.experiment.measure import run_job
from mt_sim_bridge.experiment.trial import TrialSpec

#: Bytes of object store for a local Ray instance: rows are small, bags stay on disk.
LOCAL_OBJECT_STORE = 80 * 1024 * 1024
Job = tuple[TrialSpec, str, "float | None"]
Result = tuple[TrialSpec, "dict | None", "BaseException | None"]


class LocalExecutor:
    """``jobs`` worker processes on this machine. The workers ignore Ctrl-C: the driver
    terminates them at once (a worker that handled it would start its next queued trial)."""

    def __init__(self, jobs: int):
        # spawn, not fork: a worker forked from a process that runs other threads (rclpy's,
        # DDS's: the test suite, or any caller that has ROS up) can crash in the child
        # (a worker segfaulted in CI, and a pool whose worker dies waits forever). A fresh
        # interpreter costs about a second per worker, once per sweep.
        self._pool = multiprocessing.get_context("spawn").Pool(jobs,
                                                               initializer=_ignore_sigint)

    def run(self, jobs: Iterable[Job]) -> Iterator[Result]:
        yield from self._pool.imap_unordered(_run_job, jobs, chunksize=1)

    def close(self, abandon: bool = False) -> None:
        """Stop the workers: after their trials, or at once if ``abandon`` (their bags stay
        partial)."""
        if abandon:
            self._pool.terminate()
        else:
            self._pool.close()
        self._pool.join()


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_job(job: Job) -> Result:
    """A job in a worker, its error returned rather than raised (the pool goes on)."""
    try:
        return job[0], run_job(*job), None
    except Exception as err:  # noqa: BLE001 - reported by the sweep, which goes on
        return job[0], None, err


class RayExecutor:
    """Ray tasks on the cluster at ``address`` (None: a local instance of ``jobs`` CPUs,
    on this machine only, without the dashboard)."""

    def __init__(self, address: str | None, jobs: int):
        import ray
        self._ray = ray
        if address is None:   # on the loopback interface only, with a small object store
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False,
                     configure_logging=False, _node_ip_address="127.0.0.1",
                     object_store_memory=LOCAL_OBJECT_STORE)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        self._task = ray.remote(num_cpus=1, max_retries=0)(run_job)
        self._pending: dict = {}

    def run(self, jobs: Iterable[Job]) -> Iterator[Result]:
        ray = self._ray
        self._pending = pending = {self._task.remote(*job): job[0] for job in jobs}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            trial = pending.pop(ref)
            try:
                yield trial, ray.get(ref), None
            except ray.exceptions.RayTaskError as err:
                yield trial, None, err.cause if err.cause is not None else err

    def close(self, abandon: bool = False) -> None:
        """Disconnect from Ray (a local instance stops); ``abandon`` cancels the tasks not
        finished first."""
        if abandon:
            for ref in self._pending:
                self._ray.cancel(ref, force=True)
        self._ray.shutdown()


def make_executor(kind: str, jobs: int, address: str | None = None):
    """The executor ``kind`` (``local`` or ``ray``)."""
    if kind == "ray":
        return RayExecutor(address, jobs)
    return LocalExecutor(jobs)
