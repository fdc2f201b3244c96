"""The lock a bag's writer holds on its folder while it writes.

:class:`BagLock` is an exclusive ``fcntl.flock`` on ``<bag>/recording.lock``, which holds the
writer's pid. The operating system releases it when the process ends in any way, SIGKILL
included, so a lock that can be taken means nobody is writing the bag any more; tools that
rewrite a bag (``bag recover``) take it first and refuse a bag whose writer still runs.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path

from mt_robot.bag.reader import BagError

LOCK_NAME = "recording.lock"


class BagBusy(BagError):
    """Another process is writing the bag."""


class BagLock:
    """Holds the lock of the bag folder ``directory`` (created if needed) until
    :meth:`release`; raises :class:`BagBusy` naming the writer's pid if another holds it."""

    def __init__(self, directory: str | Path):
        self.path = Path(directory) / LOCK_NAME
        # read-write without truncating: a writer that holds the lock keeps its pid there
        self._file = open(os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666), "r+")
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._file.seek(0)
            holder = self._file.read().strip() or "another process"
            self._file.close()
            raise BagBusy(f"{directory} is still being written (by process {holder}); "
                          "stop the recorder first") from None
        # our pid over a dead writer's, then the rest cut off: truncated to zero first, the
        # file was written out when it was closed (ext4's auto_da_alloc), 0.3 against 0.02 ms
        # of every bag's close here (1 ms of an experiment trial's)
        self._file.seek(0)
        self._file.write(str(os.getpid()))
        self._file.truncate()
        self._file.flush()

    def release(self) -> None:
        """Remove the lock file and release the lock (releasing twice is a no-op)."""
        if self._file.closed:
            return
        self.path.unlink(missing_ok=True)
        self._file.close()


def is_being_written(directory: str | Path) -> bool:
    """Whether a live process holds the lock of the bag folder ``directory``."""
    path = Path(directory) / LOCK_NAME
    if not path.exists():
        return False
    with open(path) as stream:
        try:
            fcntl.flock(stream, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
    return False
