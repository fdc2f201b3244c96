"""The ``ros`` marker guard of test/conftest.py: a test without the marker that starts a
process, itself or through a fixture of any scope, fails naming itself; with the marker it
runs. Checked on a small test module run by pytest's own pytester in a temporary folder."""
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

TEST_DIR = Path(__file__).resolve().parents[1]   # test_support, imported by the conftest
CONFTEST = (TEST_DIR / "conftest.py").read_text()
MODULE = '''
import subprocess
import pytest


@pytest.fixture(scope="module")
def started():
    subprocess.run(["true"], check=True)


@pytest.fixture(scope="module")
def started_for_ros():
    subprocess.run(["true"], check=True)


def test_unmarked_body():
    subprocess.run(["true"], check=True)


def test_unmarked_worker():
    import multiprocessing
    multiprocessing.get_context("spawn").Process(target=print).start()


def test_unmarked_rclpy():
    import rclpy
    from rclpy.context import Context
    rclpy.init(context=Context())


def test_unmarked_module_fixture(started):
    pass


@pytest.mark.ros
def test_marked(started_for_ros):
    subprocess.run(["true"], check=True)


def test_pure():
    assert 1 + 1 == 2
'''


@pytest.mark.ros   # runs the inner pytest as a process
def test_unmarked_tests_that_start_processes_fail_and_marked_ones_run(pytester):
    pytester.makeconftest(CONFTEST)
    pytester.makeini(f"[pytest]\npythonpath = {TEST_DIR}\n"
                     "markers =\n    ros: starts processes or DDS participants\n")
    pytester.makepyfile(test_guarded=MODULE)
    # in a subprocess: the guard patches subprocess.Popen, and the inner run must not see
    # the outer session's patches or rclpy state
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=2, failed=3, errors=1)  # errors: the fixture's setup
    # pytest reports the errors (the fixture) before the failures (the body)
    result.stdout.fnmatch_lines([
        "*test_unmarked_module_fixture starts a process but is not marked ros*",
        "*test_unmarked_body starts a process but is not marked ros*",
        "*test_unmarked_worker starts a worker process but is not marked ros*",
        "*test_unmarked_rclpy initialises rclpy but is not marked ros*",
    ])
