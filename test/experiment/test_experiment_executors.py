"""Executor equivalence: the same sweep on worker processes and on a local Ray instance
gives the same rows apart from wall and CPU time; a worker that dies fails only its own
trial (mt_sim_bridge.experiment.executors)."""
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest
import yaml

from mt_robot.tools.cli import main
from mt_sim_bridge.experiment.executors import LocalExecutor, RayExecutor, WorkerDied
from mt_sim_bridge.experiment.results import read_rows

pytestmark = pytest.mark.ros  # starts processes or DDS participants


TINY = {"name": "tiny", "n_modules": [2], "rugosity": [0.0, 0.32], "seeds": [4],
        "gaits": {"default": {}, "slow": {"period": 2.5}}, "distances": [0.25],
        "period_cap": 2, "reference_periods": 2}
TIMES = ("wall_s", "cpu_s")


def test_local_and_ray_give_identical_rows(tmp_path):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(yaml.safe_dump(TINY))
    runs = {}
    for executor in ("local", "ray"):
        out = tmp_path / executor
        assert main(["experiment", "run", str(spec), "--out", str(out), "--jobs", "2",
                     "--executor", executor, "--no-progress"]) == 0
        runs[executor] = {row["trial_id"]: {k: v for k, v in row.items() if k not in TIMES}
                          for row in read_rows(out)}
        runs[executor + " csv"] = sorted(_csv_without_times(out / "trials.csv"))
        runs[executor + " v_open"] = (out / "v_open.json").read_text()
    assert len(runs["local"]) == 4 and runs["local"] == runs["ray"]
    assert runs["local csv"] == runs["ray csv"]
    assert runs["local v_open"] == runs["ray v_open"]


def test_a_workers_trial_leaves_scipy_stats_unimported(tmp_path):
    """A sweep worker's whole job (simulation, bag, analysis, row with b-hat's interval)
    runs without scipy.stats, whose import took 1.4 to 2.3 s of each worker's start on this
    VM: the KS fit, the only user, is computed when a report asks for it."""
    job = textwrap.dedent(f"""
        import sys
        from mt_sim_bridge.experiment.executors import _run_job
        from mt_sim_bridge.experiment.trial import TrialSpec
        trial = TrialSpec("default", (), 2, 0.17, 4, "uniform", (0.25,), 2)
        _, fields, error = _run_job((trial, {str(tmp_path)!r}, 0.1))
        assert error is None, error
        assert fields["b_hat_low"] is not None, fields
        print(sorted(m for m in sys.modules if m.startswith("scipy")))
        """)
    done = subprocess.run([sys.executable, "-c", job], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"


def square_or_die(value, how=None):
    """A stand-in for run_job: ``value`` squared, or the worker's death (``how``: kill,
    exit) or an error (raise)."""
    if how == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if how == "exit":
        os._exit(3)
    if how == "raise":
        raise ValueError(f"bad value {value}")
    return value * value


def test_a_local_worker_that_dies_fails_only_its_trial_and_is_replaced():
    executor = LocalExecutor(2, task=square_or_die)
    try:
        jobs = [(1,), (2, "kill"), (3,), (4, "exit"), (5, "raise"), (6,), (7,), (8,)]
        results = {value: (fields, error) for value, fields, error in executor.run(jobs)}
        assert {v: f for v, (f, e) in results.items() if e is None} == {1: 1, 3: 9, 6: 36,
                                                                        7: 49, 8: 64}
        assert isinstance(results[2][1], WorkerDied) and results[2][1].exitcode == -9
        assert "killed by SIGKILL, signal 9" in str(results[2][1])
        assert isinstance(results[4][1], WorkerDied) and "exit code 3" in str(results[4][1])
        assert isinstance(results[5][1], ValueError) and str(results[5][1]) == "bad value 5"
        # the replacements run the next sweep as the first workers did
        assert sorted(f for _, f, _ in executor.run([(9,), (10,), (11,)])) == [81, 100, 121]
    finally:
        executor.close()


def parent_pid(_value):
    """A stand-in for run_job: the worker's parent process."""
    return os.getppid()


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(),
                    reason="no fork server on this platform: the workers are spawned")
