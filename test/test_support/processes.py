"""Start stack executables as separate processes and stop them cleanly."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

# The console scripts of the editable install live next to the interpreter.
BIN_DIR = Path(sys.executable).parent
#: Every NodeProcess started and not yet stopped: a test that fails between start and stop
#: must not leave a node running in its ROS domain (conftest stops these after each test).
RUNNING: list["NodeProcess"] = []


class NodeProcess:
    """One executable (``gait_node``, ``matter-transport`` ...) run as a child process;
    a bare name is one of the virtual environment's, a path is used as it is.

    Output goes to a temporary log file so a test can show it when something fails. It runs
    in a session of its own, so that when it has to be killed its children go too: a
    ``ros2 launch`` killed alone left its two nodes running, a third of a core between
    them, through every later test and CI run on the machine.
    """

    def __init__(self, executable: str, *args: str, env: dict[str, str] | None = None,
                 cwd: str | Path | None = None):
        name = Path(executable).name
        self.log_path = Path(tempfile.mkstemp(prefix=f"{name}-", suffix=".log")[1])
        self._log = open(self.log_path, "wb")
        command = executable if os.sep in executable else str(BIN_DIR / executable)
        self.process = subprocess.Popen(
            [command, *args], stdout=self._log, stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})}, cwd=cwd, start_new_session=True)
        RUNNING.append(self)

    def output(self) -> str:
        """Everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait(self, timeout: float) -> int:
        """Wait for the process to end by itself and return its exit code."""
        return self.process.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (Ctrl-C by default) and return the exit code; after ``timeout``,
        kill it and whatever of its session is left."""
        if self in RUNNING:
            RUNNING.remove(self)
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
        self._log.close()
        return self.process.returncode

    def __enter__(self) -> "NodeProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
