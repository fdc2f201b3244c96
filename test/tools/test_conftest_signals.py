"""test/conftest.py gives the processes a test starts SIGINT's default action even when the
test run itself inherited SIGINT ignored (started in the background of a non-interactive
shell, as a script's `make test &` is): the tests stop their processes with Ctrl-C. Checked
by an inner pytest run started with SIGINT ignored, in a temporary folder."""
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

TEST_DIR = Path(__file__).resolve().parents[1]   # test_support, imported by the conftest
MODULE = '''
import signal
import subprocess
import pytest


@pytest.mark.ros
def test_a_started_process_stops_on_ctrl_c():
    child = subprocess.Popen(["sleep", "60"])
    try:
        child.send_signal(signal.SIGINT)
        assert child.wait(timeout=10) == -signal.SIGINT
    finally:
        child.kill()
'''


def ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.ros   # runs the inner pytest as a process
def test_children_of_a_run_that_inherited_sigint_ignored_still_stop_on_it(pytester):
    pytester.makeconftest((TEST_DIR / "conftest.py").read_text())
    pytester.makeini(f"[pytest]\npythonpath = {TEST_DIR}\n"
                     "markers =\n    ros: starts processes or DDS participants\n")
    pytester.makepyfile(test_ctrl_c=MODULE)
    result = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q"],
                            cwd=pytester.path, preexec_fn=ignore_sigint, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0 and "1 passed" in result.stdout, result.stdout
