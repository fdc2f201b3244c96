"""Test configuration: keep DDS on this machine and give every test run its own domain.

Both variables are set here, at import time, before any test module imports rclpy, and are
inherited by every node process a test starts; so is SIGINT's default action, whatever the
test run itself inherited.

The ``ros`` marker (pytest.ini) marks the tests that start processes or DDS participants,
so ``pytest -m "not ros"`` runs the pure ones alone. A test without the marker that starts
a process or initialises rclpy fails, naming what it started, so the marker stays true.
"""
import contextlib
import fcntl
import multiprocessing.process
import os
import signal
import subprocess
import tempfile


def _claim_domain_id() -> int:
    """A ROS domain id no other test run on this machine holds: ids 100..199 (clear of the
    default 0), each claimed by an exclusive lock on a file held until this process ends."""
    for offset in range(100):
        domain = 100 + (os.getpid() + offset) % 100
        lock = open(os.path.join(tempfile.gettempdir(), f"matter_transport_domain_{domain}.lock"),
                    "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        _claim_domain_id.lock = lock  # keep the file (and the lock) open
        return domain
    raise RuntimeError("no free ROS domain id in 100..199 for this test run")


os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(_claim_domain_id())

# Tests stop the processes they start with Ctrl-C (SIGINT), as a terminal would. A test run
# started in the background of a non-interactive shell (`make test &` in a script) inherits
# SIGINT ignored, and passes that on to every process it starts: `ros2 launch` then never
# saw the Ctrl-C (three CI runs started so failed the robot launch test). A Python handler
# here is reset to the default in every child at exec, so the children hear SIGINT again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import pytest  # noqa: E402

# matplotlib lists the system's fonts with fc-list, a process, the first time it is imported
# on a machine (then caches them): done here, before the guard below, so a plotting test
# that happens to run first on a fresh machine is not refused for it.
import matplotlib.font_manager  # noqa: E402,F401


@pytest.fixture
def ros_node():
    """An rclpy node in its own context, spun in a background thread by the test helpers."""
    from test_support.ros import SpinningNode
    node = SpinningNode("test_observer")
    try:
        yield node
    finally:
        node.close()


@pytest.fixture(autouse=True)
def _stop_leftover_processes():
    """Stop every node process a test started and left running (a failed assertion before
    its stop): an orphaned node would talk into the next run that draws its domain id."""
    yield
    from test_support.processes import RUNNING
    for process in list(RUNNING):
        process.stop(timeout=5.0)


@contextlib.contextmanager
def _refusing_processes_unless_ros(item):
    """Refuse processes, worker processes and rclpy contexts while an item that does not
    carry the ``ros`` marker is set up or runs: its own body and every fixture it sets up,
    those of module or session scope included (they are set up with their first test)."""
    if item.get_closest_marker("ros"):
        yield
        return

    def refuse(what):
        def refused(*args, **kwargs):
            raise AssertionError(f"{item.nodeid} {what} but is not marked ros: add "
                                 "pytestmark = pytest.mark.ros to its module")
        return refused

    patch = pytest.MonkeyPatch()
    patch.setattr(subprocess.Popen, "__init__", refuse("starts a process"))
    patch.setattr(multiprocessing.process.BaseProcess, "start",
                  refuse("starts a worker process"))
    try:
        import rclpy.context
    except ImportError:   # no rclpy: nothing to guard
        pass
    else:
        patch.setattr(rclpy.context.Context, "init", refuse("initialises rclpy"))
    try:
        yield
    finally:
        patch.undo()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    with _refusing_processes_unless_ros(item):
        yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    with _refusing_processes_unless_ros(item):
        yield
