"""Where a sweep's trials run: worker processes on this machine, or a Ray cluster.

Both take jobs ``(trial, out, v_open)`` for :func:`~mt_sim_bridge.experiment.measure.run_job`
and yield ``(trial, fields, error)`` as each job ends, in the order they end. Each trial
is deterministic from its :class:`~mt_sim_bridge.experiment.trial.TrialSpec`, so the
results do not depend on the executor, the number of jobs or the order.

* :class:`LocalExecutor`: ``jobs`` worker processes (one trial at a time each, forked from
  a fork server: :func:`worker_context`); a worker that dies fails only its own trial and
  is replaced.
* :class:`RayExecutor`: one Ray task per trial (1 CPU each) on the cluster at ``address``,
  or on a local Ray instance of ``jobs`` CPUs without one (bound to 127.0.0.1). Workers
  write bags straight to ``out``, which must therefore be the same path on every node (a
  shared filesystem); the rows come back to the driver, which alone writes the tables.
"""
from __future__ import annotations

import multiprocessing
import os
import pickle
import select
import signal
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait as connection_wait
from typing import Iterable, Iterator

from mt_sim_bridge.experiment.measure import run_job
from mt_sim_bridge.experiment.trial import TrialSpec

#: A local worker's exit code when its driver process has ended (:func:`_end_with`).
EXIT_DRIVER_GONE = 3
#: Bytes of object store for a local Ray instance: rows are small, bags stay on disk.
LOCAL_OBJECT_STORE = 80 * 1024 * 1024
Job = tuple[TrialSpec, str, "float | None"]
Result = tuple[TrialSpec, "dict | None", "BaseException | None"]


class LocalExecutor:
    """``jobs`` worker processes on this machine, one trial at a time each.

    A worker that dies (a crash in pybullet, the OOM killer, ``kill -9``) costs only the
    trial it ran: that trial is reported failed with :class:`WorkerDied`, and a new worker
    takes the dead one's place (a ``multiprocessing.Pool`` would wait forever for the lost
    task). The workers ignore Ctrl-C: the driver terminates them at once (a worker that
    handled it would start its next trial). ``task`` is what a worker calls with each job
    (default :func:`~mt_sim_bridge.experiment.measure.run_job`).
    """

    def __init__(self, jobs: int, task=run_job):
        self._context = worker_context()
        self._task = task
        self._workers = [self._start() for _ in range(jobs)]

    def _start(self) -> _Worker:
        driver_end, worker_end = self._context.Pipe()
        process = self._context.Process(target=_serve,
                                        args=(worker_end, self._task, os.getpid()),
                                        daemon=True)
        process.start()
        worker_end.close()   # so the driver's end reads EOF once the worker is gone
        return _Worker(process, driver_end)

    def run(self, jobs: Iterable[Job]) -> Iterator[Result]:
        waiting = iter(jobs)
        running: dict[_Worker, Job] = {}
        while True:
            for k, worker in enumerate(self._workers):
                if worker not in running and (job := next(waiting, None)) is not None:
                    try:
                        worker.connection.send(job)
                    except OSError:   # it died idle: a new worker takes the job
                        self._replace(worker)
                        worker = self._workers[k]
                        worker.connection.send(job)
                    running[worker] = job
            if not running:
                return
            ready = connection_wait([w.connection for w in running]
                                    + [w.process.sentinel for w in running])
            ended = [w for w in running if {w.connection, w.process.sentinel} & set(ready)]
            for worker in ended:
                job = running.pop(worker)
                try:
                    yield worker.connection.recv()
                except (EOFError, OSError):
                    yield job[0], None, self._replace(worker)

    def _replace(self, worker: _Worker) -> WorkerDied:
        """Start a worker in the place of ``worker``, which died; the error saying how."""
        worker.process.join()
        worker.connection.close()
        self._workers[self._workers.index(worker)] = self._start()
        return WorkerDied(worker.process.exitcode)

    def close(self, abandon: bool = False) -> None:
        """Stop the workers: after their trials, or at once if ``abandon`` (their bags stay
        partial)."""
        for worker in self._workers:
            if abandon:
                worker.process.terminate()
            else:
                try:
                    worker.connection.send(None)
                except OSError:   # it died meanwhile
                    pass
        for worker in self._workers:
            worker.process.join()
            worker.connection.close()
        self._workers = []