def test_local_workers_fork_from_one_server_not_from_the_driver():
    """The workers are forked from the fork server, never from the driver (which may run
    rclpy's threads, as this thread stands in for), and a second executor's workers come
    from the same server: they need not import the trial code again."""
    beside = threading.Thread(target=time.sleep, args=(1.0,), daemon=True)
    beside.start()
    parents = set()
    for jobs in (2, 1):
        executor = LocalExecutor(jobs, task=parent_pid)
        try:
            parents |= {fields for _, fields, _ in executor.run([(k,) for k in range(4)])}
        finally:
            executor.close()
    assert len(parents) == 1 and os.getpid() not in parents


def modules_a_trial_imports(trial, out):
    """A stand-in for run_job that runs it: the modules it imported."""
    from mt_sim_bridge.experiment.measure import run_job
    before = set(sys.modules)
    run_job(trial, out, None)
    return sorted(set(sys.modules) - before)


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(),
                    reason="no fork server on this platform: the workers are spawned")
def test_a_workers_first_trial_imports_nothing_the_fork_server_has_not(tmp_path):
    """Every module a trial needs is imported once, in the fork server (PRELOAD), not in
    each worker at its first trial: a module imported lazily by the trial code belongs in
    PRELOAD."""
    from mt_sim_bridge.experiment.trial import TrialSpec
    trial = TrialSpec("default", (), 2, 0.17, 0, "uniform", (0.25,), 1)
    executor = LocalExecutor(1, task=modules_a_trial_imports)
    try:
        [(_, imported, error)] = executor.run([(trial, str(tmp_path))])
    finally:
        executor.close()
    assert error is None
    assert imported == []


DRIVER = """
import sys, time
from mt_sim_bridge.experiment.executors import LocalExecutor

def long_task(pid_file):
    import os, pathlib, time
    pathlib.Path(pid_file).write_text(str(os.getpid()))
    time.sleep(60)

if __name__ == "__main__":
    from driver import long_task
    for _ in LocalExecutor(1, task=long_task).run([(sys.argv[1],)]):
        pass
"""


def _running(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] not in "ZX"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="no pidfd: a worker outlives "
                    "a driver killed by SIGKILL on this platform")
def test_a_worker_ends_when_its_driver_is_killed(tmp_path):
    """A driver killed by SIGKILL (the fork server, the workers' parent, outlives it) left
    its workers running their trials to the end: each then moved its bag into the results
    folder with no row, while a resumed sweep could be running the same trial."""
    (tmp_path / "driver.py").write_text(DRIVER)
    pid_file = tmp_path / "worker.pid"
    driver = subprocess.Popen([sys.executable, "driver.py", str(pid_file)], cwd=tmp_path,
                              env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        deadline = time.monotonic() + 30
        while not pid_file.exists() or not pid_file.read_text():
            assert driver.poll() is None and time.monotonic() < deadline, "no worker started"
            time.sleep(0.05)
        worker = int(pid_file.read_text())
        assert _running(worker)
    finally:
        driver.kill()
        driver.wait()
    deadline = time.monotonic() + 10
    while _running(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _running(worker), "the worker ran on after its driver was killed"


def test_a_ray_worker_that_dies_fails_only_its_trial():
    import ray.cloudpickle
    # Ray's workers cannot import this test module: the stand-in travels by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    executor = RayExecutor(None, 2, task=square_or_die)
    try:
        jobs = [(1,), (2, "kill"), (3,), (5, "raise")]
        results = {value: (fields, error) for value, fields, error in executor.run(jobs)}
        assert results[1] == (1, None) and results[3] == (9, None)
        assert results[2][0] is None and "died" in str(results[2][1]).lower()
        assert isinstance(results[5][1], ValueError)
    finally:
        executor.close()


def _csv_without_times(path) -> list[str]:
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    keep = [k for k, name in enumerate(header) if name not in TIMES]
    return [",".join(row.split(",")[k] for k in keep) for row in lines[1:]]