#: What the fork server imports before it forks a worker: the trial code, and what it
#: imports only when a trial runs (the world's pybullet, the terrain's numpy.random, the
#: analysis's numpy.ma, the robot's URDF writer). Imported in each worker instead, they
#: were half of a worker's first-trial cost (89 -> 47 ms beyond its later trials, medians
#: of 6 sweeps of 4 N = 3 trials); a test checks that a first trial imports nothing more.
PRELOAD = ["mt_sim_bridge.experiment.measure", "pybullet", "numpy.random", "numpy.ma",
           "mt_robot.contract.urdf"]


def worker_context() -> multiprocessing.context.BaseContext:
    """How workers start: forked from multiprocessing's fork server, a fresh process started
    once per driver process that has imported :data:`PRELOAD`; spawned where there is no
    fork server (Windows).

    Not forked from the driver: a worker forked from a process that runs other threads
    (rclpy's, DDS's: the test suite, or any caller that has ROS up) can crash in the child
    (a worker segfaulted in CI). Not spawned: each spawned worker imports the trial code
    itself (0.2 to 0.4 s), two at once on two cores. A sweep of 8 N = 3 trials in a fresh
    process sped up 1.61 times with 2 jobs over 1 with spawned workers and 1.70 with forked
    ones (medians of 4 interleaved runs); later sweeps of the same process find the server
    running.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)   # takes effect when the server starts
    return context


@dataclass(frozen=True, eq=False)
class _Worker:
    """A worker process and the driver's end of its pipe (hashed by identity)."""

    process: multiprocessing.process.BaseProcess
    connection: Connection


class WorkerDied(RuntimeError):
    """The worker process running a trial ended without a result."""

    def __init__(self, exitcode: int | None):
        if exitcode is not None and exitcode < 0:
            try:
                how = f"killed by {signal.Signals(-exitcode).name}, signal {-exitcode}"
            except ValueError:   # a real-time signal has no name
                how = f"killed by signal {-exitcode}"
        else:
            how = f"exit code {exitcode}"
        super().__init__(f"its worker process died ({how}); a new worker took its place")
        self.exitcode = exitcode


def _serve(connection: Connection, task, driver: int) -> None:
    """A worker: run each job received with ``task`` until told to stop (None); it ends as
    soon as the ``driver`` process does (:func:`_end_with`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with(driver)
    while (job := connection.recv()) is not None:
        connection.send(_run_job(job, task))


def _end_with(driver: int) -> None:
    """End this worker at once when process ``driver`` ends, however it ends (Linux: a
    thread waits on a pidfd of it). A worker is the fork server's child, not the driver's,
    and the fork server outlives a driver killed by SIGKILL: the workers ran their trials
    on, each moved its bag into the results folder without a row, and a sweep resumed
    meanwhile ran the same trial into the same partial folder."""
    try:
        watched = os.pidfd_open(driver)
    except ProcessLookupError:   # it ended before this worker got here
        os._exit(EXIT_DRIVER_GONE)
    except (AttributeError, OSError):   # no pidfd (not Linux 5.3+): the worker runs on
        return
    threading.Thread(target=_exit_when_readable, args=(watched,), daemon=True,
                     name="driver-watch").start()


def _exit_when_readable(fd: int) -> None:
    select.select([fd], [], [])   # a pidfd turns readable when its process ends
    os._exit(EXIT_DRIVER_GONE)    # now: a trial in flight leaves only a partial folder


def _run_job(job: Job, task=run_job) -> Result:
    """A job in a worker, its error returned rather than raised (the sweep goes on)."""
    try:
        return job[0], task(*job), None
    except Exception as err:  # noqa: BLE001 - reported by the sweep, which goes on
        try:
            pickle.dumps(err)
        except Exception:  # noqa: BLE001 - an error that cannot cross to the driver
            err = RuntimeError(f"{type(err).__name__}: {err}")
        return job[0], None, err


class RayExecutor:
    """Ray tasks on the cluster at ``address`` (None: a local instance of ``jobs`` CPUs,
    on this machine only, without the dashboard)."""

    def __init__(self, address: str | None, jobs: int, task=run_job):
        import ray
        self._ray = ray
        if address is None:   # on the loopback interface only, with a small object store
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False,
                     configure_logging=False, _node_ip_address="127.0.0.1",
                     object_store_memory=LOCAL_OBJECT_STORE)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        self._task = ray.remote(num_cpus=1, max_retries=0)(task)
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
            except ray.exceptions.RayError as err:   # its worker died, or its node
                yield trial, None, err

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
